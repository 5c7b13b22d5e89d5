"""3-D viewer: terrain mesh known answers, GLB round trip, circles, a live viser smoke test and
the /viewer routes."""

from __future__ import annotations

import io
import struct
import threading
import types
import urllib.request

import numpy as np
import trimesh  # a viser dependency
import pytest
from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse
from fastapi.testclient import TestClient

from navcore.config import mission_from_dict
from navcore.detect import HAZARD, NOT_EVALUATED, SAFE, UNOBSERVED
from navcore.pipeline import Pipeline
from server.routes import viewer as viewer_routes
from server.runs import Circle, NotFound, RunManager
from server.settings import Settings
from server.viewer import (CIRCLE_RGB, CIRCLE_SEGMENTS, GREY_RANGE, HAZARD_RGB, LIFT_M,
                           NOT_EVALUATED_RGB, SAFE_RGB, Viewer, align_grid, circle_loops,
                           encode_glb, polyline_segments, shade_colors, take_snapshot,
                           terrain_mesh, vertical_fov_rad)

ORIGIN, RES = (10.0, 20.0), 0.5


def plane(rows: int = 3, cols: int = 3) -> np.ndarray:
    """z = 1 + 0.1 col + 0.2 row [m]."""
    r, c = np.mgrid[0:rows, 0:cols]
    return (1.0 + 0.1 * c + 0.2 * r).astype(np.float32)


def triangle_set(vertices: np.ndarray, faces: np.ndarray) -> set:
    """Faces as sets of rounded world (x, y) corners, independent of vertex order."""
    return {frozenset(tuple(np.round(vertices[i, :2], 6)) for i in f) for f in faces}


# --------------------------------------------------------------------------- terrain_mesh
def test_plane_3x3_gives_four_quads_eight_triangles_at_world_positions():
    v, f, c = terrain_mesh(plane(), None, ORIGIN, RES)
    assert v.dtype == np.float32 and f.dtype == np.int32 and c.dtype == np.uint8
    assert v.shape == (9, 3) and f.shape == (8, 3) and c.shape == (9, 3)
    # row-major: vertex 3 * row + col sits at origin + (col, row) * resolution
    expected = [(10.0 + 0.5 * col, 20.0 + 0.5 * row, 1.0 + 0.1 * col + 0.2 * row)
                for row in range(3) for col in range(3)]
    np.testing.assert_allclose(v, expected, atol=1e-6)
    # every triangle is half a 0.5 m cell square, counter-clockwise seen from +z
    p = v.astype(np.float64)[f]
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    cross_z = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    np.testing.assert_allclose(cross_z, RES * RES)          # = 2 x area 0.125 m², > 0
    # the 4 quads split along their SW-NE diagonal
    x = lambda col: 10.0 + 0.5 * col  # noqa: E731
    y = lambda row: 20.0 + 0.5 * row  # noqa: E731
    want = set()
    for row in range(2):
        for col in range(2):
            a, b = (x(col), y(row)), (x(col + 1), y(row))
            cc, d = (x(col + 1), y(row + 1)), (x(col), y(row + 1))
            want |= {frozenset([a, b, cc]), frozenset([a, cc, d])}
    assert triangle_set(v, f) == want


def test_unobserved_centre_cell_removes_every_face_on_it():
    z = plane()
    z[1, 1] = np.nan                                       # world (10.5, 20.5)
    v, f, c = terrain_mesh(z, None, ORIGIN, RES)
    assert v.shape == (8, 3) and len(c) == 8
    assert not np.any((np.isclose(v[:, 0], 10.5)) & np.isclose(v[:, 1], 20.5))
    # of the 8 triangles 6 touch the centre; the SE and NW quads keep the one that does not
    assert triangle_set(v, f) == {
        frozenset([(10.5, 20.0), (11.0, 20.0), (11.0, 20.5)]),
        frozenset([(10.0, 20.5), (10.5, 21.0), (10.0, 21.0)]),
    }


def test_unobserved_corner_cell_removes_only_its_faces():
    z = plane()
    z[0, 0] = np.nan                                       # SW corner, world (10, 20)
    v, f, _ = terrain_mesh(z, None, ORIGIN, RES)
    assert v.shape == (8, 3)
    assert f.min() >= 0 and f.max() < 8                    # indices into the compacted list
    np.testing.assert_allclose(v[0], (10.5, 20.0, 1.1), atol=1e-6)  # first vertex: (row 0, col 1)
    assert len(f) == 6                    # both triangles of the SW quad use its SW corner
    assert all((10.0, 20.0) not in t for t in triangle_set(v, f))


def test_colours_follow_labels():
    label = np.array([[SAFE, HAZARD, NOT_EVALUATED],
                      [UNOBSERVED, UNOBSERVED, UNOBSERVED],
                      [SAFE, SAFE, HAZARD]], np.uint8)
    z = plane()
    v, f, c = terrain_mesh(z, label, ORIGIN, RES)
    assert tuple(c[0]) == SAFE_RGB and tuple(c[1]) == HAZARD_RGB
    assert tuple(c[2]) == NOT_EVALUATED_RGB
    assert tuple(c[6]) == SAFE_RGB and tuple(c[8]) == HAZARD_RGB
    grey = c[3:6]
    assert np.all(grey[:, 0] == grey[:, 1]) and np.all(grey[:, 1] == grey[:, 2])
    assert grey[0, 0] < grey[1, 0] < grey[2, 0]            # higher ground is lighter
    assert GREY_RANGE[0] <= grey.min() and grey.max() <= GREY_RANGE[1]


def test_no_label_gives_grey_by_height():
    v, f, c = terrain_mesh(plane(), None, ORIGIN, RES)
    assert np.all(c[:, 0] == c[:, 1]) and np.all(c[:, 1] == c[:, 2])
    assert c[0, 0] == GREY_RANGE[0] and c[8, 0] == GREY_RANGE[1]  # lowest / highest


def test_step_subsamples_and_keeps_the_most_cautious_label():
    z = plane(5, 5)
    label = np.full((5, 5), SAFE, np.uint8)
    label[1, 1] = HAZARD                                   # inside vertex (0, 0)'s block
    label[2, 3] = NOT_EVALUATED                            # inside vertex (1, 1)'s block
    v, f, c = terrain_mesh(z, label, ORIGIN, RES, step=2)
    assert v.shape == (9, 3) and f.shape == (8, 3)
    np.testing.assert_allclose(v[4], (11.0, 21.0, 1.0 + 0.2 + 0.4), atol=1e-6)  # cell (2, 2)
    np.testing.assert_allclose(v[8], (12.0, 22.0, 1.0 + 0.4 + 0.8), atol=1e-6)  # cell (4, 4)
    assert tuple(c[0]) == HAZARD_RGB and tuple(c[4]) == NOT_EVALUATED_RGB
    assert all(tuple(c[i]) == SAFE_RGB for i in (1, 2, 3, 5, 6, 7, 8))


def test_terrain_mesh_rejects_bad_input():
    with pytest.raises(ValueError, match="step"):
        terrain_mesh(plane(), None, ORIGIN, RES, step=0)
    with pytest.raises(ValueError, match="label shape"):
        terrain_mesh(plane(), np.zeros((2, 2), np.uint8), ORIGIN, RES)
    with pytest.raises(ValueError, match="resolution"):
        terrain_mesh(plane(), None, ORIGIN, 0.0)


def test_all_unobserved_gives_an_empty_mesh():
    v, f, c = terrain_mesh(np.full((4, 4), np.nan, np.float32), None, ORIGIN, RES)
    assert v.shape == (0, 3) and f.shape == (0, 3) and c.shape == (0, 3)


def test_512_grid_is_vectorised_to_256_vertices_per_side():
    z = np.zeros((512, 512), np.float32)
    v, f, _ = terrain_mesh(z, np.ones((512, 512), np.uint8), (0.0, 0.0), 0.06, step=2)
    assert len(v) == 256 * 256 and len(f) == 2 * 255 * 255


# --------------------------------------------------------------------------- helpers
def test_align_grid_moves_labels_by_the_origin_offset():
    src = np.arange(9, dtype=np.uint8).reshape(3, 3) + 1
    # src origin one cell east and two cells north of dst's: src[r, c] -> dst[r + 2, c + 1]
    out = align_grid(src, (1.0, 2.0), (0.0, 0.0), 1.0, (4, 4), fill=0)
    want = np.zeros((4, 4), np.uint8)
    want[2:4, 1:4] = src[0:2, 0:3]
    np.testing.assert_array_equal(out, want)
    assert np.all(align_grid(src, (10.0, 0.0), (0.0, 0.0), 1.0, (4, 4)) == 0)  # no overlap


def test_encode_glb_round_trips_through_trimesh():
    v, f, c = terrain_mesh(plane(), None, ORIGIN, RES)
    glb = encode_glb(v, f, c)
    magic, version, length = struct.unpack("<4sII", glb[:12])
    assert magic == b"glTF" and version == 2 and length == len(glb) and length % 4 == 0
    scene = trimesh.load(io.BytesIO(glb), file_type="glb", process=False)
    (mesh,) = scene.geometry.values()
    np.testing.assert_allclose(mesh.vertices, v, atol=1e-6)
    np.testing.assert_array_equal(mesh.faces, f)


def test_shade_colors_is_a_hillshade():
    normals = np.array([[0, 0, 1], [1, -1, -2]], np.float64) / [[1], [np.sqrt(6)]]
    out = shade_colors(np.array([[200, 100, 0], [200, 100, 0]], np.uint8), normals, 0.5)
    k = 0.5 + 0.5 * 2 / np.sqrt(6)                 # sun (-1, 1, 2) / sqrt(6), n = +z
    np.testing.assert_array_equal(out[0], np.rint(np.array([200, 100, 0]) * k))
    np.testing.assert_array_equal(out[1], [100, 50, 0])   # facing away: ambient only


def test_circle_loops_sit_on_the_terrain():
    z = np.full((20, 20), 2.0, np.float32)
    z[:, 10:] = np.nan                                    # east half unobserved
    seg = circle_loops(np.array([[5.0, 5.0, 2.0]]), z, (0.0, 0.0), 0.5)
    assert seg.shape == (CIRCLE_SEGMENTS, 2, 3)
    np.testing.assert_allclose(np.hypot(seg[..., 0] - 5, seg[..., 1] - 5), 2.0, atol=1e-5)
    np.testing.assert_allclose(seg[..., 2], 2.0 + LIFT_M, atol=1e-6)  # gaps take the median
    np.testing.assert_allclose(seg[:-1, 1], seg[1:, 0])                # a closed loop
    np.testing.assert_allclose(seg[-1, 1], seg[0, 0])


def test_polyline_and_fov():
    seg = polyline_segments(np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0]]))
    np.testing.assert_allclose(seg, [[[0, 0, 0], [1, 0, 0]], [[1, 0, 0], [1, 1, 0]]])
    assert polyline_segments(np.zeros((1, 3))).shape == (0, 2, 3)
    assert vertical_fov_rad(640, 480, 90.0) == pytest.approx(2 * np.arctan(0.75))


# --------------------------------------------------------------------------- live viewer
MISSION = {
    "name": "viewer_test",
    "terrain": {"size": [12.0, 12.0], "resolution": 0.05,
                "rocks": {"density": 0.1, "diameter": 0.4}, "seed": 3},
    "flight": {"waypoints": [[4.0, 6.0, 4.0], [5.0, 6.0, 4.0]], "speed": 1.0, "frame_rate": 2.0},
    "camera": {"width": 96, "height": 72, "hfov_deg": 90},
    "map": {"layers": 2, "resolution": 0.1, "size": 64},
    "detector": {"safety_radius": 0.4, "keep_out_radius": 0.3, "rock_radius": 0.15},
}


@pytest.fixture(scope="module")
def fake_run():
    """A small flown pipeline wrapped in an object with Run's viewable attributes."""
    from navcore.depth import range_image
    from navcore.sim.source import SimulatedFlight

    mission = mission_from_dict(MISSION)
    flight = SimulatedFlight(mission)
    pipe = Pipeline(mission)
    trajectory, pose = [], None
    for frame in list(flight.depth_frames())[:3]:
        pipe.feed(range_image(frame, mission.stereo_noise))
        pose = frame.pose
        trajectory.append(tuple(float(v) for v in pose.position))
    pipe.detect()
    circle = Circle("c1", 4.5, 6.0, 1.0, False, "test")
    circle.result = pipe.query(4.5, 6.0, 1.0)
    return types.SimpleNamespace(id="run1", lock=threading.RLock(), pipeline=pipe, pose=pose,
                                 trajectory=trajectory, circles={"c1": circle},
                                 mission=mission, state="running", frame_index=3)


def test_snapshot_copies_under_the_lock(fake_run):
    snap = take_snapshot(fake_run, None)
    assert snap.mmap is not fake_run.pipeline.map and snap.mmap is not None
    np.testing.assert_array_equal(snap.mmap.view().elevation,
                                  fake_run.pipeline.map.view().elevation)
    assert snap.label is not fake_run.pipeline.landing.label
    assert take_snapshot(fake_run, snap.terrain_key).mmap is None     # unchanged: no copy
    assert snap.circles[0][:3] == (4.5, 6.0, 1.0) and snap.circles[0][3] in CIRCLE_RGB


def test_viewer_serves_and_draws_a_run(fake_run):
    viewer = Viewer("127.0.0.1", 0, period_s=60.0)
    viewer.start()
    try:
        assert viewer.url.startswith("http://127.0.0.1:") and viewer.port > 0
        viewer.show(fake_run)
        assert viewer.run_id == "run1"
        assert viewer.refresh() is True
        names = set(viewer._handles)
        assert {"/terrain", "/vehicle", "/vehicle/frustum", "/trajectory", "/circles"} <= names
        assert viewer._handles["/circles"].points.shape == (CIRCLE_SEGMENTS, 2, 3)
        assert viewer._handles["/trajectory"].points.shape == (2, 2, 3)
        np.testing.assert_allclose(viewer._handles["/vehicle"].position, fake_run.pose.position)
        assert viewer.refresh() is True                      # second pass updates in place
        opener = urllib.request.build_opener(urllib.request.ProxyHandler({}))
        with opener.open(viewer.url, timeout=10) as response:
            assert response.status == 200
            assert b"<html" in response.read(4096).lower()
        viewer.show(None)
        assert viewer.refresh() is False and not viewer._handles
    finally:
        viewer.stop()
    assert viewer._thread is None
    with pytest.raises(RuntimeError, match="after stop"):
        viewer.refresh()


def test_viewer_follows_the_newest_run_until_one_is_selected(fake_run):
    other = types.SimpleNamespace(**{**vars(fake_run), "id": "run2"})
    manager = types.SimpleNamespace(runs={"run1": fake_run, "run2": other})
    viewer = Viewer(runs=manager)
    assert viewer.run_id == "run2"
    assert Viewer("0.0.0.0", 8081).url == "http://0.0.0.0:8081"     # wildcard kept for clients
    assert Viewer("::1", 8081).url == "http://[::1]:8081"
    viewer.show(fake_run)
    assert viewer.run_id == "run1"


# --------------------------------------------------------------------------- routes
class StubViewer:
    url, port = "http://127.0.0.1:8081", 8081

    def __init__(self):
        self.run_id = None

    def show(self, run):
        self.run_id = run.id


def make_client(tmp_path, viewer) -> TestClient:
    settings = Settings(api_token="tok", logs_dir=tmp_path)
    app = FastAPI()
    app.state.settings, app.state.runs, app.state.viewer = settings, RunManager(settings), viewer

    @app.exception_handler(NotFound)
    async def not_found(_: Request, err: NotFound):
        return JSONResponse({"detail": str(err)}, status_code=404)

    app.include_router(viewer_routes.router, prefix="/api/v1")
    return TestClient(app)


def test_viewer_route_disabled(tmp_path):
    client = make_client(tmp_path, None)
    r = client.get("/api/v1/viewer")
    assert r.status_code == 404 and r.json() == {"detail": "3D viewer disabled"}
    r = client.put("/api/v1/viewer/x", headers={"Authorization": "Bearer tok"})
    assert r.status_code == 404 and r.json() == {"detail": "3D viewer disabled"}


def test_viewer_route_selects_a_run(tmp_path, fake_run):
    stub = StubViewer()
    client = make_client(tmp_path, stub)
    assert client.get("/api/v1/viewer").json() == {"url": stub.url, "port": 8081, "run_id": None}
    assert client.put("/api/v1/viewer/run1").status_code == 401
    r = client.put("/api/v1/viewer/nope", headers={"Authorization": "Bearer tok"})
    assert r.status_code == 404 and "nope" in r.json()["detail"]
    client.app.state.runs.runs["run1"] = fake_run
    r = client.put("/api/v1/viewer/run1", headers={"Authorization": "Bearer tok"})
    assert r.status_code == 200 and r.json()["run_id"] == "run1" and stub.run_id == "run1"
    assert client.get("/api/v1/viewer").json()["run_id"] == "run1"
