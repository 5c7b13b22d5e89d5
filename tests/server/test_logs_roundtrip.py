"""Round trips through the run log: a finished sim run's .mcap read back with CRC validation
holds every channel with the counts the run reported; replaying it (source "log") and feeding
its frames over the live ingest WebSocket both rebuild the same maps."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
from fastapi.testclient import TestClient

from navcore import logio
from navcore.config import Mission
from navcore.link import encode_depth_frame
from navcore.sim.source import SimulatedFlight

from conftest import (API, AUTH, TINY, TINY_FRAMES, assert_same_float_map, make_app, map_npy,
                      mission_of, run_to_end, start_run, wait_log_closed, wait_run)

TOPICS = (logio.TOPIC_DEPTH, logio.TOPIC_CALIBRATION, logio.TOPIC_POSE_ESTIMATE,
          logio.TOPIC_POSE_TRUTH, logio.TOPIC_TF, logio.TOPIC_ELEVATION, logio.TOPIC_LANDING,
          logio.TOPIC_SITES, logio.TOPIC_EVENTS)


@pytest.fixture(scope="module")
def orig(tmp_path_factory):
    """A client of an app holding one finished `tiny` sim run and its downloaded log."""
    root = tmp_path_factory.mktemp("roundtrip")
    with TestClient(make_app(root)) as c:
        run = run_to_end(c)
        path = root / "download.mcap"
        r = c.get(f"{API}/logs/{run['log']}")
        assert r.status_code == 200
        path.write_bytes(r.content)
        c.run, c.log_path, c.root = run, path, root
        yield c


def expected_detections(frame_times_ns: list[int], period_s: float) -> int:
    """Pipeline rule: detect on the first frame and whenever `period` has passed since."""
    last, n = None, 0
    for t in frame_times_ns:
        if last is None or t - last >= int(period_s * 1e9):
            last, n = t, n + 1
    return n


def test_log_has_every_channel_and_the_run_counts(orig):
    run = orig.run
    summary = logio.validate_log(orig.log_path)  # CRCs, summary statistics, mission metadata
    assert summary["truncated"] is False and summary["mission"] is True
    channels = summary["channels"]
    assert set(channels) == set(TOPICS)
    frames = run["counts"]["frames"]
    assert frames == run["frames_total"] == TINY_FRAMES
    assert channels[logio.TOPIC_DEPTH] == frames
    for topic in (logio.TOPIC_POSE_ESTIMATE, logio.TOPIC_POSE_TRUTH, logio.TOPIC_TF):
        assert channels[topic] == frames, topic
    assert channels[logio.TOPIC_CALIBRATION] == 1
    assert channels[logio.TOPIC_EVENTS] == run["counts"]["events"] == 2
    times = [f.t_ns for f in logio.iter_frames(orig.log_path)]
    detections = expected_detections(times, mission_of(TINY).pipeline.detect_period)
    assert detections == 5  # frames every 2/3 s, detection period 1 s
    for topic in (logio.TOPIC_ELEVATION, logio.TOPIC_LANDING, logio.TOPIC_SITES):
        assert channels[topic] == detections + 1, topic  # + the final detection at the end
    assert summary["messages"] == sum(channels.values())
    assert (summary["start_ns"], summary["end_ns"]) == (0, run["t_ns"])
    listed = next(e for e in orig.get(f"{API}/logs").json() if e["name"] == run["log"])
    assert listed["channels"] == channels and listed["messages"] == summary["messages"]


def test_log_metadata_events_and_frames_read_back(orig):
    run = orig.run
    info = logio.read_run_info(orig.log_path)
    assert info == {"id": run["id"], "mission": "tiny", "source": "sim", "log": None}
    mission = Mission.model_validate_json(logio.read_mission(orig.log_path))
    assert mission.model_dump() == mission_of(TINY).model_dump()
    events = list(logio.iter_events(orig.log_path))
    assert [e.kind for e in events] == ["run_started", "run_finished"]
    assert events[-1].t_ns == run["t_ns"]
    # the frames are bit-exact: the simulator run again gives the same depth and poses
    logged = list(logio.iter_frames(orig.log_path))
    simulated = list(SimulatedFlight(mission_of(TINY)).depth_frames())
    assert len(logged) == len(simulated) == TINY_FRAMES
    for a, b in zip(logged, simulated):
        assert a.t_ns == b.t_ns and a.intrinsics == b.intrinsics
        np.testing.assert_array_equal(a.depth_mm, b.depth_mm)
        np.testing.assert_array_equal(a.pose.T_world_camera, b.pose.T_world_camera)
        np.testing.assert_array_equal(a.truth.T_world_camera, b.truth.T_world_camera)
    # the last logged landing products are the run's final landing map
    landing = logio.read_landing(orig.log_path)
    label, headers = map_npy(orig, run["id"], "landing")
    assert landing.t_ns == int(headers["x-map-t-ns"])
    np.testing.assert_array_equal(landing.label, label)


def replay(client, log_name: str) -> dict:
    r = client.post(f"{API}/runs", json={"source": "log", "log": log_name, "speed": 100},
                    headers=AUTH)
    assert r.status_code == 201, r.text
    run = r.json()
    assert run["source"] == "log" and run["frames_total"] == TINY_FRAMES
    run = wait_run(client, run["id"])
    assert run["state"] == "finished", run
    return run


def assert_same_maps(client, run_a: str, run_b: str) -> None:
    elev_a, ha = map_npy(client, run_a)
    elev_b, hb = map_npy(client, run_b)
    for key in ("x-map-origin", "x-map-resolution", "x-map-shape"):
        assert ha[key] == hb[key], key
    assert_same_float_map(elev_a, elev_b, atol=1e-5)
    for layer in ("landing", "count"):
        a, _ = map_npy(client, run_a, layer)
        b, _ = map_npy(client, run_b, layer)
        np.testing.assert_array_equal(a, b, err_msg=layer)


def test_replay_reproduces_the_final_maps(orig):
    run = replay(orig, orig.run["log"])
    assert run["mission"] == "tiny"
    assert run["frame"] == TINY_FRAMES and run["t_ns"] == orig.run["t_ns"]
    assert run["counts"]["points_fused"] == orig.run["counts"]["points_fused"]
    assert_same_maps(orig, orig.run["id"], run["id"])
    # the replay records its own complete log with the same frames
    entry = wait_log_closed(orig, run["log"])
    assert entry["channels"][logio.TOPIC_DEPTH] == TINY_FRAMES
    assert logio.read_run_info(orig.root / "logs" / run["log"])["log"] == orig.run["log"]


def test_replay_of_an_uploaded_log(orig):
    r = orig.post(f"{API}/logs", params={"name": "flight-upload.mcap"},
                  content=orig.log_path.read_bytes(), headers=AUTH)
    assert r.status_code in (201, 409), r.text
    run = replay(orig, "flight-upload.mcap")
    assert_same_maps(orig, orig.run["id"], run["id"])


def test_live_ingest_reproduces_the_replay(orig):
    reference = replay(orig, orig.run["log"])
    run = start_run(orig, source="live", speed=100.0)
    rid = run["id"]
    assert run["source"] == "live" and run["frames_total"] is None
    with orig.websocket_connect(f"{API}/runs/{rid}/ingest?token=t") as ws:
        for i, frame in enumerate(logio.iter_frames(orig.log_path)):
            ws.send_bytes(encode_depth_frame(frame))
            # one frame at a time: wait until it is fused, so none is dropped
            wait_run(orig, rid, ("running",), pred=lambda r, n=i + 1: r["frame"] >= n)
        ws.send_text(json.dumps({"type": "end"}))
    end = wait_run(orig, rid)
    assert end["state"] == "finished"
    assert end["frame"] == TINY_FRAMES and end["health"]["frames_dropped"] == 0
    assert end["t_ns"] == orig.run["t_ns"]
    assert_same_maps(orig, reference["id"], rid)
    entry = wait_log_closed(orig, end["log"])
    assert entry["channels"][logio.TOPIC_DEPTH] == TINY_FRAMES
    assert entry["channels"][logio.TOPIC_POSE_TRUTH] == TINY_FRAMES  # truth travels the link


def test_replay_of_a_size_frequency_rock_mission(tmp_path):
    """missions/rockfield (the demo) draws rocks from `sfd`: its log must replay too."""
    with TestClient(make_app(tmp_path)) as client:
        run = run_to_end(client, "tiny_sfd")
        r = client.post(f"{API}/runs", json={"source": "log", "log": run["log"], "speed": 100},
                        headers=AUTH)
        assert r.status_code == 201, r.text
        again = wait_run(client, r.json()["id"])
        assert again["state"] == "finished"
        assert_same_maps(client, run["id"], again["id"])


def test_log_is_complete_once_run_reports_finished(tmp_path, monkeypatch):
    """When GET /runs/{id} first says "finished" (and run_finished has been pushed), the log
    it names must already be complete. Closing is slowed down here to make the ordering
    observable: the log must be closed before the state changes, not after."""
    original_close = logio.LogWriter.close

    def slow_close(self):
        time.sleep(0.5)
        original_close(self)

    monkeypatch.setattr(logio.LogWriter, "close", slow_close)
    with TestClient(make_app(tmp_path)) as client:
        run = start_run(client)
        run = wait_run(client, run["id"])
        assert run["state"] == "finished"
        r = client.get(f"{API}/logs/{run['log']}")
        path = tmp_path / "early.mcap"
        path.write_bytes(r.content)
        try:
            summary = logio.validate_log(path)
        except logio.LogError as err:
            pytest.fail(f"state is 'finished' but the log is not complete yet: {err}")
        assert summary["channels"][logio.TOPIC_DEPTH] == TINY_FRAMES


# A stereo-mode flight: rendered 160 x 120 images through tracker, VIO, BA and SGM.
TINY_STEREO = TINY.replace("name: tiny", "name: tiny_stereo").replace(
    "depth: simulated", "depth: stereo\nvio: {init_frames: 4}").replace(
    "frame_rate: 1.5", "frame_rate: 8.0\n  hover_s: 1.0")


def test_stereo_run_logs_its_baselines_and_replays_to_the_same_maps(tmp_path):
    """A `depth: stereo` sim run: its depth frames carry their own baselines into the log,
    and a replay of the log (which knows nothing of images or VIO) rebuilds the same maps."""
    with TestClient(make_app(tmp_path)) as client:
        (tmp_path / "missions" / "tiny_stereo.yaml").write_text(TINY_STEREO)
        run = run_to_end(client, "tiny_stereo")
        frames = list(logio.iter_frames(tmp_path / "logs" / run["log"]))
        assert len(frames) == run["frames_total"] > 40
        baselines = [f.baseline_m for f in frames if f.baseline_m is not None]
        # hovers and the first half metre of the leg have no pair within the baseline band
        assert len(baselines) >= 20
        assert all(0.1 * 4.5 <= b <= 0.5 * 5.5 for b in baselines)  # the pair band x height
        # frames without a stereo pair carry no depth (nothing entered the map from them)
        assert all(not f.depth_mm.any() for f in frames if f.baseline_m is None)
        r = client.post(f"{API}/runs", json={"source": "log", "log": run["log"], "speed": 100},
                        headers=AUTH)
        assert r.status_code == 201, r.text
        again = wait_run(client, r.json()["id"])
        assert again["state"] == "finished"
        assert again["counts"]["points_fused"] == run["counts"]["points_fused"] > 0
        assert_same_maps(client, run["id"], again["id"])
