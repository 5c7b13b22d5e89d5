"""REST API over the real app: health, missions, runs, landing queries, circles, maps, plan,
prior and logs, then bad input (right status, a message naming the problem, no state change)
and the bearer token on every mutating route."""

from __future__ import annotations

import math
import struct
import time

import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient

import navcore
from navcore import logio
from navcore.detect import HAZARD, NOT_EVALUATED, SAFE, UNOBSERVED

from conftest import (API, AUTH, TINY, TINY_FRAMES, cell_index, get_npy, make_app, map_npy,
                      mission_of, parse_xy, rocks_of, run_to_end, start_run, wait_log_closed,
                      wait_run)

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
LAYERS = ("elevation", "landing", "variance", "slope", "roughness", "count")
DTYPES = {"elevation": np.float32, "variance": np.float32, "slope": np.float32,
          "roughness": np.float32, "landing": np.uint8}


@pytest.fixture(scope="module")
def done(tmp_path_factory):
    """A client of an app holding one finished `tiny` sim run (read-only tests)."""
    root = tmp_path_factory.mktemp("done")
    with TestClient(make_app(root)) as c:
        run = run_to_end(c)
        c.root = root
        c.run = run
        yield c


def png_size(data: bytes) -> tuple[int, int]:
    """(width, height) from the IHDR chunk."""
    assert data[:8] == PNG_SIGNATURE
    assert data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def snapshot_state(client: TestClient, app_root) -> dict:
    """What a rejected request must leave unchanged: mission files (name -> bytes), files
    under logs/, runs (id -> state) and each run's circles."""
    missions = {p.name: p.read_bytes() for p in sorted((app_root / "missions").glob("*"))
                if p.is_file()}
    logs_dir = app_root / "logs"
    logs = sorted(p.name for p in logs_dir.iterdir()) if logs_dir.is_dir() else []
    runs = {r["id"]: r["state"] for r in client.get(f"{API}/runs").json()}
    circles = {rid: client.get(f"{API}/runs/{rid}/circles").json() for rid in runs}
    return {"missions": missions, "logs": logs, "runs": runs, "circles": circles}


def outside_files(root) -> set[str]:
    """Every file under the app's root folder except missions/ and logs/ contents."""
    return {str(p.relative_to(root)) for p in root.rglob("*")
            if p.is_file() and p.relative_to(root).parts[0] not in ("missions", "logs")}


# =========================================================================== health
def test_health(client):
    r = client.get(f"{API}/health")
    assert r.status_code == 200
    assert r.json() == {"status": "ok", "version": navcore.__version__, "api_version": "v1",
                        "runs_active": 0}


def test_message_schemas_cover_every_ws_type(client):
    r = client.get(f"{API}/schemas/messages")
    assert r.status_code == 200
    assert set(r.json()) == {"snapshot", "status", "pose", "map", "landing", "sites", "circle",
                             "event"}


# =========================================================================== missions
def test_missions_list(client):
    r = client.get(f"{API}/missions")
    assert r.status_code == 200
    by_name = {m["name"]: m for m in r.json()}
    assert {"crater_rim", "dem_field", "rockfield", "tiny", "broken"} <= set(by_name)
    assert by_name["tiny"] == {"name": "tiny", "terrain": "generated", "depth": "simulated",
                               "valid": True, "error": None,
                               "description": "Tiny test mission: flat ground with a few "
                                              "0.4 m rocks, 10 frames."}
    assert by_name["dem_field"]["terrain"] == "dem"
    assert by_name["broken"]["valid"] is False
    assert "flight.speed" in by_name["broken"]["error"]


def test_mission_get(client, app):
    r = client.get(f"{API}/missions/tiny")
    assert r.status_code == 200
    body = r.json()
    assert body["yaml"] == (app.state.settings.missions_dir / "tiny.yaml").read_text() == TINY
    assert body["mission"]["flight"]["speed"] == 1.0
    assert body["mission"]["map"] == {"layers": 3, "resolution": 0.1, "size": 128,
                                      "max_height_var": 1.0}
    assert body["mission"] == mission_of(TINY).model_dump(mode="json")
    broken = client.get(f"{API}/missions/broken").json()
    assert broken["valid"] is False and broken["mission"] is None


def test_mission_create_update_delete_round_trip(client, app):
    missions_dir = app.state.settings.missions_dir
    text = TINY.replace("name: tiny", "name: crud")
    r = client.post(f"{API}/missions", json={"name": "crud", "yaml": text}, headers=AUTH)
    assert r.status_code == 201, r.text
    assert r.json()["name"] == "crud" and r.json()["yaml"] == text
    assert (missions_dir / "crud.yaml").read_text() == text
    got = client.get(f"{API}/missions/crud").json()
    assert got["yaml"] == text and got["valid"] is True
    assert "crud" in {m["name"] for m in client.get(f"{API}/missions").json()}

    changed = text.replace("speed: 1.0", "speed: 2.5")
    r = client.put(f"{API}/missions/crud", json={"yaml": changed}, headers=AUTH)
    assert r.status_code == 200, r.text
    assert (missions_dir / "crud.yaml").read_text() == changed
    assert client.get(f"{API}/missions/crud").json()["mission"]["flight"]["speed"] == 2.5

    r = client.delete(f"{API}/missions/crud", headers=AUTH)
    assert r.status_code == 204
    assert not (missions_dir / "crud.yaml").exists()
    assert client.get(f"{API}/missions/crud").status_code == 404
    assert "crud" not in {m["name"] for m in client.get(f"{API}/missions").json()}
    assert not list(missions_dir.glob("*.tmp")), "atomic write left a temporary file"


def test_mission_create_existing_is_409(client, app):
    before = snapshot_state(client, app.state.settings.missions_dir.parent)
    r = client.post(f"{API}/missions", json={"name": "tiny", "yaml": TINY.replace("1.5", "2")},
                    headers=AUTH)
    assert r.status_code == 409
    assert "tiny" in r.json()["detail"]
    assert snapshot_state(client, app.state.settings.missions_dir.parent) == before


def test_mission_plan_known_footprint(client):
    r = client.get(f"{API}/missions/tiny/plan")
    assert r.status_code == 200
    plan = r.json()
    assert plan["waypoints"] == [[3.0, 6.0, 5.0], [9.0, 6.0, 5.0]]
    assert plan["speed"] == 1.0 and plan["frame_rate"] == 1.5 and plan["hfov_deg"] == 90.0
    # 90° horizontal field of view at 5 m: 10 m across, 10 * 120 / 160 = 7.5 m along
    for width, length in plan["footprint"]:
        assert width == pytest.approx(10.0) and length == pytest.approx(7.5)


def test_mission_prior_png_and_npy(client):
    png = client.get(f"{API}/missions/tiny/prior")
    assert png.status_code == 200 and png.headers["content-type"] == "image/png"
    slope, headers = get_npy(client, f"{API}/missions/tiny/prior")
    # the 12 m DEM at 5 cm: 241 x 241 cells, cell [0, 0] at the terrain origin
    assert slope.shape == (241, 241) and slope.dtype == np.float32
    assert headers["x-map-shape"] == "241,241" == png.headers["x-map-shape"]
    assert parse_xy(headers["x-map-origin"]) == (0.0, 0.0)
    assert float(headers["x-map-resolution"]) == pytest.approx(0.05)
    assert headers["x-slope-max-deg"] == "10"
    assert png_size(png.content) == (241, 241)
    # flat ground: no slope where the safe landing area (0.6 m) holds no rock (0.2 m radius);
    # the plane over a disk holding a rock's flank tilts by a few degrees
    rocks = rocks_of(TINY)
    ys, xs = np.mgrid[0:241, 0:241] * 0.05
    near = np.min(np.hypot(xs[..., None] - rocks[:, 0], ys[..., None] - rocks[:, 1]), axis=-1)
    assert float(slope[near > 0.9].max()) < 1e-3
    for x, y, _ in rocks:
        r, c = cell_index(x + 0.3, y, (0.0, 0.0), 0.05)
        if c < 241:
            assert 2.0 < slope[r, c] < 10.0, (x, y)


def test_mission_unknown_is_404(client):
    for url in ("/missions/nope", "/missions/nope/plan", "/missions/nope/prior"):
        r = client.get(API + url)
        assert r.status_code == 404, url
        assert "nope" in r.json()["detail"]


# =========================================================================== runs
def test_sim_run_create_list_get(client):
    r = client.post(f"{API}/runs", json={"mission": "tiny", "speed": 100}, headers=AUTH)
    assert r.status_code == 201, r.text
    run = r.json()
    assert run["mission"] == "tiny" and run["source"] == "sim" and run["speed"] == 100
    assert run["state"] in ("starting", "running", "finished")
    # flight (simulated) time of the planned frames, not a wall clock
    flight_ns = int((TINY_FRAMES - 1) * 1e9 / mission_of(TINY).flight.frame_rate)
    assert run["frames_total"] == TINY_FRAMES and run["duration_ns"] == flight_ns
    assert run["log"] == f"{run['id']}.mcap" and run["error"] is None
    assert [x["id"] for x in client.get(f"{API}/runs").json()] == [run["id"]]

    end = wait_run(client, run["id"])
    assert end["state"] == "finished"
    assert end["frame"] == end["counts"]["frames"] == TINY_FRAMES
    assert end["t_ns"] == 6_000_000_000
    pose = end["pose"]
    assert pose["t_ns"] == end["t_ns"]
    # the last waypoint, 5 m above flat ground at height 0
    assert (pose["x"], pose["y"]) == (pytest.approx(9.0), pytest.approx(6.0))
    assert pose["z"] == pytest.approx(5.0, abs=0.25)
    assert pose["yaw_deg"] == pytest.approx(0.0, abs=1e-6)
    counts = end["counts"]
    assert counts["events"] == 2  # run_started, run_finished
    assert counts["points_fused"] > 0 and counts["circles"] == 0
    assert client.get(f"{API}/health").json()["runs_active"] == 0


def test_control_pause_resume_speed_stop(client):
    run = start_run(client, speed=1.0)
    rid = run["id"]
    url = f"{API}/runs/{rid}/control"
    wait_run(client, rid, ("running",), pred=lambda r: r["frame"] >= 1)

    r = client.post(url, json={"action": "pause"}, headers=AUTH)
    assert r.status_code == 200, r.text
    paused = wait_run(client, rid, ("paused",))
    time.sleep(0.3)
    still = client.get(f"{API}/runs/{rid}").json()
    assert still["state"] == "paused" and still["frame"] == paused["frame"]

    assert client.post(url, json={"action": "resume"}, headers=AUTH).status_code == 200
    wait_run(client, rid, ("running", "finished"))

    r = client.post(url, json={"action": "speed", "speed": 2.0}, headers=AUTH)
    assert r.status_code == 200 and r.json()["speed"] == 2.0
    assert client.get(f"{API}/runs/{rid}").json()["speed"] == 2.0

    assert client.post(url, json={"action": "stop"}, headers=AUTH).status_code == 200
    stopped = wait_run(client, rid)
    assert stopped["state"] == "stopped"
    assert stopped["frame"] < TINY_FRAMES
    # run_started, run_paused, run_resumed, speed, run_stopped
    assert stopped["counts"]["events"] == 5
    entry = wait_log_closed(client, stopped["log"])
    assert entry["channels"][logio.TOPIC_DEPTH] == stopped["frame"]
    assert entry["channels"][logio.TOPIC_EVENTS] == 5


def test_seek_replays_to_the_same_final_map(client):
    reference = run_to_end(client)
    ref_elev, ref_headers = map_npy(client, reference["id"])

    run = start_run(client, speed=2.0)
    rid = run["id"]
    url = f"{API}/runs/{rid}/control"
    wait_run(client, rid, ("running",), pred=lambda r: r["frame"] >= 1)
    assert client.post(url, json={"action": "pause"}, headers=AUTH).status_code == 200
    wait_run(client, rid, ("paused",))
    r = client.post(url, json={"action": "seek", "t_s": 4.0}, headers=AUTH)
    assert r.status_code == 200, r.text
    end = wait_run(client, rid)
    assert end["state"] == "finished"
    assert end["frame"] == TINY_FRAMES and end["t_ns"] == 6_000_000_000
    assert end["counts"]["events"] == 4  # run_started, run_paused, seeked, run_finished
    elev, headers = map_npy(client, rid)
    assert headers["x-map-origin"] == ref_headers["x-map-origin"]
    np.testing.assert_array_equal(elev, ref_elev)  # same world, same noise seed
    entry = wait_log_closed(client, end["log"])
    assert entry["channels"][logio.TOPIC_DEPTH] == TINY_FRAMES  # each frame logged once


# =========================================================================== landing
def test_landing_query_ok_sorted_inside_circle(done):
    x, y, radius = 6.0, 6.0, 3.0
    r = done.post(f"{API}/runs/{done.run['id']}/landing-query",
                  json={"x": x, "y": y, "radius": radius}, headers=AUTH)
    assert r.status_code == 200, r.text
    res = r.json()
    assert res["status"] == "ok"
    assert (res["x"], res["y"], res["radius"], res["emergency"]) == (x, y, radius, False)
    assert res["coverage"] > 0.9  # the circle lies under the flight line
    dist = [math.hypot(s["x"] - x, s["y"] - y) for s in res["sites"]]
    assert dist and dist == sorted(dist)
    assert all(d <= radius + 1e-9 for d in dist)
    rocks = rocks_of(TINY)
    for s in res["sites"]:
        assert s["failed"] == []
        # a safe landing area (0.6 m) holds no part of any 0.4 m rock
        clear = np.hypot(rocks[:, 0] - s["x"], rocks[:, 1] - s["y"]) - rocks[:, 2] / 2
        assert clear.min() > 0.6 - 0.1, (s, clear.min())


def test_landing_query_emergency_answers_one_site(done):
    r = done.post(f"{API}/runs/{done.run['id']}/landing-query",
                  json={"x": 6.0, "y": 6.0, "radius": 3.0, "emergency": True}, headers=AUTH)
    assert r.status_code == 200, r.text
    res = r.json()
    assert res["status"] == "ok" and res["emergency"] is True and len(res["sites"]) == 1


def test_landing_query_unobserved_in_window_is_insufficient_data(done):
    # inside the map window (x 2.4..15.2, y -0.4..12.4) but never seen by the camera
    r = done.post(f"{API}/runs/{done.run['id']}/landing-query",
                  json={"x": 14.5, "y": 0.2, "radius": 0.5}, headers=AUTH)
    assert r.status_code == 200, r.text
    assert r.json()["status"] == "insufficient_data"
    assert r.json()["sites"] == [] and r.json()["coverage"] == 0.0


def test_landing_query_far_away_is_insufficient_data(done):
    r = done.post(f"{API}/runs/{done.run['id']}/landing-query",
                  json={"x": 100.0, "y": 100.0, "radius": 2.0}, headers=AUTH)
    assert r.status_code == 200, r.text
    res = r.json()
    assert res["status"] == "insufficient_data"
    assert res["sites"] == [] and res["coverage"] == 0.0


@pytest.mark.parametrize("x,y", [(1e18, 0.0), (0.0, -1e18), (1e300, 1e300)])
def test_landing_query_huge_coordinates_is_not_a_server_error(done, x, y):
    """Finite but huge coordinates (the schema allows any finite float): a circle far outside
    the map answers insufficient_data (or is refused with 422), never a 500."""
    before = snapshot_state(done, done.root)
    for method, url in (("post", f"{API}/runs/{done.run['id']}/landing-query"),
                        ("put", f"{API}/runs/{done.run['id']}/circles/far")):
        r = getattr(done, method)(url, json={"x": x, "y": y, "radius": 1.0}, headers=AUTH)
        assert r.status_code in (200, 422), (url, r.status_code)
        if r.status_code == 200:
            result = r.json() if method == "post" else r.json()["result"]
            assert result["status"] == "insufficient_data"
    if r.status_code == 200:
        done.delete(f"{API}/runs/{done.run['id']}/circles/far", headers=AUTH)
    assert snapshot_state(done, done.root) == before


def test_circles_put_get_list_delete(client):
    run = run_to_end(client)
    base = f"{API}/runs/{run['id']}/circles"
    assert client.get(base).json() == []

    r = client.put(f"{base}/c1", json={"x": 6.0, "y": 6.0, "radius": 3.0, "label": "near"},
                   headers=AUTH)
    assert r.status_code == 200, r.text
    c1 = r.json()
    assert {k: c1[k] for k in ("id", "x", "y", "radius", "emergency", "label")} == \
        {"id": "c1", "x": 6.0, "y": 6.0, "radius": 3.0, "emergency": False, "label": "near"}
    direct = client.post(f"{API}/runs/{run['id']}/landing-query",
                         json={"x": 6.0, "y": 6.0, "radius": 3.0}, headers=AUTH).json()
    assert c1["result"] == direct and c1["result"]["status"] == "ok"
    assert client.get(f"{base}/c1").json() == c1

    r = client.put(f"{base}/c2", json={"x": 14.5, "y": 0.2, "radius": 0.5}, headers=AUTH)
    assert r.status_code == 200
    assert r.json()["result"]["status"] == "insufficient_data"
    assert [c["id"] for c in client.get(base).json()] == ["c1", "c2"]
    assert client.get(f"{API}/runs/{run['id']}").json()["counts"]["circles"] == 2

    # PUT again replaces
    r = client.put(f"{base}/c1", json={"x": 6.0, "y": 6.0, "radius": 2.0, "label": "closer"},
                   headers=AUTH)
    assert r.status_code == 200 and r.json()["radius"] == 2.0
    assert [c["label"] for c in client.get(base).json()] == ["closer", ""]

    assert client.delete(f"{base}/c1", headers=AUTH).status_code == 204
    assert [c["id"] for c in client.get(base).json()] == ["c2"]
    assert client.get(f"{base}/c1").status_code == 404
    r = client.delete(f"{base}/c1", headers=AUTH)
    assert r.status_code == 404 and "c1" in r.json()["detail"]


# =========================================================================== maps
@pytest.mark.parametrize("layer", LAYERS)
def test_map_png(done, layer):
    r = done.get(f"{API}/runs/{done.run['id']}/map", params={"layer": layer})
    assert r.status_code == 200
    assert r.headers["content-type"] == "image/png"
    assert r.headers["x-map-layer"] == layer
    assert r.headers["x-map-shape"] == "128,128"
    assert png_size(r.content) == (128, 128)
    bgra = cv2.imdecode(np.frombuffer(r.content, np.uint8), cv2.IMREAD_UNCHANGED)
    assert bgra.shape == (128, 128, 4)
    # north up: PNG row 0 is the array's last row (row = +y)
    alpha = np.flipud(bgra[..., 3])
    if layer == "elevation":
        elev, _ = map_npy(done, done.run["id"])
        np.testing.assert_array_equal(alpha > 0, np.isfinite(elev))
    elif layer == "count":
        count, _ = map_npy(done, done.run["id"], "count")
        np.testing.assert_array_equal(alpha > 0, count > 0)
    elif layer == "landing":
        label, _ = map_npy(done, done.run["id"], "landing")
        np.testing.assert_array_equal(alpha > 0, label != UNOBSERVED)
    else:
        lo, hi = (float(v) for v in r.headers["x-map-range"].split(","))
        assert lo <= hi


@pytest.mark.parametrize("layer", LAYERS)
def test_map_npy_headers_and_shape(done, layer):
    data, h = map_npy(done, done.run["id"], layer)
    rows, cols = (int(v) for v in h["x-map-shape"].split(","))
    assert data.shape == (rows, cols) == (128, 128)
    if layer in DTYPES:
        assert data.dtype == DTYPES[layer]
    else:
        assert np.issubdtype(data.dtype, np.integer)
    ox, oy = parse_xy(h["x-map-origin"])
    res = float(h["x-map-resolution"])
    assert res == pytest.approx(0.1)
    # the window starts on whole cells: origin = (start + 0.5) * resolution
    assert (ox / res - 0.5) == pytest.approx(round(ox / res - 0.5), abs=1e-6)
    assert (oy / res - 0.5) == pytest.approx(round(oy / res - 0.5), abs=1e-6)
    assert int(h["x-map-t-ns"]) <= done.run["t_ns"]
    meta = done.get(f"{API}/runs/{done.run['id']}/map.json", params={"layer": layer}).json()
    assert meta["layer"] == layer and meta["shape"] == [rows, cols]
    assert meta["origin"] == pytest.approx([ox, oy], abs=1e-6)
    assert meta["resolution"] == pytest.approx(res)
    assert meta["t_ns"] == int(h["x-map-t-ns"])
    assert "row = +y" in meta["convention"]


def test_elevation_npy_nan_only_where_unobserved(done):
    elev, _ = map_npy(done, done.run["id"])
    count, _ = map_npy(done, done.run["id"], "count")
    variance, _ = map_npy(done, done.run["id"], "variance")
    assert np.isnan(elev).any() and np.isfinite(elev).any()
    assert not (np.isnan(elev) & (count > 0)).any(), "NaN elevation on an observed cell"
    np.testing.assert_array_equal(np.isnan(variance), count == 0)
    assert (variance[count > 0] > 0).all()


def test_landing_npy_values(done):
    label, _ = map_npy(done, done.run["id"], "landing")
    assert set(np.unique(label).tolist()) <= {UNOBSERVED, SAFE, HAZARD, NOT_EVALUATED}
    assert {SAFE, HAZARD} <= set(np.unique(label).tolist())


@pytest.mark.parametrize("layer", ["slope", "roughness"])
def test_float_layers_nan_where_unobserved(done, layer):
    """Float layers are NaN where unobserved (GET /map docstring; navcore.detect.LandingMap:
    'NaN where not evaluated'): no slope or roughness value for a cell the landing layer
    calls unobserved, a value for every cell it labels safe or hazard."""
    data, _ = map_npy(done, done.run["id"], layer)
    label, _ = map_npy(done, done.run["id"], "landing")
    assert np.isfinite(data[(label == SAFE) | (label == HAZARD)]).all()
    unobserved = label == UNOBSERVED
    leaked = unobserved & ~np.isnan(data)
    assert not leaked.any(), (
        f"{int(leaked.sum())} of {int(unobserved.sum())} unobserved cells hold a {layer} "
        f"value, e.g. {np.unique(data[leaked])[:5].tolist()}")


def test_elevation_known_answer_rocks_and_ground(done):
    """Flat ground at height 0 and 0.4 m half-sphere rocks (0.2 m tall) at known places."""
    elev, h = map_npy(done, done.run["id"])
    origin, res = parse_xy(h["x-map-origin"]), float(h["x-map-resolution"])
    assert abs(float(np.nanmedian(elev))) < 0.01
    seen = 0
    for x, y, d in rocks_of(TINY):
        r, c = cell_index(x, y, origin, res)
        if 0 <= r < 128 and 0 <= c < 128 and np.isfinite(elev[r, c]):
            assert elev[r, c] == pytest.approx(d / 2, abs=0.04), (x, y)
            seen += 1
    assert seen >= 3


def test_landing_known_answer_rocks_are_hazards(done):
    """Each observed 0.2 m rock fails the 0.1 m roughness limit: label HAZARD at its centre,
    located with the landing layer's own X-Map-Origin."""
    label, h = map_npy(done, done.run["id"], "landing")
    origin, res = parse_xy(h["x-map-origin"]), float(h["x-map-resolution"])
    elev, he = map_npy(done, done.run["id"])
    origin_e = parse_xy(he["x-map-origin"])
    checked = []
    for x, y, _ in rocks_of(TINY):
        r, c = cell_index(x, y, origin, res)
        re_, ce = cell_index(x, y, origin_e, res)
        if 0 <= r < 128 and 0 <= c < 128 and label[r, c] != UNOBSERVED \
                and 0 <= re_ < 128 and 0 <= ce < 128 and np.isfinite(elev[re_, ce]):
            checked.append(((round(x, 2), round(y, 2)), int(label[r, c])))
    assert len(checked) >= 3
    assert all(lab == HAZARD for _, lab in checked), \
        f"rock centres (x, y) -> label at X-Map-Origin {h['x-map-origin']}: {checked}"


def test_map_bad_layer_or_format_is_422(done):
    for params in ({"layer": "bogus"}, {"format": "tiff"}):
        r = done.get(f"{API}/runs/{done.run['id']}/map", params=params)
        assert r.status_code == 422
        assert any(("layer" if "layer" in params else "format") in p for p in r.json()["detail"])


# =========================================================================== logs
def test_logs_list_and_download_validate(done, tmp_path):
    name = done.run["log"]
    listing = {e["name"]: e for e in done.get(f"{API}/logs").json()}
    assert name in listing
    entry = listing[name]
    assert entry["error"] is None and entry["channels"][logio.TOPIC_DEPTH] == TINY_FRAMES
    r = done.get(f"{API}/logs/{name}")
    assert r.status_code == 200
    assert r.headers["content-type"] == "application/octet-stream"
    assert len(r.content) == entry["size_bytes"]
    path = tmp_path / name
    path.write_bytes(r.content)
    summary = logio.validate_log(path)
    assert summary["channels"] == entry["channels"]
    assert summary["messages"] == entry["messages"]
    assert (summary["start_ns"], summary["end_ns"]) == (entry["start_ns"], entry["end_ns"])


def test_log_upload_round_trip(client, app):
    run = run_to_end(client)
    data = client.get(f"{API}/logs/{run['log']}").content
    r = client.post(f"{API}/logs", params={"name": "uploaded.mcap"}, content=data, headers=AUTH)
    assert r.status_code == 201, r.text
    assert r.json()["name"] == "uploaded.mcap" and r.json()["error"] is None
    stored = app.state.settings.logs_dir / "uploaded.mcap"
    assert stored.read_bytes() == data
    before = snapshot_state(client, app.state.settings.logs_dir.parent)
    r = client.post(f"{API}/logs", params={"name": "uploaded.mcap"}, content=b"x" * 10,
                    headers=AUTH)
    assert r.status_code == 409 and "exists" in r.json()["detail"]
    assert snapshot_state(client, app.state.settings.logs_dir.parent) == before
    assert stored.read_bytes() == data


def test_unknown_log_is_404(done):
    r = done.get(f"{API}/logs/nope.mcap")
    assert r.status_code == 404 and "nope.mcap" in r.json()["detail"]


# =========================================================================== bad input
BAD_MISSIONS = [
    pytest.param("- a\n- b\n", "<root>", id="not-a-mapping"),
    pytest.param("just text\n", "<root>", id="scalar"),
    pytest.param("key: [unclosed\n", "<yaml>", id="not-yaml"),
    pytest.param(TINY.replace("terrain:", "ground:"), "terrain", id="missing-terrain"),
    pytest.param(TINY.replace("speed: 1.0", "speed: -2.0"), "flight.speed", id="negative-speed"),
    pytest.param(TINY.replace("size: 128", "size: 130"), "map", id="map-size-not-multiple"),
    pytest.param(TINY.replace("slope_max_deg: 10", "slope_max_deg: 95"),
                 "detector.slope_max_deg", id="slope-out-of-range"),
]


@pytest.mark.parametrize("text,field", BAD_MISSIONS)
def test_invalid_mission_create_is_422_and_creates_nothing(client, app, text, field):
    root = app.state.settings.missions_dir.parent
    before = snapshot_state(client, root)
    r = client.post(f"{API}/missions", json={"name": "bad", "yaml": text}, headers=AUTH)
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert isinstance(detail, list) and any(p.startswith(field) for p in detail), detail
    assert snapshot_state(client, root) == before
    assert client.get(f"{API}/missions/bad").status_code == 404


@pytest.mark.parametrize("text,field", BAD_MISSIONS)
def test_invalid_mission_update_is_422_and_keeps_file(client, app, text, field):
    root = app.state.settings.missions_dir.parent
    before = snapshot_state(client, root)
    r = client.put(f"{API}/missions/tiny", json={"yaml": text}, headers=AUTH)
    assert r.status_code == 422, r.text
    assert any(p.startswith(field) for p in r.json()["detail"]), r.json()
    assert snapshot_state(client, root) == before
    assert client.get(f"{API}/missions/tiny").json()["yaml"] == TINY


@pytest.mark.parametrize("body,field", [
    ({"name": "m"}, "body.yaml"),
    ({"yaml": TINY}, "body.name"),
    ({"name": "m", "yaml": TINY, "extra": 1}, "body.extra"),
    ({"name": "m", "yaml": 5}, "body.yaml"),
])
def test_mission_body_schema_errors(client, app, body, field):
    root = app.state.settings.missions_dir.parent
    before = snapshot_state(client, root)
    r = client.post(f"{API}/missions", json=body, headers=AUTH)
    assert r.status_code == 422
    assert any(p.startswith(field) for p in r.json()["detail"]), r.json()
    assert snapshot_state(client, root) == before


@pytest.mark.parametrize("name", ["../x", "a/b", "..", ".hidden", "x.yaml", "", "-x", "a" * 65,
                                  "../../outside", "x\\y"])
def test_mission_name_with_path_is_rejected(client, app, name):
    root = app.state.settings.missions_dir.parent
    before = snapshot_state(client, root)
    outside = outside_files(root)
    r = client.post(f"{API}/missions", json={"name": name, "yaml": TINY}, headers=AUTH)
    assert r.status_code == 422
    assert any(p.startswith("body.name") for p in r.json()["detail"])
    assert snapshot_state(client, root) == before and outside_files(root) == outside


@pytest.mark.parametrize("raw", ["..%2Fx", "a%2Fb", "..x", "x.yaml", "%2E%2E%2Ftiny",
                                 "..%5Ctiny"])
def test_mission_path_names_in_url_are_rejected(client, app, raw):
    root = app.state.settings.missions_dir.parent
    before = snapshot_state(client, root)
    outside = outside_files(root)
    url = f"{API}/missions/{raw}"
    responses = [client.get(url), client.get(f"{url}/plan"), client.get(f"{url}/prior"),
                 client.put(url, json={"yaml": TINY}, headers=AUTH),
                 client.delete(url, headers=AUTH)]
    for r in responses:
        # 404/422 from the API; 405 where the path leaves the API's routes and reaches the
        # console's static mount (PUT/DELETE)
        assert r.status_code in (404, 405, 422), (r.request.method, r.request.url, r.text)
    assert snapshot_state(client, root) == before and outside_files(root) == outside


def test_unknown_run_is_404(client):
    gets = ["/runs/nope", "/runs/nope/map", "/runs/nope/map.json", "/runs/nope/circles",
            "/runs/nope/circles/c1"]
    for url in gets:
        r = client.get(API + url)
        assert r.status_code == 404, url
        assert "nope" in r.json()["detail"], url
    posts = [("post", "/runs/nope/control", {"action": "pause"}),
             ("post", "/runs/nope/landing-query", {"x": 0, "y": 0, "radius": 1}),
             ("put", "/runs/nope/circles/c1", {"x": 0, "y": 0, "radius": 1}),
             ("delete", "/runs/nope/circles/c1", None)]
    for method, url, body in posts:
        kwargs = {"json": body} if body is not None else {}
        r = getattr(client, method)(API + url, headers=AUTH, **kwargs)
        assert r.status_code == 404, url
        assert "nope" in r.json()["detail"]
    assert client.get(f"{API}/runs").json() == []


@pytest.mark.parametrize("raw,field", [
    ('{"x":0,"y":0,"radius":NaN}', "radius"),
    ('{"x":NaN,"y":0,"radius":1}', "x"),
    ('{"x":0,"y":Infinity,"radius":1}', "y"),
    ('{"x":0,"y":0,"radius":-1}', "radius"),
    ('{"x":0,"y":0,"radius":0}', "radius"),
    ('{"x":0,"y":0,"radius":1e9}', "radius"),
    ('{"x":0,"y":0}', "radius"),
    ('{"x":"a","y":0,"radius":1}', "x"),
])
def test_bad_circles_are_422_and_change_nothing(done, raw, field):
    rid = done.run["id"]
    headers = {**AUTH, "content-type": "application/json"}
    before = snapshot_state(done, done.root)
    for method, url in (("post", f"{API}/runs/{rid}/landing-query"),
                        ("put", f"{API}/runs/{rid}/circles/bad")):
        r = getattr(done, method)(url, content=raw, headers=headers)
        assert r.status_code == 422, (url, r.text)
        assert any(p.startswith(f"body.{field}") for p in r.json()["detail"]), r.json()
    assert snapshot_state(done, done.root) == before
    assert done.get(f"{API}/runs/{rid}/circles/bad").status_code == 404


def test_bad_circle_id_is_422(done):
    rid = done.run["id"]
    before = snapshot_state(done, done.root)
    r = done.put(f"{API}/runs/{rid}/circles/a.b", json={"x": 6, "y": 6, "radius": 1},
                 headers=AUTH)
    assert r.status_code == 422 and "circle_id" in r.json()["detail"]
    assert snapshot_state(done, done.root) == before


def test_corrupt_log_upload_is_422_and_kept_nowhere(client, app):
    run = run_to_end(client)
    data = bytearray(client.get(f"{API}/logs/{run['log']}").content)
    root = app.state.settings.logs_dir.parent
    before = snapshot_state(client, root)
    rng = np.random.default_rng(0)
    flipped = bytearray(data)
    middle = len(flipped) // 2
    flipped[middle:middle + 64] = bytes(rng.integers(0, 256, 64, dtype=np.uint8))
    cases = {"random": (rng.integers(0, 256, 4096, dtype=np.uint8).tobytes(), "MCAP"),
             "flipped": (bytes(flipped), ""),
             "truncated": (bytes(data[: len(data) // 3]), "truncat"),
             "empty": (b"", "")}
    for label, (content, words) in cases.items():
        r = client.post(f"{API}/logs", params={"name": f"{label}.mcap"}, content=content,
                        headers=AUTH)
        assert r.status_code == 422, (label, r.text)
        assert isinstance(r.json()["detail"], str) and words in r.json()["detail"], label
        assert snapshot_state(client, root) == before, label
    assert not (app.state.settings.logs_dir / "random.mcap").exists()


def test_log_upload_bad_name_is_422(client, app):
    root = app.state.settings.logs_dir.parent
    before = snapshot_state(client, root)
    outside = outside_files(root)
    for name in ("../x.mcap", "x.txt", "a/b.mcap", ".mcap"):
        r = client.post(f"{API}/logs", params={"name": name}, content=b"\x89MCAP0\r\n",
                        headers=AUTH)
        assert r.status_code == 422, name
        assert "name" in r.json()["detail"]
    assert snapshot_state(client, root) == before and outside_files(root) == outside


def test_upload_over_size_limit_is_rejected_and_kept_nowhere(tmp_path):
    with TestClient(make_app(tmp_path, max_upload_mb=0.05)) as client:
        run = run_to_end(client)
        data = client.get(f"{API}/logs/{run['log']}").content
        assert len(data) > 0.05 * 1024 * 1024  # a valid log, only too large
        before = snapshot_state(client, tmp_path)
        r = client.post(f"{API}/logs", params={"name": "big.mcap"}, content=data, headers=AUTH)
        assert r.status_code in (413, 422), r.text
        assert "limit" in str(r.json()["detail"])
        assert snapshot_state(client, tmp_path) == before


def test_run_of_unknown_or_invalid_mission_creates_no_run(client, app):
    root = app.state.settings.missions_dir.parent
    before = snapshot_state(client, root)
    r = client.post(f"{API}/runs", json={"mission": "nope"}, headers=AUTH)
    assert r.status_code == 404 and "nope" in r.json()["detail"]
    r = client.post(f"{API}/runs", json={"mission": "broken"}, headers=AUTH)
    assert r.status_code == 422
    assert any(p.startswith("flight.speed") for p in r.json()["detail"])
    r = client.post(f"{API}/runs", json={"mission": "../tiny"}, headers=AUTH)
    assert r.status_code == 422 and "mission" in r.json()["detail"]
    for body, field in (({"mission": "tiny", "speed": 0}, "body.speed"),
                        ({"mission": "tiny", "speed": 101}, "body.speed"),
                        ({"mission": "tiny", "source": "radio"}, "body.source")):
        r = client.post(f"{API}/runs", json=body, headers=AUTH)
        assert r.status_code == 422
        assert any(p.startswith(field) for p in r.json()["detail"])
    assert snapshot_state(client, root) == before


def test_run_whose_terrain_fails_to_load_creates_no_run(client, app):
    """A mission that validates but whose DEM file is missing: 422 naming terrain.dem, and no
    run (nor log) is left behind."""
    missions_dir = app.state.settings.missions_dir
    (missions_dir / "nodem.yaml").write_text(
        TINY.replace("size: [12.0, 12.0]", "dem: terrains/missing.npy"))
    root = missions_dir.parent
    before = snapshot_state(client, root)
    r = client.post(f"{API}/runs", json={"mission": "nodem", "speed": 100}, headers=AUTH)
    assert r.status_code == 422
    assert "terrain.dem" in r.json()["detail"]
    assert snapshot_state(client, root) == before
    assert client.get(f"{API}/health").json()["runs_active"] == 0


@pytest.mark.parametrize("body", [
    {"source": "sim"},
    {"source": "live"},
    {"source": "log"},
], ids=["sim-without-mission", "live-without-mission", "log-without-log"])
def test_run_missing_conditional_field_is_422(client, app, body):
    root = app.state.settings.missions_dir.parent
    before = snapshot_state(client, root)
    r = client.post(f"{API}/runs", json=body, headers=AUTH)
    assert r.status_code == 422, r.text
    assert ("log" if body["source"] == "log" else "mission") in str(r.json()["detail"])
    assert snapshot_state(client, root) == before


@pytest.mark.parametrize("body", [{"action": "seek"}, {"action": "speed"}],
                         ids=["seek-without-t_s", "speed-without-speed"])
def test_control_missing_value_is_422(client, body):
    run = start_run(client, speed=0.2)
    r = client.post(f"{API}/runs/{run['id']}/control", json=body, headers=AUTH)
    assert r.status_code == 422, r.text
    assert ("t_s" if body["action"] == "seek" else "speed") in str(r.json()["detail"])
    assert client.get(f"{API}/runs/{run['id']}").json()["state"] in ("starting", "running")


@pytest.mark.parametrize("body,field", [
    ({"action": "jump"}, "body.action"),
    ({"action": "seek", "t_s": -1}, "body.t_s"),
    ({"action": "speed", "speed": 0}, "body.speed"),
    ({"action": "speed", "speed": 1000}, "body.speed"),
])
def test_control_invalid_body_is_422(done, body, field):
    before = snapshot_state(done, done.root)
    r = done.post(f"{API}/runs/{done.run['id']}/control", json=body, headers=AUTH)
    assert r.status_code == 422
    assert any(p.startswith(field) for p in r.json()["detail"]), r.json()
    assert snapshot_state(done, done.root) == before


@pytest.mark.parametrize("body", [{"action": "pause"}, {"action": "resume"}, {"action": "stop"},
                                  {"action": "speed", "speed": 2}, {"action": "seek", "t_s": 1}])
def test_control_of_finished_run_is_409(done, body):
    before = snapshot_state(done, done.root)
    r = done.post(f"{API}/runs/{done.run['id']}/control", json=body, headers=AUTH)
    assert r.status_code == 409
    assert "finished" in r.json()["detail"]
    assert snapshot_state(done, done.root) == before
    assert done.get(f"{API}/runs/{done.run['id']}").json()["speed"] == done.run["speed"]


def test_seek_on_live_run_is_409(client):
    run = start_run(client, source="live", speed=1.0)
    r = client.post(f"{API}/runs/{run['id']}/control", json={"action": "seek", "t_s": 1.0},
                    headers=AUTH)
    assert r.status_code == 409 and "live" in r.json()["detail"]
    assert client.get(f"{API}/runs/{run['id']}").json()["state"] == "running"


def test_max_runs_is_409_and_starts_nothing(tmp_path):
    with TestClient(make_app(tmp_path, max_runs=1)) as client:
        start_run(client, speed=0.2)
        before = snapshot_state(client, tmp_path)
        r = client.post(f"{API}/runs", json={"mission": "tiny"}, headers=AUTH)
        assert r.status_code == 409 and "max_runs" in r.json()["detail"]
        assert snapshot_state(client, tmp_path) == before


# =========================================================================== auth
def test_every_mutating_route_needs_the_token(client, app):
    root = app.state.settings.missions_dir.parent
    done_run = run_to_end(client)
    log_bytes = client.get(f"{API}/logs/{done_run['log']}").content
    live = start_run(client, speed=0.2)  # an active run (30 s): 'stop' would change it
    rid = live["id"]
    assert client.put(f"{API}/runs/{rid}/circles/c1", json={"x": 6, "y": 6, "radius": 1},
                      headers=AUTH).status_code == 200
    requests = {
        ("POST", "/api/v1/missions"): ("/missions", {"json": {"name": "auth", "yaml": TINY}}),
        ("PUT", "/api/v1/missions/{name}"): ("/missions/tiny", {"json": {"yaml": TINY + "#\n"}}),
        ("DELETE", "/api/v1/missions/{name}"): ("/missions/tiny", {}),
        ("POST", "/api/v1/runs"): ("/runs", {"json": {"mission": "tiny", "speed": 100}}),
        ("POST", "/api/v1/runs/{run_id}/control"): (f"/runs/{rid}/control",
                                                    {"json": {"action": "stop"}}),
        ("POST", "/api/v1/runs/{run_id}/landing-query"): (
            f"/runs/{rid}/landing-query", {"json": {"x": 6, "y": 6, "radius": 1}}),
        ("PUT", "/api/v1/runs/{run_id}/circles/{circle_id}"): (
            f"/runs/{rid}/circles/c2", {"json": {"x": 6, "y": 6, "radius": 1}}),
        ("DELETE", "/api/v1/runs/{run_id}/circles/{circle_id}"): (f"/runs/{rid}/circles/c1", {}),
        ("POST", "/api/v1/logs"): ("/logs?name=auth.mcap", {"content": log_bytes}),
        ("PUT", "/api/v1/viewer/{run_id}"): (f"/viewer/{rid}", {}),
        ("POST", "/api/v1/runs/{run_id}/emergency"): (f"/runs/{rid}/emergency", {"json": {}}),
        ("PUT", "/api/v1/runs/{run_id}/target"): (f"/runs/{rid}/target",
                                                  {"json": {"x": 6, "y": 6, "radius": 1}}),
    }
    paths = client.get("/openapi.json").json()["paths"]
    mutating = {(m.upper(), path) for path, ops in paths.items() for m in ops
                if m in ("post", "put", "patch", "delete")}
    assert mutating == set(requests), "a mutating route is not covered by this test"
    before = snapshot_state(client, root)
    for (method, _), (url, kwargs) in requests.items():
        for headers in ({}, {"Authorization": "Bearer wrong"}, {"Authorization": "Basic t"},
                        {"Authorization": "Bearer"}, {"Authorization": "t"}):
            r = client.request(method, API + url, headers=headers, **kwargs)
            assert r.status_code == 401, (method, url, headers, r.text)
            assert r.headers["www-authenticate"] == "Bearer"
            assert "token" in r.json()["detail"]
    after = snapshot_state(client, root)
    assert after["missions"] == before["missions"] and after["logs"] == before["logs"]
    assert after["circles"] == before["circles"]
    assert set(after["runs"]) == set(before["runs"])
    assert client.get(f"{API}/runs/{rid}").json()["state"] in ("running", "starting")


def test_reads_need_no_token(done):
    rid = done.run["id"]
    for url in ("/health", "/missions", "/missions/tiny", "/missions/tiny/plan", "/runs",
                f"/runs/{rid}", f"/runs/{rid}/map", f"/runs/{rid}/map.json",
                f"/runs/{rid}/circles", "/logs", f"/logs/{done.run['log']}",
                "/schemas/messages"):
        assert done.get(API + url).status_code == 200, url
