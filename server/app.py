"""The FastAPI application: `create_app(settings)`."""

from __future__ import annotations

import logging
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import JSONResponse
from fastapi.staticfiles import StaticFiles

from navcore import __version__
from navcore.errors import InvalidInput, MissionError, NavcoreError
from server import API_VERSION
from server.routes import health, logs, maps, missions, runs
from server.routes import viewer as viewer_routes
from server.runs import Conflict, NotFound, RunManager
from server.schemas import ErrorPublic
from server.settings import Settings
from server.store import LogStore, MissionStore
from server import ws
from server.viewer import Viewer

log = logging.getLogger("server")
FRONTEND = Path(__file__).resolve().parent.parent / "frontend"


def _error(status: int, detail, **extra) -> JSONResponse:
    return JSONResponse({"detail": detail, **extra}, status_code=status)


def _install_errors(app: FastAPI) -> None:
    @app.exception_handler(MissionError)
    async def mission_error(_: Request, err: MissionError):
        return _error(422, err.problems, source=err.path)

    @app.exception_handler(InvalidInput)
    async def invalid_input(_: Request, err: InvalidInput):
        return _error(422, str(err), field=err.field)

    @app.exception_handler(NotFound)
    async def not_found(_: Request, err: NotFound):
        return _error(404, str(err))

    @app.exception_handler(Conflict)
    async def conflict(_: Request, err: Conflict):
        return _error(409, str(err))

    @app.exception_handler(NavcoreError)
    async def navcore_error(_: Request, err: NavcoreError):
        return _error(422, str(err))

    @app.exception_handler(RequestValidationError)
    async def bad_request(_: Request, err: RequestValidationError):
        problems = [f"{'.'.join(str(p) for p in e['loc'])}: {e['msg'].removeprefix('Value error, ')}"
                    + (f" (got {e['input']!r})" if "input" in e and e["type"] != "missing" else "")
                    for e in err.errors()]
        return _error(422, problems)


def create_app(settings: Settings | None = None) -> FastAPI:
    """The ground-station app; `settings.api_token` must be set (see Settings.ensure_token)."""
    settings = settings or Settings()
    if not settings.api_token:
        settings, _ = settings.ensure_token()

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        if settings.viewer_port:
            try:
                viewer = Viewer(settings.host, settings.viewer_port, runs=app.state.runs)
                viewer.start()
                app.state.viewer = viewer
            except OSError as err:
                log.error("3D viewer not started: %s", err)
        if settings.demo_mission:
            try:
                mission = app.state.missions.load(settings.demo_mission)
                app.state.runs.create(settings.demo_mission, mission, "sim", settings.demo_speed)
            except NavcoreError as err:
                log.error("demo mission %s not started: %s", settings.demo_mission, err)
        yield
        app.state.runs.shutdown()
        if app.state.viewer is not None:
            app.state.viewer.stop()

    app = FastAPI(title="Landing station", version=__version__, lifespan=lifespan,
                  description="Safe landing site detection ground station; see docs/API.md.")
    app.state.settings = settings
    app.state.runs = RunManager(settings)
    app.state.missions = MissionStore(settings.missions_dir)
    app.state.viewer = None
    app.state.logs = LogStore(settings.logs_dir, int(settings.max_upload_mb * 1024 * 1024))
    _install_errors(app)
    if settings.cors_origins:
        app.add_middleware(CORSMiddleware, allow_origins=settings.cors_origins,
                           allow_methods=["*"], allow_headers=["*"])
    prefix = f"/api/{API_VERSION}"
    errors = {code: {"model": ErrorPublic, "description": text} for code, text in (
        (401, "missing or wrong token"), (404, "unknown id or name"),
        (409, "not allowed in the current state"), (422, "invalid input"))}
    for module in (health, missions, runs, maps, logs, ws, viewer_routes):
        app.include_router(module.router, prefix=prefix, responses=errors)
    if FRONTEND.is_dir():
        app.mount("/", StaticFiles(directory=FRONTEND, html=True), name="console")
    return app
