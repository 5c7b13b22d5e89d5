"""The 3-D viewer (viser): where it is and which run it shows."""

from __future__ import annotations

from fastapi import APIRouter, Depends, HTTPException, Request

from server.deps import require_token

router = APIRouter(prefix="/viewer", tags=["viewer"])

DISABLED = "3D viewer disabled"


def _viewer(request: Request):
    viewer = getattr(request.app.state, "viewer", None)
    if viewer is None:
        raise HTTPException(404, DISABLED)
    return viewer


def _public(viewer) -> dict:
    return {"url": viewer.url, "port": viewer.port, "run_id": viewer.run_id}


@router.get("", responses={404: {"description": DISABLED}})
def get_viewer(request: Request) -> dict:
    """The viewer's address and the run it shows: `{"url", "port", "run_id"}` (`run_id` null
    when no run is shown). When viser listens on all interfaces the host in `url` is the
    wildcard (0.0.0.0 or [::]): a browser replaces it with the host it reached us by."""
    return _public(_viewer(request))


@router.put("/{run_id}", dependencies=[Depends(require_token)],
            responses={404: {"description": f"{DISABLED}, or an unknown run id"}})
def select_run(run_id: str, request: Request) -> dict:
    """Show run `run_id` in the viewer (needs the bearer token)."""
    viewer = _viewer(request)
    run = request.app.state.runs.get(run_id)     # NotFound -> 404 naming the id
    viewer.show(run)
    return _public(viewer)
