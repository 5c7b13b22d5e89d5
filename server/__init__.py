"""Ground station server: REST + WebSocket adapter over navcore."""

API_VERSION = "v1"
