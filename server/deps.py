"""Dependencies shared by the routes: settings, stores, run manager, token check."""

from __future__ import annotations

import secrets
from typing import Annotated

from fastapi import Depends, HTTPException, Request, status

from server.runs import Run, RunManager
from server.settings import Settings
from server.store import LogStore, MissionStore


def get_settings(request: Request) -> Settings:
    return request.app.state.settings


def get_runs(request: Request) -> RunManager:
    return request.app.state.runs


def get_missions(request: Request) -> MissionStore:
    return request.app.state.missions


def get_logs(request: Request) -> LogStore:
    return request.app.state.logs


def token_ok(settings: Settings, presented: str | None) -> bool:
    return bool(presented) and secrets.compare_digest(presented, settings.api_token)


def require_token(request: Request) -> None:
    """Mutating routes: `Authorization: Bearer <LANDING_API_TOKEN>`."""
    header = request.headers.get("authorization", "")
    scheme, _, value = header.partition(" ")
    if scheme.lower() != "bearer" or not token_ok(request.app.state.settings, value.strip()):
        raise HTTPException(status.HTTP_401_UNAUTHORIZED,
                            "missing or wrong bearer token (Authorization: Bearer <token>)",
                            headers={"WWW-Authenticate": "Bearer"})


def get_run(run_id: str, runs: Annotated[RunManager, Depends(get_runs)]) -> Run:
    return runs.get(run_id)


SettingsDep = Annotated[Settings, Depends(get_settings)]
RunsDep = Annotated[RunManager, Depends(get_runs)]
RunDep = Annotated[Run, Depends(get_run)]
MissionsDep = Annotated[MissionStore, Depends(get_missions)]
LogsDep = Annotated[LogStore, Depends(get_logs)]
Auth = Depends(require_token)
