"""`python -m navcore feed` against a real server: a recorded log played into a live run."""

from __future__ import annotations

import io
import subprocess
import sys
import time
from pathlib import Path

import httpx
import numpy as np
import pytest

from navcore import logio
from server.process import ServerProcess

ROOT = Path(__file__).resolve().parents[2]
TOKEN = "feed-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
MISSION = """\
# Tiny flight for the feed test.
name: feedtiny
terrain:
  size: [12.0, 12.0]
  resolution: 0.05
  plane: {slope_deg: 3.0}
  rocks: {density: 0.1, diameter: 0.4}
  seed: 4
flight:
  waypoints: [[3.0, 6.0, 5.0], [9.0, 6.0, 5.0]]
  speed: 2.0
  frame_rate: 2.0
camera: {width: 160, height: 120, hfov_deg: 100}
map: {layers: 3, resolution: 0.1, size: 128}
pipeline: {detect_period: 1.0}
"""


@pytest.fixture()
def recorded(tmp_path) -> tuple[Path, Path]:
    """A mission file and the log and products of its CLI run."""
    missions = tmp_path / "missions"
    missions.mkdir()
    (missions / "feedtiny.yaml").write_text(MISSION)
    log = tmp_path / "flight.mcap"
    subprocess.run([sys.executable, "-m", "navcore", "run", str(missions / "feedtiny.yaml"),
                    "--out", str(tmp_path / "cli"), "--record", str(log), "--quiet"],
                   cwd=ROOT, check=True, capture_output=True)
    return missions, log


@pytest.fixture()
def server(tmp_path, recorded):
    with ServerProcess({"feedtiny": MISSION}, TOKEN, root=tmp_path / "srv") as srv:
        yield srv.url, srv.port


def test_feed_plays_the_log_into_a_live_run(tmp_path, recorded, server):
    _, log = recorded
    url, port = server
    run = httpx.post(f"{url}/api/v1/runs", json={"mission": "feedtiny", "source": "live"},
                     headers=AUTH, timeout=10).json()
    ingest = f"ws://127.0.0.1:{port}/api/v1/runs/{run['id']}/ingest?token={TOKEN}"
    out = subprocess.run([sys.executable, "-m", "navcore", "feed", str(log), "--url", ingest,
                          "--speed", "4"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    frames = logio.frame_count(log)
    assert f'"frames_sent": {frames}' in out.stdout
    for _ in range(100):
        state = httpx.get(f"{url}/api/v1/runs/{run['id']}", timeout=5).json()
        if state["state"] == "finished":
            break
        time.sleep(0.1)
    assert state["state"] == "finished"
    assert state["counts"]["frames"] + state["health"]["frames_dropped"] == frames
    if state["health"]["frames_dropped"] == 0:  # every frame fused: the CLI's map exactly
        r = httpx.get(f"{url}/api/v1/runs/{run['id']}/map", params={"format": "npy"}, timeout=10)
        live = np.load(io.BytesIO(r.content))
        cli = np.load(tmp_path / "cli" / "elevation.npy")
        np.testing.assert_array_equal(np.isnan(live), np.isnan(cli))
        np.testing.assert_allclose(live, cli, atol=1e-5, equal_nan=True)


def test_feed_rejects_a_bad_url(recorded):
    _, log = recorded
    out = subprocess.run([sys.executable, "-m", "navcore", "feed", str(log), "--url", "http://x"],
                         cwd=ROOT, capture_output=True, text=True, timeout=30)
    assert out.returncode == 2
    assert "url" in out.stderr and "Traceback" not in out.stderr
