"""GET /health and the WebSocket message schemas."""

from __future__ import annotations

from fastapi import APIRouter

from navcore import __version__
from server import API_VERSION
from server.deps import RunsDep
from server.runs import ACTIVE
from server.schemas import WS_MESSAGES, HealthPublic

router = APIRouter(tags=["health"])


@router.get("/health", response_model=HealthPublic)
def health(runs: RunsDep) -> dict:
    active = sum(r.state in ACTIVE for r in runs.runs.values())
    return {"status": "ok", "version": __version__, "api_version": API_VERSION,
            "runs_active": active}


@router.get("/schemas/messages")
def message_schemas() -> dict:
    """JSON Schema of every WebSocket message type, keyed by its `type`."""
    return {name: model.model_json_schema() for name, model in WS_MESSAGES.items()}
