"""Server settings: environment variables (LANDING_*) and command-line flags."""

from __future__ import annotations

import secrets
from pathlib import Path

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    """All server settings; every field can be set as LANDING_<NAME> in the environment.

    api_token: bearer token for mutating routes and WebSockets (LANDING_API_TOKEN); generated
      and printed at start-up when unset.
    missions_dir / logs_dir: where missions (YAML) and run logs (.mcap) live.
    demo_mission: a mission started as a sim run at start-up ("" for none).
    viewer_port: port of the viser 3D view (bound to `host`, no authentication); 0 = off.
    """

    model_config = SettingsConfigDict(env_prefix="LANDING_", extra="ignore")

    host: str = "127.0.0.1"
    port: int = Field(8000, ge=0, le=65535)
    api_token: str = ""
    missions_dir: Path = Path("missions")
    logs_dir: Path = Path("logs")
    max_upload_mb: float = Field(256.0, gt=0)
    cors_origins: list[str] = []
    demo_mission: str = ""
    demo_speed: float = Field(1.0, gt=0)
    map_rate_hz: float = Field(5.0, gt=0, le=50)
    query_max_age_s: float = Field(0.5, ge=0)
    client_queue_events: int = Field(1000, ge=10)
    max_runs: int = Field(8, ge=1)
    viewer_port: int = Field(8081, ge=0, le=65535)  # the viser 3D view; 0 = disabled

    def ensure_token(self) -> tuple["Settings", bool]:
        """A copy with a token (generated when unset) and whether it was generated."""
        if self.api_token:
            return self, False
        return self.model_copy(update={"api_token": secrets.token_urlsafe(24)}), True
