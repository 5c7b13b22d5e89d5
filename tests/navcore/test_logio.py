"""navcore.logio: MCAP record / replay round trips, crash recovery and corruption errors."""

from __future__ import annotations

import base64
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import NonSeekingReader, make_reader
from mcap.stream_reader import CRCValidationError
from mcap.writer import Writer

from navcore import logio
from navcore.config import Mission, load_mission
from navcore.detect import LandingMap
from navcore.errors import InvalidInput, NavcoreError
from navcore.geometry import nadir_pose
from navcore.logio import LogError, LogWriter
from navcore.types import DepthFrame, LandingSite, PoseStamped

MISSION_FILE = Path(__file__).resolve().parents[2] / "missions" / "rockfield.yaml"
H, W = 24, 32
INTR = (W, H, 30.5, 15.5, 11.5)
N_FRAMES = 12
DT_NS = 500_000_000
T0_NS = 1_700_000_000_123_456_789


def _rot(axis: int, a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    i, j = [k for k in range(3) if k != axis]
    R = np.eye(3)
    R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
    return R


def random_pose(rng: np.random.Generator) -> np.ndarray:
    """A nadir camera with random yaw, tilted by up to ~6°, somewhere over the terrain."""
    T = nadir_pose(*rng.uniform([0, 0, 4], [30, 30, 7]), yaw_rad=rng.uniform(-math.pi, math.pi))
    T[:3, :3] = _rot(0, rng.normal(0, 0.05)) @ _rot(1, rng.normal(0, 0.05)) @ T[:3, :3]
    return T


def make_frames(n: int = N_FRAMES, seed: int = 0, intr=INTR, t0: int = T0_NS,
                truth: bool = True) -> list[DepthFrame]:
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        t = t0 + k * DT_NS
        T_est = random_pose(rng)
        T_true = T_est.copy()
        T_true[:3, 3] += rng.normal(0, 0.02, 3)
        depth = rng.integers(0, 65536, size=(intr[1], intr[0]), dtype=np.uint16)
        out.append(DepthFrame(t, PoseStamped(t, T_est), depth, intr,
                              PoseStamped(t, T_true) if truth else None))
    return out


def make_landing_map(n: int = 20, seed: int = 1) -> LandingMap:
    rng = np.random.default_rng(seed)
    elev = rng.normal(0, 0.3, (n, n)).astype(np.float32)
    elev[rng.random((n, n)) < 0.3] = np.nan
    label = rng.integers(0, 5, (n, n), dtype=np.uint8)
    f32 = np.full((n, n), np.nan, np.float32)
    sites = [LandingSite(x=3.2, y=4.5, z=0.12, clearance_m=1.1, slope_deg=2.5,
                         roughness_m=0.01, confidence=0.9, score=0.8, id=0),
             LandingSite(x=7.0, y=1.0, z=float("nan"), clearance_m=0.7, slope_deg=9.0,
                         roughness_m=0.04, confidence=0.5, score=0.3, failed=["slope"], id=1)]
    return LandingMap(label=label, fail=np.zeros((n, n), np.uint8), slope_deg=f32,
                      roughness_m=f32, confidence=f32, clearance_m=f32, elevation=elev,
                      origin=(10.03, -2.71), resolution=0.06, t_ns=T0_NS, sites=sites)


@pytest.fixture(scope="module")
def mission() -> Mission:
    return load_mission(MISSION_FILE)


@pytest.fixture(scope="module")
def logged(tmp_path_factory, mission):
    """A closed log of N frames, one landing map and three events."""
    path = tmp_path_factory.mktemp("logio") / "run.mcap"
    frames = make_frames()
    lmap = make_landing_map()
    events = [(T0_NS, "state", "takeoff", None),
              (T0_NS + 3 * DT_NS, "query", "circle", {"r_m": 2.5, "xy": np.array([1.0, 2.0])}),
              (T0_NS + 11 * DT_NS, "warning", "low confidence", {"v": float("nan")})]
    t_land = T0_NS + 7 * DT_NS
    with LogWriter(path, mission.model_dump_json(), {"source": "test", "seed": 3},
                   chunk_size=8 * 1024) as w:
        for k, fr in enumerate(frames):
            w.write_frame(fr)
            for ev in events:
                if ev[0] == fr.t_ns:
                    w.write_event(*ev)
            if fr.t_ns == t_land:
                w.write_landing(t_land, lmap)
        counts = dict(w.counts)
    return {"path": path, "frames": frames, "lmap": lmap, "t_land": t_land, "events": events,
            "counts": counts}


# --------------------------------------------------------------------------- round trips
def test_validate_counts_match_writer(logged):
    info = logio.validate_log(logged["path"])
    assert info["channels"] == logged["counts"]
    assert info["messages"] == sum(logged["counts"].values())
    assert logged["counts"][logio.TOPIC_DEPTH] == N_FRAMES
    assert logged["counts"][logio.TOPIC_CALIBRATION] == 1
    assert logged["counts"][logio.TOPIC_POSE_TRUTH] == N_FRAMES
    assert logged["counts"][logio.TOPIC_EVENTS] == 3
    assert logged["counts"][logio.TOPIC_ELEVATION] == logged["counts"][logio.TOPIC_SITES] == 1
    assert info["start_ns"] == T0_NS and info["end_ns"] == T0_NS + (N_FRAMES - 1) * DT_NS
    assert info["mission"] is True and info["truncated"] is False
    assert info["chunks"] >= 3  # 8 KiB chunks
    assert logio.frame_count(logged["path"]) == N_FRAMES


def test_frames_round_trip_bit_exact(logged):
    got = list(logio.iter_frames(logged["path"]))
    assert len(got) == N_FRAMES
    for a, b in zip(logged["frames"], got):
        assert b.t_ns == a.t_ns and b.pose.t_ns == a.pose.t_ns
        assert b.depth_mm.dtype == np.uint16 and b.depth_mm.shape == (H, W)
        assert np.array_equal(b.depth_mm, a.depth_mm)
        assert np.array_equal(b.pose.T_world_camera, a.pose.T_world_camera)
        assert np.array_equal(b.truth.T_world_camera, a.truth.T_world_camera)
        assert b.intrinsics == INTR


def test_seek_returns_suffix(logged):
    frames, path = logged["frames"], logged["path"]
    got = [f.t_ns for f in logio.iter_frames(path, start_ns=frames[5].t_ns)]
    assert got == [f.t_ns for f in frames[5:]]
    between = frames[5].t_ns + 1
    assert [f.t_ns for f in logio.iter_frames(path, start_ns=between)] == \
        [f.t_ns for f in frames[6:]]
    assert list(logio.iter_frames(path, start_ns=frames[-1].t_ns + 1)) == []
    last = list(logio.iter_frames(path, start_ns=frames[-1].t_ns))
    assert len(last) == 1 and np.array_equal(last[0].depth_mm, frames[-1].depth_mm)
    assert last[0].intrinsics == INTR  # calibration from before the seek point


def test_mission_and_run_info_round_trip(logged, mission, tmp_path):
    assert logio.read_mission(logged["path"]) == mission.model_dump_json()  # verbatim
    assert logio.read_run_info(logged["path"]) == {"source": "test", "seed": 3}
    other = load_mission(MISSION_FILE.with_name("crater_rim.yaml"))
    path = tmp_path / "crater.mcap"
    with LogWriter(path, other.model_dump_json(), {"nested": {"a": [1, 2.5]}}):
        pass
    back = Mission.model_validate_json(logio.read_mission(path))
    assert back.model_dump() == other.model_dump()
    assert logio.read_run_info(path) == {"nested": {"a": [1, 2.5]}}


def test_landing_round_trip(logged):
    got = logio.read_landing(logged["path"])
    lmap = logged["lmap"]
    assert got is not None and got.t_ns == logged["t_land"]
    assert got.elevation.dtype == np.float32 and got.label.dtype == np.uint8
    assert np.array_equal(np.isnan(got.elevation), np.isnan(lmap.elevation))
    assert np.array_equal(got.elevation.view(np.uint32), lmap.elevation.view(np.uint32))
    assert np.array_equal(got.label, lmap.label)
    assert got.origin == lmap.origin and got.resolution == lmap.resolution
    assert [s.id for s in got.sites] == [0, 1]
    assert got.sites[0].x == 3.2 and got.sites[1].failed == ["slope"]
    assert math.isnan(got.sites[1].z)


def test_landing_written_twice_at_one_time_reads_the_last(tmp_path, mission):
    path = tmp_path / "twice.mcap"
    first, second = make_landing_map(seed=1), make_landing_map(seed=2)
    with LogWriter(path, mission.model_dump_json()) as w:
        w.write_landing(T0_NS, make_landing_map(seed=3))
        w.write_landing(T0_NS + 5, first)
        w.write_landing(T0_NS + 5, second)  # e.g. a final detection at the last frame's time
    got = logio.read_landing(path)
    assert got.t_ns == T0_NS + 5 and np.array_equal(got.label, second.label)
    cut = tmp_path / "twice_cut.mcap"  # the same through the truncated-file path
    cut.write_bytes(path.read_bytes()[:-1])
    with pytest.raises(LogError, match="truncated"):
        logio.read_landing(cut)
    got = logio.read_landing(cut, allow_truncated=True)
    assert got.t_ns == T0_NS + 5 and np.array_equal(got.label, second.label)


def test_events_round_trip(logged):
    got = list(logio.iter_events(logged["path"]))
    assert [(e.t_ns, e.kind, e.message) for e in got] == \
        [(t, k, m) for t, k, m, _ in logged["events"]]
    assert got[0].data is None
    assert got[1].data == {"r_m": 2.5, "xy": [1.0, 2.0]}
    assert got[2].data == {"v": None}  # NaN is not JSON: written as null


def test_landing_absent_gives_none(tmp_path, mission):
    path = tmp_path / "nolanding.mcap"
    with LogWriter(path, mission.model_dump_json()) as w:
        w.write_frame(make_frames(1)[0])
    assert logio.read_landing(path) is None
    assert list(logio.iter_events(path)) == []
    assert logio.read_run_info(path) == {}


# --------------------------------------------------------------------------- the file itself
def test_independent_mcap_reader_sees_foxglove_messages(logged):
    with open(logged["path"], "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        assert summary.statistics.message_count == sum(logged["counts"].values())
        assert summary.chunk_indexes and all(c.compression == "zstd"
                                             for c in summary.chunk_indexes)
        assert all(c.message_index_offsets for c in summary.chunk_indexes)
        names = {s.name for s in summary.schemas.values()}
        assert names == {"foxglove.RawImage", "foxglove.CameraCalibration",
                         "foxglove.PoseInFrame", "foxglove.FrameTransform", "foxglove.Grid",
                         "navcore.Sites", "navcore.Event"}
        for s in summary.schemas.values():
            assert s.encoding == "jsonschema"
            doc = json.loads(s.data)
            assert doc["title"] == s.name and doc["type"] == "object" and doc["properties"]
        assert {c.message_encoding for c in summary.channels.values()} == {"json"}
        md = {m.name: m.metadata for m in reader.iter_metadata()}
        assert set(md) == {"mission", "run"} and json.loads(md["mission"]["json"])
        by_topic: dict[str, list] = {}
        for schema, channel, msg in reader.iter_messages():
            assert msg.publish_time == msg.log_time
            by_topic.setdefault(channel.topic, []).append((schema.name, msg))
    assert {t: len(v) for t, v in by_topic.items()} == \
        {t: n for t, n in logged["counts"].items() if n}
    # depth: a Foxglove 16UC1 image of the frame's bytes
    name, msg = by_topic[logio.TOPIC_DEPTH][0]
    img = json.loads(msg.data)
    frame0 = logged["frames"][0]
    assert name == "foxglove.RawImage" and img["encoding"] == "16UC1"
    assert img["frame_id"] == "camera" and img["step"] == W * 2
    assert (img["width"], img["height"]) == (W, H)
    assert img["timestamp"] == {"sec": T0_NS // 10**9, "nsec": T0_NS % 10**9}
    assert base64.b64decode(img["data"]) == frame0.depth_mm.astype("<u2").tobytes()
    cal = json.loads(by_topic[logio.TOPIC_CALIBRATION][0][1].data)
    assert cal["K"] == [30.5, 0, 15.5, 0, 30.5, 11.5, 0, 0, 1]
    assert cal["P"][:4] == [30.5, 0, 15.5, 0] and cal["D"] == [0] * 5
    assert cal["distortion_model"] == "plumb_bob"
    tf = json.loads(by_topic[logio.TOPIC_TF][0][1].data)
    assert (tf["parent_frame_id"], tf["child_frame_id"]) == ("world", "camera")
    assert tf["translation"]["x"] == frame0.pose.T_world_camera[0, 3]
    pose = json.loads(by_topic[logio.TOPIC_POSE_ESTIMATE][0][1].data)
    assert pose["frame_id"] == "world"
    q = pose["pose"]["orientation"]
    assert math.isclose(q["x"] ** 2 + q["y"] ** 2 + q["z"] ** 2 + q["w"] ** 2, 1.0,
                        rel_tol=1e-15)


def test_grid_messages_decode_to_the_map(logged):
    lmap = logged["lmap"]
    with open(logged["path"], "rb") as f:
        reader = make_reader(f)
        msgs = {ch.topic: json.loads(m.data) for _, ch, m in
                reader.iter_messages(topics=[logio.TOPIC_ELEVATION, logio.TOPIC_LANDING])}
    n = lmap.elevation.shape[0]
    elev, land = msgs[logio.TOPIC_ELEVATION], msgs[logio.TOPIC_LANDING]
    assert elev["fields"] == [{"name": "elevation", "offset": 0, "type": 7}]  # FLOAT32
    assert land["fields"] == [{"name": "label", "offset": 0, "type": 1}]  # UINT8
    assert (elev["column_count"], elev["cell_stride"], elev["row_stride"]) == (n, 4, 4 * n)
    assert (land["column_count"], land["cell_stride"], land["row_stride"]) == (n, 1, n)
    assert elev["cell_size"] == {"x": 0.06, "y": 0.06} and elev["frame_id"] == "world"
    # pose = corner of cell [0, 0]: half a cell below-left of the origin (its centre)
    assert math.isclose(elev["pose"]["position"]["x"], 10.03 - 0.03, abs_tol=1e-12)
    assert math.isclose(elev["pose"]["position"]["y"], -2.71 - 0.03, abs_tol=1e-12)
    assert elev["pose"]["orientation"] == {"x": 0, "y": 0, "z": 0, "w": 1}
    e = np.frombuffer(base64.b64decode(elev["data"]), "<f4").reshape(-1, elev["column_count"])
    lab = np.frombuffer(base64.b64decode(land["data"]), "u1").reshape(-1, n)
    assert np.array_equal(np.isnan(e), np.isnan(lmap.elevation))
    assert np.array_equal(e[~np.isnan(e)], lmap.elevation[~np.isnan(lmap.elevation)])
    assert np.array_equal(lab, lmap.label)
    # decoding from the Foxglove fields alone (no navcore extension) gives the same grid
    del elev["origin"]
    vals, origin, res = logio.decode_grid(elev)
    assert np.array_equal(vals.view(np.uint32), lmap.elevation.view(np.uint32))
    assert np.allclose(origin, lmap.origin, atol=1e-12) and res == 0.06


# --------------------------------------------------------------------------- poses
def test_quaternion_known_answers():
    assert logio.quaternion_from_rotation(np.eye(3)) == (0.0, 0.0, 0.0, 1.0)
    # nadir, yaw 0: image x east, image y south, optical axis down = 180° about x
    assert logio.quaternion_from_rotation(nadir_pose(0, 0, 5)[:3, :3]) == (1.0, 0.0, 0.0, 0.0)
    q = logio.quaternion_from_rotation(_rot(2, math.pi / 2))
    assert np.allclose(q, (0, 0, math.sqrt(0.5), math.sqrt(0.5)), atol=1e-16)


def test_quaternion_path_reproduces_pose_within_1e12():
    rng = np.random.default_rng(5)
    for k in range(500):
        T = random_pose(rng)
        if k % 4 == 0:  # arbitrary rotations, every Shepperd branch
            a = rng.uniform(-math.pi, math.pi, 3)
            T[:3, :3] = _rot(0, a[0]) @ _rot(1, a[1]) @ _rot(2, a[2])
        msg = logio.encode_pose_in_frame(PoseStamped(0, T))
        msg = json.loads(json.dumps(msg))
        assert np.array_equal(logio.decode_pose(msg), T)  # exact via the 4x4 extension
        del msg["T_world_camera"]  # what a Foxglove-only reader has
        assert np.abs(logio.decode_pose(msg) - T).max() < 1e-12


# --------------------------------------------------------------------------- calibration changes
def test_calibration_written_once_per_change(tmp_path, mission):
    intr2 = (W, H, 40.0, 16.0, 12.0)
    frames = make_frames(4) + make_frames(3, seed=9, intr=intr2, t0=T0_NS + 4 * DT_NS)
    frames += make_frames(2, seed=10, intr=INTR, t0=T0_NS + 7 * DT_NS, truth=False)
    path = tmp_path / "cal.mcap"
    with LogWriter(path, mission.model_dump_json(), chunk_size=4096) as w:
        for fr in frames:
            w.write_frame(fr)
    assert w.counts[logio.TOPIC_CALIBRATION] == 3
    assert w.counts[logio.TOPIC_POSE_TRUTH] == 7
    got = list(logio.iter_frames(path))
    assert [f.intrinsics for f in got] == [f.intrinsics for f in frames]
    assert [f.truth is None for f in got] == [f.truth is None for f in frames]
    seek = list(logio.iter_frames(path, start_ns=frames[5].t_ns))
    assert [f.intrinsics for f in seek] == [intr2, intr2, INTR, INTR]


def test_stereo_baseline_round_trips_through_the_calibration(tmp_path, mission):
    """Stereo depth carries its own baseline (P[3] = -f·B); simulated depth has none."""
    from dataclasses import replace

    from navcore.depth import range_image

    frames = make_frames(3)
    frames = [replace(frames[0], baseline_m=1.75), replace(frames[1], baseline_m=2.5), frames[2]]
    path = tmp_path / "stereo.mcap"
    with LogWriter(path, mission.model_dump_json()) as w:
        for fr in frames:
            w.write_frame(fr)
    got = list(logio.iter_frames(path))
    assert got[0].baseline_m == pytest.approx(1.75, rel=1e-12)
    assert got[1].baseline_m == pytest.approx(2.5, rel=1e-12)
    assert got[2].baseline_m is None
    noise = mission.stereo_noise
    var_stereo = range_image(got[0], noise).height_var_m2
    var_default = range_image(replace(got[0], baseline_m=None), noise).height_var_m2
    ok = np.isfinite(var_stereo)
    # sigma_z ∝ 1 / B, so the variance scales with (B_default / B)²
    np.testing.assert_allclose(var_stereo[ok], var_default[ok] * (noise.baseline / 1.75) ** 2,
                               rtol=1e-5)


# --------------------------------------------------------------------------- crash safety
def test_crash_leaves_log_readable_up_to_last_chunk(tmp_path, mission):
    path, copy = tmp_path / "live.mcap", tmp_path / "crashed.mcap"
    frames = make_frames(40, seed=2)
    # a frame is ~1.5 KB of pose JSON, then ~2.2 KB of depth: with 2500-byte chunks every
    # chunk closes right after a frame's depth message (the first one holds the schemas,
    # channels and first calibration). Compressed, a chunk is smaller than a file buffer:
    # only the writer's flush after each chunk puts it on disk at once.
    w = LogWriter(path, mission.model_dump_json(), {"run": 1}, chunk_size=2500)
    for k, fr in enumerate(frames[:25]):
        w.write_frame(fr)
        shutil.copyfile(path, copy)  # the writer is still open: no footer
        info = logio.validate_log(copy, allow_truncated=True)
        assert info["truncated_at"] == copy.stat().st_size  # ends on a whole record
        assert info["channels"][logio.TOPIC_DEPTH] == k + 1  # each closed chunk is on disk
        assert info["chunks"] == k + 2
    with pytest.raises(LogError, match="truncated"):
        list(logio.iter_frames(copy))
    with pytest.raises(LogError, match="truncated"):
        logio.validate_log(copy)
    assert info["truncated"]
    got = list(logio.iter_frames(copy, allow_truncated=True))
    n = len(got)
    assert n == 25
    for a, b in zip(frames, got):
        assert np.array_equal(a.depth_mm, b.depth_mm)
        assert np.array_equal(a.pose.T_world_camera, b.pose.T_world_camera)
    assert [f.t_ns for f in logio.iter_frames(copy, start_ns=frames[1].t_ns,
                                              allow_truncated=True)] == \
        [f.t_ns for f in frames[1:n]]
    assert logio.read_mission(copy) == mission.model_dump_json()
    assert logio.read_run_info(copy) == {"run": 1}
    assert logio.frame_count(copy, allow_truncated=True) == n
    # frames in the chunk in progress are lost by a crash; an explicit flush saves them
    big = LogWriter(tmp_path / "big.mcap", mission.model_dump_json())  # 1 MiB chunks
    for fr in frames[:3]:
        big.write_frame(fr)
    shutil.copyfile(tmp_path / "big.mcap", copy)
    assert list(logio.iter_frames(copy, allow_truncated=True)) == []
    big.flush()
    shutil.copyfile(tmp_path / "big.mcap", copy)
    assert len(list(logio.iter_frames(copy, allow_truncated=True))) == 3
    big.close()
    for fr in frames[25:]:
        w.write_frame(fr)
    w.close()
    w.close()  # idempotent
    assert logio.validate_log(path)["channels"][logio.TOPIC_DEPTH] == 40


def test_any_cut_point_reads_a_prefix(logged, tmp_path):
    data = Path(logged["path"]).read_bytes()
    copy = tmp_path / "cut.mcap"
    want = [f.t_ns for f in logged["frames"]]
    seen = set()
    for cut in np.linspace(8, len(data) - 1, 41).astype(int):
        copy.write_bytes(data[:cut])
        got = [f.t_ns for f in logio.iter_frames(copy, allow_truncated=True)]
        assert got == want[:len(got)]
        seen.add(len(got))
        with pytest.raises(LogError, match="truncated"):
            logio.validate_log(copy)
    assert len(seen) > 3


# --------------------------------------------------------------------------- corrupt files
def test_not_an_mcap_file(tmp_path):
    bad = tmp_path / "noise.mcap"
    bad.write_bytes(np.random.default_rng(0).bytes(5000))
    for fn in (logio.validate_log, logio.read_mission, logio.frame_count):
        with pytest.raises(LogError, match="not an MCAP file") as err:
            fn(bad)
        assert str(bad) in str(err.value)
    with pytest.raises(LogError, match="not an MCAP file"):
        list(logio.iter_frames(bad, allow_truncated=True))
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    with pytest.raises(LogError, match="not an MCAP file"):
        logio.validate_log(empty)
    with pytest.raises(LogError, match="cannot open"):
        logio.validate_log(tmp_path / "missing.mcap")
    assert issubclass(LogError, NavcoreError)


def _second_chunk(path):
    with open(path, "rb") as f:
        return make_reader(f).get_summary().chunk_indexes[1]


def test_flipped_crc_byte_is_a_crc_mismatch(logged, tmp_path):
    data = bytearray(Path(logged["path"]).read_bytes())
    chunk = _second_chunk(logged["path"])
    data[chunk.chunk_start_offset + 9 + 24] ^= 0x40  # uncompressed_crc field of the chunk
    bad = tmp_path / "crc.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(LogError, match="CRC mismatch in chunk at byte") as err:
        logio.validate_log(bad)
    assert str(bad) in str(err.value)
    with pytest.raises(LogError, match="CRC mismatch"):
        list(logio.iter_frames(bad))
    with open(bad, "rb") as f, pytest.raises(CRCValidationError):  # mcap agrees
        list(NonSeekingReader(f, validate_crcs=True).iter_messages())


def test_flipped_data_byte_inside_a_chunk(logged, tmp_path):
    data = bytearray(Path(logged["path"]).read_bytes())
    chunk = _second_chunk(logged["path"])
    data[chunk.chunk_start_offset + chunk.chunk_length // 2] ^= 0x01
    bad = tmp_path / "flip.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(LogError, match=r"(CRC mismatch in chunk|corrupt chunk) at byte "
                                       f"{chunk.chunk_start_offset}"):
        logio.validate_log(bad)


def test_flipped_byte_in_summary(logged, tmp_path):
    data = bytearray(Path(logged["path"]).read_bytes())
    # the last record before the footer is a summary offset: opcode, length, group opcode,
    # group start, group length (26 bytes); flip a bit of its group length
    data[-8 - 29 - 3] ^= 0x01
    bad = tmp_path / "summary.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(LogError, match="CRC mismatch in the summary section"):
        logio.validate_log(bad)
    data[-8 - 29 - 20] ^= 0x01  # its record length: a corrupt length, not a truncation
    bad.write_bytes(bytes(data))
    with pytest.raises(LogError, match="corrupt record length"):
        logio.validate_log(bad)


def test_missing_mission_metadata(tmp_path):
    path = tmp_path / "foreign.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("x", "jsonschema", b"{}")
        cid = w.register_channel("/x", "json", sid)
        w.add_message(cid, log_time=5, data=b"{}", publish_time=5)
        w.finish()
    with pytest.raises(LogError, match="missing mission metadata"):
        logio.validate_log(path)
    info = logio.validate_log(path, require_mission=False)
    assert info == {"channels": {"/x": 1}, "messages": 1, "start_ns": 5, "end_ns": 5,
                    "mission": False, "chunks": 1, "truncated": False, "truncated_at": None}
    with pytest.raises(LogError, match="missing mission metadata"):
        logio.read_mission(path)
    assert logio.frame_count(path) == 0


# --------------------------------------------------------------------------- writer input
def test_writer_rejects_bad_input(tmp_path, mission):
    with pytest.raises(InvalidInput, match="mission_json"):
        LogWriter(tmp_path / "a.mcap", "{not json")
    fr = make_frames(2)
    with LogWriter(tmp_path / "b.mcap", mission.model_dump_json()) as w:
        w.write_frame(fr[1])
        with pytest.raises(InvalidInput, match="frame.t_ns"):
            w.write_frame(fr[0])
        bad = DepthFrame(fr[1].t_ns + 1, fr[1].pose, fr[1].depth_mm.astype(np.float32), INTR)
        with pytest.raises(InvalidInput, match="frame.depth_mm"):
            w.write_frame(bad)
        bad = DepthFrame(fr[1].t_ns + 1, fr[1].pose, fr[1].depth_mm, (W + 1, H, 30.0, 1, 1))
        with pytest.raises(InvalidInput, match="frame.intrinsics"):
            w.write_frame(bad)
        with pytest.raises(InvalidInput, match="t_ns"):
            w.write_event(-1, "x", "negative time")
        bad = DepthFrame(fr[1].t_ns + 1, fr[1].pose, fr[1].depth_mm, INTR,
                         PoseStamped(fr[1].t_ns, np.full((4, 4), np.nan)))
        with pytest.raises(InvalidInput, match="frame.truth.T_world_camera"):
            w.write_frame(bad)
        assert w.counts[logio.TOPIC_POSE_ESTIMATE] == 1  # nothing of the bad frame written
        with pytest.raises(InvalidInput, match="^data"):
            w.write_event(fr[1].t_ns, "x", "not JSON", {"obj": object()})
    with pytest.raises(LogError, match="closed"):
        w.write_event(fr[1].t_ns, "x", "after close")
    assert logio.validate_log(tmp_path / "b.mcap")["channels"][logio.TOPIC_DEPTH] == 1


def test_exception_inside_with_still_closes_the_file(tmp_path, mission):
    path = tmp_path / "boom.mcap"
    with pytest.raises(RuntimeError):
        with LogWriter(path, mission.model_dump_json()) as w:
            for fr in make_frames(3):
                w.write_frame(fr)
            raise RuntimeError("pipeline crashed")
    assert logio.validate_log(path)["channels"][logio.TOPIC_DEPTH] == 3


def test_vehicle_link_carries_the_baseline_and_rejects_a_bad_one():
    from dataclasses import replace

    from navcore.link import decode_depth_frame, encode_depth_frame, pack, unpack

    frame = replace(make_frames(1)[0], baseline_m=2.25)
    back = decode_depth_frame(encode_depth_frame(frame))
    assert back.baseline_m == 2.25
    np.testing.assert_array_equal(back.depth_mm, frame.depth_mm)
    assert decode_depth_frame(encode_depth_frame(make_frames(1)[0])).baseline_m is None
    header, payload = unpack(encode_depth_frame(frame))
    with pytest.raises(ValueError, match="baseline_m"):
        decode_depth_frame(pack({**header, "baseline_m": -1.0}, payload))
