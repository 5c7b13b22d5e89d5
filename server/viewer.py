"""3-D view of one run with viser: terrain coloured by safety, vehicle, camera, sites, circles.

`Viewer` runs viser's own web server (its client is served at `Viewer.url`) and a daemon
thread that redraws the selected run about once a second. Each refresh copies what it needs
under `run.lock` (map memory, landing labels, pose, trajectory, sites, circles: a memcpy, no
computation) and builds the geometry after releasing it, so the run's worker never waits for
the viewer longer than that copy.

Scene nodes (stable names; handles are updated in place, or removed and re-added under the
same name when their shape changes):

  /terrain            GLB mesh with vertex colours (see `terrain_mesh`, `encode_glb`)
  /vehicle            frame axes at the camera pose T_world_camera
  /vehicle/frustum    camera frustum (OpenCV convention, like navcore's camera frame)
  /trajectory         line segments through the camera positions so far
  /sites/current      green balls on pins: sites of the latest landing map
  /sites/remembered   blue balls on pins: remembered sites no longer in the latest landing map
  /sites/pins         the pins (PIN_M tall, from the site's ground point up)
  /circles            line loops of the landing circles at terrain height, coloured by status

World frame as everywhere: x east, y north, z up, metres. viser's add_mesh_simple takes one
colour per mesh, so the terrain goes through `add_glb` with a COLOR_0 attribute (the way
viser's maintainers recommend for per-vertex colours).
"""

from __future__ import annotations

import json
import logging
import math
import struct
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from navcore.detect import HAZARD, NOT_EVALUATED, SAFE, UNOBSERVED
from navcore.mapping import MultiResolutionMap

log = logging.getLogger("server.viewer")

# sRGB colours; the landing labels match server/maps.py (the console's 2-D layer)
SAFE_RGB = (60, 190, 60)
HAZARD_RGB = (230, 50, 50)
NOT_EVALUATED_RGB = (230, 210, 40)
GREY_RANGE = (90, 210)            # observed, not (yet) labelled: grey ramp low -> high [0-255]
SITE_RGB = (120, 255, 90)
REMEMBERED_RGB = (60, 110, 255)
TRAJECTORY_RGB = (40, 40, 70)
VEHICLE_RGB = (255, 170, 0)
CIRCLE_RGB = {"ok": (0, 220, 255), "insufficient_data": (255, 110, 0),
              "no_valid_site": (255, 0, 200), None: (235, 235, 235)}
CIRCLE_SEGMENTS = 64
LIFT_M = 0.05                     # circles and sites float this far above the terrain [m]
PIN_M = 1.0                       # height of a site's pin [m]


# --------------------------------------------------------------------------- pure geometry
def _label_priority_max(label: np.ndarray, step: int, shape: tuple[int, int]) -> np.ndarray:
    """(rows, cols) label of each step x step block starting at the vertex cell, the most
    cautious label winning: hazard > not evaluated > safe > unobserved."""
    if step == 1:
        return label[: shape[0], : shape[1]]
    rank_of = np.zeros(256, np.uint8)                 # label -> rank
    rank_of[[UNOBSERVED, SAFE, NOT_EVALUATED, HAZARD]] = (0, 1, 2, 3)
    label_of = np.array([UNOBSERVED, SAFE, NOT_EVALUATED, HAZARD], np.uint8)
    rows, cols = shape
    padded = np.zeros((rows * step, cols * step), np.uint8)
    r, c = min(label.shape[0], rows * step), min(label.shape[1], cols * step)
    padded[:r, :c] = rank_of[label[:r, :c]]
    blocks = padded.reshape(rows, step, cols, step).max(axis=(1, 3))
    return label_of[blocks]


def terrain_mesh(elevation: np.ndarray, label: np.ndarray | None, origin: tuple[float, float],
                 resolution: float, step: int = 1
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Triangle mesh of an elevation grid, coloured by landing label.

    elevation : (n_rows, n_cols) float, NaN where unobserved; row = +y, col = +x
    label : (n_rows, n_cols) uint8 landing labels on the same grid (0 unobserved, 1 safe,
        2 hazard, 3 not evaluated), or None (all grey)
    origin : world (x, y) [m] of the centre of cell [0, 0]; resolution [m/cell]
    step : keep every step-th cell in each direction (vertex (i, j) sits at cell
        (i*step, j*step)); its colour is the most cautious label of the step x step cells
        from there (hazard > not evaluated > safe > unobserved).

    Returns
    -------
    vertices : (V, 3) float32 world x, y, z [m] of the observed vertices, in row-major order
    faces : (F, 3) int32, two triangles per grid square, counter-clockwise seen from +z
        (a triangle only where its three vertices are observed)
    colors : (V, 3) uint8 sRGB: safe green, hazard red, not evaluated yellow, observed but
        unlabelled grey shaded by height (low dark, high light)
    """
    elevation = np.asarray(elevation)
    if elevation.ndim != 2:
        raise ValueError(f"elevation must be 2-D (got shape {elevation.shape})")
    if label is not None and np.shape(label) != elevation.shape:
        raise ValueError(f"label shape {np.shape(label)} != elevation shape {elevation.shape}")
    if not (isinstance(step, (int, np.integer)) and step >= 1):
        raise ValueError(f"step must be an integer >= 1 (got {step!r})")
    if not (math.isfinite(resolution) and resolution > 0):
        raise ValueError(f"resolution must be positive (got {resolution!r})")

    z = elevation[::step, ::step].astype(np.float32)
    rows, cols = z.shape
    ok = np.isfinite(z)
    flat_ok = ok.ravel()

    # faces on the full vertex grid, then compacted to the observed vertices
    idx = np.arange(rows * cols, dtype=np.int64).reshape(rows, cols)
    a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()      # (i, j), (i, j+1)
    c, d = idx[1:, 1:].ravel(), idx[1:, :-1].ravel()        # (i+1, j+1), (i+1, j)
    tris = np.stack([np.stack([a, b, c], 1), np.stack([a, c, d], 1)], 1).reshape(-1, 3)
    tris = tris[flat_ok[tris].all(axis=1)]
    new_index = np.cumsum(flat_ok) - 1
    faces = new_index[tris].astype(np.int32)

    r_idx, c_idx = np.nonzero(ok)
    res_v = resolution * step
    vertices = np.empty((r_idx.size, 3), np.float32)
    vertices[:, 0] = origin[0] + c_idx * res_v
    vertices[:, 1] = origin[1] + r_idx * res_v
    vertices[:, 2] = z[ok]

    colors = np.empty((r_idx.size, 3), np.uint8)
    zs = vertices[:, 2]
    if zs.size:
        lo, hi = (float(v) for v in np.percentile(zs, (2, 98)))
        t = np.clip((zs - lo) / (hi - lo), 0, 1) if hi > lo else np.full(zs.shape, 0.5)
        grey = np.rint(GREY_RANGE[0] + t * (GREY_RANGE[1] - GREY_RANGE[0])).astype(np.uint8)
        colors[:] = grey[:, None]
    if label is not None and zs.size:
        lab = _label_priority_max(np.asarray(label, np.uint8), step, (rows, cols))[ok]
        for value, rgb in ((SAFE, SAFE_RGB), (HAZARD, HAZARD_RGB),
                           (NOT_EVALUATED, NOT_EVALUATED_RGB)):
            colors[lab == value] = rgb
    return vertices, faces, colors


def align_grid(src: np.ndarray, src_origin: tuple[float, float], dst_origin: tuple[float, float],
               resolution: float, dst_shape: tuple[int, int], fill: Any = 0) -> np.ndarray:
    """`src` (same resolution, other origin) resampled onto a grid at `dst_origin` with
    `dst_shape`: src cell [r, c] lands on dst cell [r + dr, c + dc], dr and dc the origin
    offset in whole cells; dst cells outside src get `fill`."""
    out = np.full(dst_shape, fill, dtype=src.dtype)
    dc = int(round((src_origin[0] - dst_origin[0]) / resolution))
    dr = int(round((src_origin[1] - dst_origin[1]) / resolution))
    r0, r1 = max(dr, 0), min(dr + src.shape[0], dst_shape[0])
    c0, c1 = max(dc, 0), min(dc + src.shape[1], dst_shape[1])
    if r1 > r0 and c1 > c0:
        out[r0:r1, c0:c1] = src[r0 - dr:r1 - dr, c0 - dc:c1 - dc]
    return out


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(V, 3) float32 area-weighted unit vertex normals; (0, 0, 1) for unused vertices."""
    v = vertices.astype(np.float64)
    fn = np.cross(v[faces[:, 1]] - v[faces[:, 0]], v[faces[:, 2]] - v[faces[:, 0]])
    n = np.zeros_like(v)
    for k in range(3):                                  # 3 corners x 3 axes, vectorised
        for axis in range(3):
            n[:, axis] += np.bincount(faces[:, k], weights=fn[:, axis], minlength=len(v))
    length = np.linalg.norm(n, axis=1)
    n[length == 0] = (0.0, 0.0, 1.0)
    length[length == 0] = 1.0
    return (n / length[:, None]).astype(np.float32)


def srgb_to_linear_u8(rgb: np.ndarray) -> np.ndarray:
    """uint8 sRGB -> uint8 linear (glTF vertex colours are linear)."""
    c = np.asarray(rgb, np.float32) / 255.0
    lin = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    return np.rint(lin * 255.0).astype(np.uint8)


def shade_colors(colors: np.ndarray, normals: np.ndarray, ambient: float = 0.55,
                 sun_dir: tuple[float, float, float] = (-1.0, 1.0, 2.0)) -> np.ndarray:
    """(V, 3) uint8 colours darkened by a hillshade: ambient + (1 - ambient) * max(n . sun, 0),
    the sun (unit of `sun_dir`) high in the north-west as on maps."""
    sun = np.asarray(sun_dir, np.float64)
    lam = np.clip(np.asarray(normals, np.float64) @ (sun / np.linalg.norm(sun)), 0.0, 1.0)
    factor = ambient + (1.0 - ambient) * lam
    return np.clip(np.rint(colors * factor[:, None]), 0, 255).astype(np.uint8)


def encode_glb(vertices: np.ndarray, faces: np.ndarray, colors: np.ndarray,
               normals: np.ndarray | None = None, unlit: bool = False) -> bytes:
    """A binary glTF 2.0 with one triangle mesh: POSITION, NORMAL, COLOR_0 (sRGB `colors`
    converted to linear), uint32 indices, and a rough, non-metallic, double-sided material
    whose base colour is white so the vertex colours show as they are; `unlit` adds
    KHR_materials_unlit (colours shown exactly, no scene lighting)."""
    vertices = np.ascontiguousarray(vertices, np.float32)
    faces = np.ascontiguousarray(faces, np.uint32)
    if normals is None:
        normals = vertex_normals(vertices, faces)
    rgba = np.full((len(vertices), 4), 255, np.uint8)
    rgba[:, :3] = srgb_to_linear_u8(colors)
    chunks = [vertices.tobytes(), np.ascontiguousarray(normals, np.float32).tobytes(),
              rgba.tobytes(), faces.tobytes()]
    offsets = np.cumsum([0] + [len(c) for c in chunks[:-1]]).tolist()  # all multiples of 4
    nv, ni = len(vertices), faces.size
    vmin = vertices.min(axis=0).tolist() if nv else [0.0, 0.0, 0.0]
    vmax = vertices.max(axis=0).tolist() if nv else [0.0, 0.0, 0.0]
    doc = {
        "asset": {"version": "2.0", "generator": "landing-station server.viewer"},
        "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0, "name": "terrain"}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "NORMAL": 1, "COLOR_0": 2},
                                    "indices": 3, "material": 0, "mode": 4}]}],
        "materials": [{"pbrMetallicRoughness": {"baseColorFactor": [1, 1, 1, 1],
                                                "metallicFactor": 0.0, "roughnessFactor": 0.9},
                       "doubleSided": True,
                       **({"extensions": {"KHR_materials_unlit": {}}} if unlit else {})}],
        "buffers": [{"byteLength": sum(len(c) for c in chunks)}],
        **({"extensionsUsed": ["KHR_materials_unlit"]} if unlit else {}),
        "bufferViews": [
            {"buffer": 0, "byteOffset": offsets[0], "byteLength": len(chunks[0]), "target": 34962},
            {"buffer": 0, "byteOffset": offsets[1], "byteLength": len(chunks[1]), "target": 34962},
            {"buffer": 0, "byteOffset": offsets[2], "byteLength": len(chunks[2]), "target": 34962},
            {"buffer": 0, "byteOffset": offsets[3], "byteLength": len(chunks[3]), "target": 34963},
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": nv, "type": "VEC3",
             "min": vmin, "max": vmax},
            {"bufferView": 1, "componentType": 5126, "count": nv, "type": "VEC3"},
            {"bufferView": 2, "componentType": 5121, "normalized": True, "count": nv,
             "type": "VEC4"},
            {"bufferView": 3, "componentType": 5125, "count": ni, "type": "SCALAR"},
        ],
    }
    js = json.dumps(doc, separators=(",", ":")).encode()
    js += b" " * (-len(js) % 4)
    binary = b"".join(chunks)
    binary += b"\0" * (-len(binary) % 4)
    total = 12 + 8 + len(js) + 8 + len(binary)
    return b"".join([struct.pack("<4sII", b"glTF", 2, total),
                     struct.pack("<I4s", len(js), b"JSON"), js,
                     struct.pack("<I4s", len(binary), b"BIN\0"), binary])


def circle_loops(circles: np.ndarray, elevation: np.ndarray, origin: tuple[float, float],
                 resolution: float, segments: int = CIRCLE_SEGMENTS) -> np.ndarray:
    """(K * segments, 2, 3) float32 line segments of K circles [(x, y, radius), ...] at the
    terrain height: each loop vertex takes the nearest observed cell's elevation, unobserved
    ones the median of the loop's observed ones (or of the whole grid, or 0), plus LIFT_M."""
    circles = np.asarray(circles, np.float64).reshape(-1, 3)
    k = len(circles)
    angle = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    x = circles[:, :1] + circles[:, 2:] * np.cos(angle)[None, :]          # (K, S)
    y = circles[:, 1:2] + circles[:, 2:] * np.sin(angle)[None, :]
    n_rows, n_cols = elevation.shape
    col = np.rint((x - origin[0]) / resolution).astype(np.int64)
    row = np.rint((y - origin[1]) / resolution).astype(np.int64)
    inside = (row >= 0) & (row < n_rows) & (col >= 0) & (col < n_cols)
    z = np.full(x.shape, np.nan)
    z[inside] = elevation[row[inside], col[inside]]
    seen = np.isfinite(elevation)
    overall = float(np.median(elevation[seen])) if seen.any() else 0.0
    with np.errstate(all="ignore"):
        loop_median = np.array([np.median(zk[np.isfinite(zk)]) if np.isfinite(zk).any()
                                else overall for zk in z]) if k else np.zeros(0)
    z = np.where(np.isfinite(z), z, loop_median[:, None]) + LIFT_M
    pts = np.stack([x, y, z], axis=-1).astype(np.float32)                # (K, S, 3)
    return np.stack([pts, np.roll(pts, -1, axis=1)], axis=2).reshape(-1, 2, 3)


def polyline_segments(points: np.ndarray) -> np.ndarray:
    """(N - 1, 2, 3) float32 segments joining consecutive points (N, 3)."""
    p = np.asarray(points, np.float32).reshape(-1, 3)
    return np.stack([p[:-1], p[1:]], axis=1)


def rotation_wxyz(R: np.ndarray) -> np.ndarray:
    """(4,) unit quaternion w, x, y, z of a rotation matrix (3, 3)."""
    from viser import transforms as tf
    return np.asarray(tf.SO3.from_matrix(np.asarray(R, np.float64)).wxyz)


def vertical_fov_rad(width: int, height: int, hfov_deg: float) -> float:
    """Vertical field of view [rad] of a pinhole camera from its horizontal one."""
    return 2.0 * math.atan(math.tan(math.radians(hfov_deg) / 2.0) * height / width)


# --------------------------------------------------------------------------- snapshot
@dataclass
class Snapshot:
    """What one refresh needs from a run, copied under its lock."""

    run_id: str
    state: str
    frame: int
    terrain_key: tuple
    mmap: MultiResolutionMap | None        # a private copy, or None when unchanged
    label: np.ndarray | None
    label_origin: tuple[float, float] | None
    label_resolution: float | None
    sites: np.ndarray                      # (K, 3)
    remembered: np.ndarray                 # (M, 3)
    T_world_camera: np.ndarray | None
    trajectory: list
    circles: list = field(default_factory=list)   # (x, y, radius, status | None)
    camera: tuple[int, int, float] = (640, 480, 100.0)


def _xyz(sites) -> np.ndarray:
    return np.array([(s.x, s.y, s.z) for s in sites], np.float64).reshape(-1, 3)


def take_snapshot(run, last_key: tuple | None) -> Snapshot:
    """Copy the run's viewable state under `run.lock` (memcpy only; the map copy is skipped
    when its key equals `last_key`)."""
    with run.lock:
        pipe = run.pipeline
        mmap, landing = pipe.map, pipe.landing
        key = (id(pipe), id(mmap), mmap.frames, mmap.points_fused, int(mmap.start[0]),
               int(mmap.start[1]), id(landing), getattr(landing, "t_ns", None))
        copy = None
        label = origin = res = None
        if key != last_key:
            copy = MultiResolutionMap.from_state(mmap.cfg, mmap.state())
            if landing is not None:
                label = landing.label.copy()
                origin, res = tuple(landing.origin), float(landing.resolution)
        current = list(landing.sites) if landing is not None else []
        memory = list(pipe.memory.sites)
        pose = getattr(run, "pose", None)
        T = None if pose is None else np.array(pose.T_world_camera, np.float64)
        trajectory = list(getattr(run, "trajectory", []))
        circles = [(float(c.x), float(c.y), float(c.radius),
                    getattr(getattr(c, "result", None), "status", None))
                   for c in getattr(run, "circles", {}).values()]
        cam = run.mission.camera
        snap = Snapshot(str(run.id), str(getattr(run, "state", "")),
                        int(getattr(run, "frame_index", 0)), key, copy, label, origin, res,
                        _xyz(current), np.zeros((0, 3)), T, trajectory, circles,
                        (int(cam.width), int(cam.height), float(cam.hfov_deg)))
    fresh = {(round(s.x, 3), round(s.y, 3)) for s in current}
    snap.remembered = _xyz([s for s in memory if (round(s.x, 3), round(s.y, 3)) not in fresh])
    return snap


# --------------------------------------------------------------------------- viewer
class Viewer:
    """A viser server showing one run; see the module docstring.

    host, port: where viser listens (port 0: a free port picked by the OS; a busy port makes
      viser try the next ones, so read the real one from `url` / `port`).
    period_s: refresh period of the background thread [s].
    max_mesh_side: the terrain mesh keeps at most this many vertices per side.
    runs: optional run manager (anything with a `runs` dict); while no run is selected with
      `show`, the viewer shows its newest run.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0, period_s: float = 1.0,
                 max_mesh_side: int = 256, runs=None):
        if not 0 <= int(port) <= 65535:
            raise ValueError(f"port must be in [0, 65535] (got {port})")
        if not period_s > 0:
            raise ValueError(f"period_s must be positive (got {period_s})")
        if max_mesh_side < 2:
            raise ValueError(f"max_mesh_side must be >= 2 (got {max_mesh_side})")
        self.host, self._port, self.period_s = host, int(port), float(period_s)
        self.max_mesh_side = int(max_mesh_side)
        self._runs = runs
        self._server = None
        self._run = None
        self._select_lock = threading.Lock()
        self._refresh_lock = threading.Lock()
        self._wake = threading.Event()
        self._stopping = threading.Event()
        self._thread: threading.Thread | None = None
        self._handles: dict[str, Any] = {}
        self._drawn_run: str | None = None
        self._terrain_key: tuple | None = None
        self._terrain_grid: tuple[np.ndarray, tuple[float, float], float] | None = None
        self._status = None
        self._camera_placed = False
        self.refreshes = 0
        self.last_refresh_ms = 0.0

    # ----------------------------------------------------------------- lifecycle
    def start(self) -> None:
        """Start viser's server (no browser is opened) and the refresh thread."""
        if self._server is not None:
            return
        import viser

        self._server = viser.ViserServer(host=self.host, port=self._port,
                                         label="Landing station", verbose=False)
        self._server.scene.set_up_direction("+z")
        self._status = self._server.gui.add_markdown("No run selected.")
        self._stopping.clear()
        self._thread = threading.Thread(target=self._loop, name="viewer", daemon=True)
        self._thread.start()
        log.info("3-D viewer at %s", self.url)

    def stop(self) -> None:
        """Stop the refresh thread and viser's server."""
        self._stopping.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        with self._refresh_lock:                # not while a refresh() draws
            if self._server is not None:
                self._server.stop()
                self._server = None
            self._handles.clear()
            self._drawn_run, self._terrain_key, self._terrain_grid = None, None, None
            self._camera_placed = False

    @property
    def port(self) -> int:
        """The port viser listens on (the requested one until started)."""
        return self._server.get_port() if self._server is not None else self._port

    @property
    def url(self) -> str:
        """http://host:port of viser's client, with the host it binds to: a wildcard
        (0.0.0.0, [::]) stays as it is, for a client to replace by the host it reached."""
        host = self.host or "0.0.0.0"
        host = f"[{host}]" if ":" in host else host
        return f"http://{host}:{self.port}"

    # ----------------------------------------------------------------- selection
    def current(self):
        """The run on display: the selected one, else the newest of `runs`, else None."""
        with self._select_lock:
            run = self._run
        if run is None and self._runs is not None:
            newest = list(getattr(self._runs, "runs", {}).values())[-1:]
            run = newest[0] if newest else None
        return run

    @property
    def run_id(self) -> str | None:
        run = self.current()
        return None if run is None else str(run.id)

    def show(self, run) -> None:
        """Display `run` (a server.runs.Run, or any object with the same attributes); None
        drops the selection (back to the newest run of `runs`, or an empty scene). The
        scene is redrawn at once by the refresh thread."""
        with self._select_lock:
            self._run = run
        self._wake.set()

    # ----------------------------------------------------------------- refresh
    def _loop(self) -> None:
        while not self._stopping.is_set():
            self._wake.wait(self.period_s)
            self._wake.clear()
            if self._stopping.is_set():
                break
            try:
                self.refresh()
            except Exception:  # noqa: BLE001 - a failed redraw must not end the viewer
                log.exception("3-D viewer refresh failed")
                time.sleep(self.period_s)

    def refresh(self) -> bool:
        """Redraw the scene from the selected run once; False when nothing is shown."""
        with self._refresh_lock:
            if self._server is None:
                raise RuntimeError("Viewer.refresh() before start() or after stop()")
            t0 = time.perf_counter()
            run = self.current()
            if run is None or str(run.id) != self._drawn_run:
                self._clear()
                self._drawn_run = None if run is None else str(run.id)
            if run is None:
                self._set_status("No run selected.")
                return False
            snap = take_snapshot(run, self._terrain_key)
            self._draw(snap)
            self.refreshes += 1
            self.last_refresh_ms = (time.perf_counter() - t0) * 1e3
            return True

    def _clear(self) -> None:
        for handle in reversed(list(self._handles.values())):   # children before parents
            try:
                handle.remove()
            except Exception:  # noqa: BLE001 - already gone on the client
                pass
        self._handles.clear()
        self._terrain_key = None
        self._terrain_grid = None
        self._camera_placed = False

    def _draw(self, snap: Snapshot) -> None:
        if snap.mmap is not None:
            self._draw_terrain(snap)
            self._terrain_key = snap.terrain_key
            if not self._camera_placed and "/terrain" in self._handles:
                self._place_camera(snap)
        self._draw_vehicle(snap)
        path = polyline_segments(np.asarray(snap.trajectory, np.float64))
        self._draw_lines("/trajectory", path, TRAJECTORY_RGB, 2.0)
        self._draw_sites(snap)
        self._draw_circles(snap)
        n_sites, n_mem = len(snap.sites), len(snap.remembered)
        self._set_status(f"**Run** `{snap.run_id}` · {snap.state} · frame {snap.frame}  \n"
                         f"sites: {n_sites} current (green), {n_mem} remembered (blue)  \n"
                         f"circles: {len(snap.circles)}")

    def _draw_terrain(self, snap: Snapshot) -> None:
        view = snap.mmap.view()
        elevation, origin, res = view.elevation, tuple(view.origin), float(view.resolution)
        label = None
        if snap.label is not None and snap.label_resolution is not None \
                and abs(snap.label_resolution - res) < 1e-9:
            label = align_grid(snap.label, snap.label_origin, origin, res, elevation.shape, 0)
        step = max(1, math.ceil(max(elevation.shape) / self.max_mesh_side))
        vertices, faces, colors = terrain_mesh(elevation, label, origin, res, step)
        self._terrain_grid = (elevation[::step, ::step], origin, res * step)
        handle = self._handles.get("/terrain")
        if len(faces) == 0:
            if handle is not None:
                handle.visible = False
            return
        normals = vertex_normals(vertices, faces)
        glb = encode_glb(vertices, faces, shade_colors(colors, normals), normals, unlit=True)
        if handle is None:
            self._handles["/terrain"] = self._server.scene.add_glb(
                "/terrain", glb, cast_shadow=False, receive_shadow=False)
        else:
            handle.glb_data = glb
            handle.visible = True

    def _place_camera(self, snap: Snapshot) -> None:
        """Initial camera of clients that connect later: the map window from the south-west,
        above it (browsers already connected keep their own camera)."""
        cx, cy = (float(v) for v in snap.mmap.center())
        half = snap.mmap.cfg.size * snap.mmap.resolution / 2
        ground = self._ground_z(cx, cy)
        z0 = 0.0 if ground is None else ground
        cam = self._server.initial_camera
        cam.look_at = (cx, cy, z0)
        cam.position = (cx - 0.6 * half, cy - 1.2 * half, z0 + 1.2 * half)
        cam.up = (0.0, 0.0, 1.0)
        self._camera_placed = True

    def _ground_z(self, x: float, y: float) -> float | None:
        if self._terrain_grid is None:
            return None
        grid, origin, res = self._terrain_grid
        r, c = int(round((y - origin[1]) / res)), int(round((x - origin[0]) / res))
        if 0 <= r < grid.shape[0] and 0 <= c < grid.shape[1] and np.isfinite(grid[r, c]):
            return float(grid[r, c])
        seen = np.isfinite(grid)
        return float(np.median(grid[seen])) if seen.any() else None

    def _draw_vehicle(self, snap: Snapshot) -> None:
        frame = self._handles.get("/vehicle")
        if snap.T_world_camera is None:
            if frame is not None:
                frame.visible = False
            return
        T = snap.T_world_camera
        position, wxyz = T[:3, 3].copy(), rotation_wxyz(T[:3, :3])
        ground = self._ground_z(float(T[0, 3]), float(T[1, 3]))
        altitude = float(T[2, 3]) - ground if ground is not None else 5.0
        size = float(np.clip(0.2 * altitude, 0.5, 5.0))
        width, height, hfov = snap.camera
        fov, aspect = vertical_fov_rad(width, height, hfov), width / height
        scene = self._server.scene
        if frame is None:
            frame = self._handles["/vehicle"] = scene.add_frame(
                "/vehicle", axes_length=0.5, axes_radius=0.03, wxyz=wxyz, position=position)
            self._handles["/vehicle/frustum"] = scene.add_camera_frustum(
                "/vehicle/frustum", fov=fov, aspect=aspect, scale=size, color=VEHICLE_RGB,
                thickness=2.0, thickness_units="screen", cast_shadow=False)
        else:
            frame.position, frame.wxyz, frame.visible = position, wxyz, True
            frustum = self._handles["/vehicle/frustum"]
            frustum.fov, frustum.aspect, frustum.scale = fov, aspect, size

    def _draw_lines(self, name: str, segments: np.ndarray, rgb, thickness_px: float,
                    colors: np.ndarray | None = None) -> None:
        """Line segments (N, 2, 3) with one colour or per-segment colours (N, 2, 3)."""
        handle = self._handles.get(name)
        if len(segments) == 0:
            if handle is not None:
                handle.visible = False
            return
        col = np.asarray(rgb, np.uint8) if colors is None else colors
        if handle is not None and (colors is None or handle.points.shape == segments.shape):
            handle.points = segments        # same shape or a single colour: update in place
            if colors is not None:
                handle.colors = col
            handle.visible = True
            return
        if handle is not None:
            handle.remove()
        self._handles[name] = self._server.scene.add_line_segments(
            name, segments, col, thickness=thickness_px, thickness_units="screen")

    def _draw_points(self, name: str, points: np.ndarray, rgb, size_m: float) -> None:
        handle = self._handles.get(name)
        if len(points) == 0:
            if handle is not None:
                handle.visible = False
            return
        pts = np.asarray(points, np.float32)
        if handle is None:
            self._handles[name] = self._server.scene.add_point_cloud(
                name, pts, np.asarray(rgb, np.uint8), point_size=size_m, point_shape="circle",
                precision="float32")
        else:
            handle.points, handle.visible = pts, True

    def _draw_sites(self, snap: Snapshot) -> None:
        """A pin per site, PIN_M tall, with a ball on top: green current, blue remembered."""
        lift = np.float32([0.0, 0.0, PIN_M])
        self._draw_points("/sites/current", snap.sites + lift, SITE_RGB, 0.4)
        self._draw_points("/sites/remembered", snap.remembered + lift, REMEMBERED_RGB, 0.35)
        base = np.concatenate([snap.sites, snap.remembered]).astype(np.float32)
        pins = np.stack([base + np.float32([0, 0, LIFT_M]), base + lift], axis=1)
        rgb = np.array([SITE_RGB] * len(snap.sites) + [REMEMBERED_RGB] * len(snap.remembered),
                       np.uint8).reshape(-1, 3)
        self._draw_lines("/sites/pins", pins, None, 3.0, np.repeat(rgb[:, None], 2, axis=1))

    def _draw_circles(self, snap: Snapshot) -> None:
        if not snap.circles:
            self._draw_lines("/circles", np.zeros((0, 2, 3), np.float32), (0, 0, 0), 3.0)
            return
        xyr = np.array([c[:3] for c in snap.circles], np.float64)
        if self._terrain_grid is not None:
            grid, origin, res = self._terrain_grid
        else:
            grid, origin, res = np.full((1, 1), np.nan, np.float32), (0.0, 0.0), 1.0
        segments = circle_loops(xyr, grid, origin, res)
        per = np.array([CIRCLE_RGB.get(c[3], CIRCLE_RGB[None]) for c in snap.circles], np.uint8)
        colors = np.broadcast_to(np.repeat(per, CIRCLE_SEGMENTS, axis=0)[:, None, :],
                                 segments.shape).copy()
        self._draw_lines("/circles", segments, None, 3.0, colors)

    def _set_status(self, text: str) -> None:
        if self._status is not None and self._status.content != text:
            self._status.content = text


__all__ = ["Viewer", "terrain_mesh", "align_grid", "encode_glb", "circle_loops",
           "polyline_segments", "vertex_normals", "take_snapshot", "Snapshot"]
