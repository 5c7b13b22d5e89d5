"""Fixtures of the server tests: the real app over a temporary copy of missions/, small fast
missions, and helpers that wait for runs and read WebSocket messages with a timeout.

Every app is `server.app.create_app(Settings(...))` with token "t", its own missions dir (a
copy of the repository's missions/ plus the small missions below) and its own logs dir; a
`TestClient` used as a context manager runs the lifespan, so runs are stopped at exit.
"""

from __future__ import annotations

import contextlib
import io
import json
import shutil
import time
from pathlib import Path

import anyio
import numpy as np
import pytest
from fastapi.testclient import TestClient

from server.app import create_app
from server.settings import Settings

REPO = Path(__file__).resolve().parents[2]
API = "/api/v1"
TOKEN = "t"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
TERMINAL = ("finished", "stopped", "failed")

# A 12 m x 12 m flat generated terrain at 5 cm with 0.4 m rocks (0.2 m tall), flown east at
# 5 m for 6 s at 1.5 frames/s: 10 frames of a 160 x 120 camera into a 128-cell map at 0.1 m.
TINY = """\
# Tiny test mission: flat ground with a few 0.4 m rocks, 10 frames.
name: tiny
terrain:
  size: [12.0, 12.0]
  resolution: 0.05
  origin: [0.0, 0.0]
  rocks: {density: 0.05, diameter: 0.4}
  seed: 3
flight:
  waypoints: [[3.0, 6.0, 5.0], [9.0, 6.0, 5.0]]
  speed: 1.0
  frame_rate: 1.5
depth: simulated
camera: {width: 160, height: 120, hfov_deg: 90}
map: {layers: 3, resolution: 0.1, size: 128}
detector: {safety_radius: 0.6, keep_out_radius: 0.4, slope_max_deg: 10,
           rock_radius: 0.25, roughness_max: 0.1}
pipeline: {detect_period: 1.0}
seed: 1
"""
TINY_FRAMES = 10

# The same flight over rocks drawn from a size-frequency distribution (as missions/rockfield).
TINY_SFD = TINY.replace("name: tiny", "name: tiny_sfd").replace(
    "rocks: {density: 0.05, diameter: 0.4}",
    "rocks: {density: 0.05, sfd: {d_min: 0.2, d_max: 0.5, exponent: 2.0}}")

# A longer flight (4 legs at 4 frames/s, 81 frames) for the stalled-client test.
LONG = TINY.replace("name: tiny", "name: long").replace(
    "waypoints: [[3.0, 6.0, 5.0], [9.0, 6.0, 5.0]]",
    "waypoints: [[2.0, 4.0, 5.0], [10.0, 4.0, 5.0], [10.0, 8.0, 5.0], [2.0, 8.0, 5.0]]").replace(
    "frame_rate: 1.5", "frame_rate: 4.0")

# A mission file that does not validate (negative speed), listed with valid = false.
BROKEN = TINY.replace("name: tiny", "name: broken").replace("speed: 1.0", "speed: -1.0")

SMALL_MISSIONS = {"tiny": TINY, "tiny_sfd": TINY_SFD, "long": LONG, "broken": BROKEN}


def make_missions_dir(root: Path) -> Path:
    """A copy of the repository's missions/ (terrains included) plus the small missions."""
    missions = root / "missions"
    shutil.copytree(REPO / "missions", missions)
    for name, text in SMALL_MISSIONS.items():
        (missions / f"{name}.yaml").write_text(text)
    return missions


def make_app(root: Path, **settings):
    """The real app over `root`/missions (fresh copy) and `root`/logs."""
    root.mkdir(parents=True, exist_ok=True)
    values = dict(api_token=TOKEN, missions_dir=make_missions_dir(root), logs_dir=root / "logs",
                  demo_mission="", viewer_port=0)  # no viser 3D view (tests/server/test_viewer.py)
    values.update(settings)
    return create_app(Settings(**values))


@pytest.fixture
def app(tmp_path):
    return make_app(tmp_path)


@pytest.fixture
def client(app):
    with TestClient(app) as c:
        yield c


# --------------------------------------------------------------------------- runs
def start_run(client: TestClient, mission: str = "tiny", speed: float = 100.0,
              source: str = "sim", **extra) -> dict:
    body = {"mission": mission, "source": source, "speed": speed, **extra}
    r = client.post(f"{API}/runs", json=body, headers=AUTH)
    assert r.status_code == 201, r.text
    return r.json()


def wait_run(client: TestClient, run_id: str, states=TERMINAL, timeout: float = 30.0,
             pred=None) -> dict:
    """Poll GET /runs/{id} until its state is in `states` (and `pred(run)` holds)."""
    deadline = time.monotonic() + timeout
    while True:
        run = client.get(f"{API}/runs/{run_id}").json()
        if run["state"] in states and (pred is None or pred(run)):
            return run
        assert time.monotonic() < deadline, f"run {run_id} still {run['state']}: {run}"
        time.sleep(0.02)


def wait_log_closed(client: TestClient, name: str, timeout: float = 10.0) -> dict:
    """Poll GET /logs until `name` is listed and validates (no `error`).

    A run publishes state "finished" before its worker has closed the log (see the report of
    test_logs_roundtrip.py::test_log_is_complete_once_run_reports_finished), so tests that
    only need the finished log wait for it here rather than racing the close."""
    deadline = time.monotonic() + timeout
    while True:
        entry = next((e for e in client.get(f"{API}/logs").json() if e["name"] == name), None)
        if entry is not None and entry["error"] is None:
            return entry
        assert time.monotonic() < deadline, f"log {name} not complete: {entry}"
        time.sleep(0.02)


def run_to_end(client: TestClient, mission: str = "tiny", speed: float = 100.0, **extra) -> dict:
    """Start a run, wait until it finished and its log is closed; the final run record."""
    run = start_run(client, mission, speed, **extra)
    run = wait_run(client, run["id"])
    assert run["state"] == "finished", run
    wait_log_closed(client, run["log"])
    return run


def get_npy(client: TestClient, url: str, **params) -> tuple[np.ndarray, dict]:
    r = client.get(url, params={**params, "format": "npy"})
    assert r.status_code == 200, r.text
    assert r.headers["content-type"] == "application/x-npy"
    return np.load(io.BytesIO(r.content), allow_pickle=False), r.headers


def map_npy(client: TestClient, run_id: str, layer: str = "elevation"):
    return get_npy(client, f"{API}/runs/{run_id}/map", layer=layer)


def assert_same_float_map(a: np.ndarray, b: np.ndarray, atol: float = 1e-5) -> None:
    assert a.shape == b.shape
    assert np.array_equal(np.isnan(a), np.isnan(b)), "NaN positions differ"
    ok = ~np.isnan(a)
    assert ok.any()
    np.testing.assert_allclose(a[ok], b[ok], atol=atol, rtol=0)


# --------------------------------------------------------------------------- websockets
def ws_receive(ws, timeout: float = 10.0) -> dict:
    """The next ASGI message the server sent on a TestClient WebSocket, or fail after
    `timeout` s (TestClient's own receive waits forever)."""
    async def get():
        with anyio.fail_after(timeout):
            return await ws._send_rx.receive()
    return ws.portal.call(get)


def ws_close(client: TestClient, url: str, timeout: float = 10.0) -> tuple[int, str]:
    """(code, reason) with which the server closes a WebSocket to `url` before sending
    anything: a close after accepting, or a refused handshake."""
    from starlette.websockets import WebSocketDisconnect
    try:
        with client.websocket_connect(url) as ws:
            message = ws_receive(ws, timeout)
    except WebSocketDisconnect as err:
        return err.code, err.reason
    assert message["type"] == "websocket.close", f"expected a close, got {message}"
    return message.get("code", 1000), message.get("reason") or ""


def decode(message: dict):
    """('json', dict) for a text message, ('binary', bytes) for a binary one,
    ('close', code) for a close."""
    if message["type"] == "websocket.close":
        return "close", message.get("code", 1000)
    if message.get("text") is not None:
        return "json", json.loads(message["text"])
    return "binary", message["bytes"]


@pytest.fixture(scope="session")
def message_schemas(tmp_path_factory) -> dict:
    """GET /api/v1/schemas/messages of a fresh app."""
    with TestClient(make_app(tmp_path_factory.mktemp("schemas"))) as c:
        r = c.get(f"{API}/schemas/messages")
        assert r.status_code == 200
        return r.json()


# --------------------------------------------------------------------------- ground truth
def mission_of(text: str):
    """The validated Mission of a YAML text (terrain relative to the repository's missions)."""
    import yaml

    from navcore.config import mission_from_dict
    return mission_from_dict(yaml.safe_load(text), "test", str(REPO / "missions"))


def rocks_of(text: str) -> np.ndarray:
    """(N, 3) rock centres x, y and diameters [m] of a generated mission terrain."""
    from navcore.sim.terrain import generate_world
    return generate_world(mission_of(text).terrain).rocks_xyd


def parse_xy(header: str) -> tuple[float, float]:
    x, y = header.split(",")
    return float(x), float(y)


def cell_index(x: float, y: float, origin: tuple[float, float], resolution: float) -> tuple[int, int]:
    """(row, col) of world (x, y) in an array whose cell [0, 0] is centred at `origin`
    (row = +y, col = +x), the documented map convention."""
    return (int(np.floor((y - origin[1]) / resolution + 0.5)),
            int(np.floor((x - origin[0]) / resolution + 0.5)))


# --------------------------------------------------------------------------- real server
@contextlib.contextmanager
def serve(app, sndbuf: int | None = None):
    """Run `app` under uvicorn (its default WebSocket implementation, as `python -m server`)
    on a free local port in a thread; yields the
    port. `sndbuf` [bytes] fixes the send buffer of the accepted sockets (inherited from the
    listening socket), so a client that stops reading stalls the server's writes soon."""
    import socket
    import threading

    import uvicorn

    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    if sndbuf:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, sndbuf)
    sock.bind(("127.0.0.1", 0))
    sock.listen(16)
    server = uvicorn.Server(uvicorn.Config(app, log_level="warning", lifespan="on",
                                           timeout_graceful_shutdown=2))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    deadline = time.monotonic() + 10
    while not server.started:
        assert thread.is_alive() and time.monotonic() < deadline, "uvicorn did not start"
        time.sleep(0.01)
    try:
        yield sock.getsockname()[1]
    finally:
        server.should_exit = True
        thread.join(15)
        sock.close()
