"""Logs: list, download, upload (kept only after it validates as mcap)."""

from __future__ import annotations

from fastapi import APIRouter, Request, status
from fastapi.responses import FileResponse

from server.deps import Auth, LogsDep
from server.schemas import LogPublic

router = APIRouter(prefix="/logs", tags=["logs"])


@router.get("", response_model=list[LogPublic])
def list_logs(logs: LogsDep) -> list[dict]:
    return logs.list()


@router.get("/{name}", response_class=FileResponse,
            responses={200: {"content": {"application/octet-stream": {}}}})
def download_log(name: str, logs: LogsDep) -> FileResponse:
    return FileResponse(logs.path(name), media_type="application/octet-stream", filename=name)


@router.post("", response_model=LogPublic, status_code=status.HTTP_201_CREATED,
             dependencies=[Auth])
async def upload_log(request: Request, logs: LogsDep, name: str) -> dict:
    """Upload a log as the raw request body (`?name=flight.mcap`); it is checked for size
    and validated as mcap (CRCs included) before it is kept."""
    return await logs.receive(name, request.stream())
