"""`python -m server [--host H] [--port P] [--demo MISSION]`: the ground station."""

from __future__ import annotations

import argparse
import logging

import uvicorn

from server.app import create_app
from server.settings import Settings


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="server", description=__doc__)
    p.add_argument("--host", help="bind address (LANDING_HOST, default 127.0.0.1)")
    p.add_argument("--port", type=int, help="port (LANDING_PORT, default 8000)")
    p.add_argument("--demo", help="mission to start as a sim run (LANDING_DEMO_MISSION)")
    p.add_argument("--speed", type=float, help="speed of the demo run (LANDING_DEMO_SPEED)")
    p.add_argument("--viewer-port", type=int, help="3D view port, 0 = off (LANDING_VIEWER_PORT)")
    args = p.parse_args(argv)
    overrides = {k: v for k, v in (("host", args.host), ("port", args.port),
                                   ("demo_mission", args.demo), ("demo_speed", args.speed),
                                   ("viewer_port", args.viewer_port))
                 if v is not None}
    settings, generated = Settings(**overrides).ensure_token()
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    url = f"http://{settings.host}:{settings.port}/"
    if generated:
        print(f"API token (set LANDING_API_TOKEN to choose one): {settings.api_token}", flush=True)
    print(f"console: {url}#token={settings.api_token}", flush=True)
    uvicorn.run(create_app(settings), host=settings.host, port=settings.port, log_level="info")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
