"""Record and replay runs as MCAP files: the only module that knows mcap.

A log holds one run: the mission (metadata record "mission", key "json"), the run info
(metadata "run", key "json"), and JSON-encoded messages whose schemas carry Foxglove's
well-known names, so Foxglove shows them without a plug-in:

=====================  =========================  ==========================================
topic                  schema                     content
=====================  =========================  ==========================================
/camera/depth          foxglove.RawImage          depth [mm], "16UC1", little-endian rows
/camera/calibration    foxglove.CameraCalibration pinhole K/P, written when it changes
/pose/estimate         foxglove.PoseInFrame       estimated T_world_camera, frame "world"
/pose/truth            foxglove.PoseInFrame       true T_world_camera (simulated runs)
/tf                    foxglove.FrameTransform    world -> camera (estimated pose)
/map/elevation         foxglove.Grid              float32 [m], NaN where unobserved
/map/landing           foxglove.Grid              uint8 landing labels
/sites                 navcore.Sites              LandingSite.to_dict() list
/events                navcore.Event              {t_ns, kind, message, data}
=====================  =========================  ==========================================

Times: every message's mcap log_time and publish_time are its `t_ns`; message bodies carry
`timestamp: {sec, nsec}`. Two navcore extension fields make replay bit-exact where the
Foxglove layout alone would round: PoseInFrame `T_world_camera` (the 4x4, row-major) and
Grid `origin` (world x, y of the centre of cell [0, 0]; Foxglove's `pose` is the corner).
Foxglove ignores them.

Crash safety: messages are grouped in zstd chunks of about `chunk_size` bytes; each chunk is
self-contained and is pushed to the operating system as soon as it is written, so a run
that crashes or is killed leaves a log that reads (`allow_truncated=True`) up to its last
complete chunk. Reading a truncated file walks the records in file order and stops at the
first record that is cut off.
"""

from __future__ import annotations

import base64
import bisect
import dataclasses
import io
import json
import logging
import math
import os
import struct
import zlib
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    Message,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.stream_reader import CRCValidationError, breakup_chunk
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

from navcore.errors import InvalidInput, NavcoreError
from navcore.types import DepthFrame, LandingSite, PoseStamped

log = logging.getLogger(__name__)

__all__ = [
    "LogError", "LogWriter", "LoggedEvent", "LoggedLanding",
    "read_mission", "read_run_info", "iter_frames", "iter_events", "read_landing",
    "validate_log", "frame_count",
    "TOPIC_DEPTH", "TOPIC_CALIBRATION", "TOPIC_POSE_ESTIMATE", "TOPIC_POSE_TRUTH", "TOPIC_TF",
    "TOPIC_ELEVATION", "TOPIC_LANDING", "TOPIC_SITES", "TOPIC_EVENTS",
]


class LogError(NavcoreError):
    """A log file cannot be read: not MCAP, truncated, corrupt (CRC) or lacking metadata."""

    def __init__(self, path: str | os.PathLike, reason: str):
        self.path = str(path)
        self.reason = reason
        super().__init__(f"log {self.path!r}: {reason}")


# --------------------------------------------------------------------------- topics
TOPIC_DEPTH = "/camera/depth"
TOPIC_CALIBRATION = "/camera/calibration"
TOPIC_POSE_ESTIMATE = "/pose/estimate"
TOPIC_POSE_TRUTH = "/pose/truth"
TOPIC_TF = "/tf"
TOPIC_ELEVATION = "/map/elevation"
TOPIC_LANDING = "/map/landing"
TOPIC_SITES = "/sites"
TOPIC_EVENTS = "/events"

FRAME_WORLD = "world"
FRAME_CAMERA = "camera"
METADATA_MISSION = "mission"
METADATA_RUN = "run"
METADATA_KEY = "json"

# foxglove.NumericType
NUMERIC_UINT8 = 1
NUMERIC_FLOAT32 = 7
NUMERIC_FLOAT64 = 8

_MAGIC = b"\x89MCAP0\r\n"
_RECORD_HEADER = struct.Struct("<BQ")
_FOOTER_RECORD_SIZE = 9 + 8 + 8 + 4


# --------------------------------------------------------------------------- JSON schemas
def _time_schema(description: str) -> dict:
    return {"type": "object", "title": "time", "description": description,
            "properties": {"sec": {"type": "integer", "minimum": 0},
                           "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}}


def _vector3_schema(description: str) -> dict:
    return {"title": "foxglove.Vector3", "type": "object", "description": description,
            "properties": {k: {"type": "number", "description": f"{k} coordinate length"}
                           for k in "xyz"}}


def _quaternion_schema(description: str) -> dict:
    return {"title": "foxglove.Quaternion", "type": "object", "description": description,
            "properties": {k: {"type": "number", "description": f"{k} value"} for k in "xyzw"}}


def _pose_schema(description: str) -> dict:
    return {"title": "foxglove.Pose", "type": "object", "description": description,
            "properties": {
                "position": _vector3_schema("Point denoting position in 3D space"),
                "orientation": _quaternion_schema("Quaternion denoting orientation in 3D space"),
            }}


def _number_array(n: int | None, description: str) -> dict:
    out: dict = {"type": "array", "items": {"type": "number"}, "description": description}
    if n is not None:
        out.update(minItems=n, maxItems=n)
    return out


def _object_schema(title: str, description: str, properties: dict) -> dict:
    return {"title": title, "description": description, "type": "object",
            "properties": properties}


_NUMERIC_TYPES = ["UNKNOWN", "UINT8", "INT8", "UINT16", "INT16", "UINT32", "INT32",
                  "FLOAT32", "FLOAT64"]

_T_WORLD_CAMERA_SCHEMA = _number_array(
    16, "navcore extension: T_world_camera (4x4, row-major), exact to float64")

SCHEMA_RAW_IMAGE = _object_schema("foxglove.RawImage", "A raw image", {
    "timestamp": _time_schema("Timestamp of image"),
    "frame_id": {"type": "string", "description": "Frame of reference for the image"},
    "width": {"type": "integer", "minimum": 0, "description": "Image width in pixels"},
    "height": {"type": "integer", "minimum": 0, "description": "Image height in pixels"},
    "encoding": {"type": "string", "description": "Encoding of the raw image data"},
    "step": {"type": "integer", "minimum": 0, "description": "Byte length of a single row"},
    "data": {"type": "string", "contentEncoding": "base64", "description": "Raw image data"},
})

SCHEMA_CAMERA_CALIBRATION = _object_schema(
    "foxglove.CameraCalibration", "Camera calibration parameters", {
        "timestamp": _time_schema("Timestamp of calibration data"),
        "frame_id": {"type": "string", "description": "Frame of reference for the camera"},
        "width": {"type": "integer", "minimum": 0, "description": "Image width"},
        "height": {"type": "integer", "minimum": 0, "description": "Image height"},
        "distortion_model": {"type": "string", "description": "Name of distortion model"},
        "D": _number_array(None, "Distortion parameters"),
        "K": _number_array(9, "Intrinsic camera matrix (3x3 row-major matrix)"),
        "R": _number_array(9, "Rectification matrix (3x3 row-major matrix)"),
        "P": _number_array(12, "Projection/camera matrix (3x4 row-major matrix)"),
    })

SCHEMA_POSE_IN_FRAME = _object_schema(
    "foxglove.PoseInFrame", "A timestamped pose for an object or reference frame in 3D space", {
        "timestamp": _time_schema("Timestamp of pose"),
        "frame_id": {"type": "string", "description": "Frame of reference for pose position "
                     "and orientation"},
        "pose": _pose_schema("Pose in 3D space"),
        "T_world_camera": _T_WORLD_CAMERA_SCHEMA,
    })

SCHEMA_FRAME_TRANSFORM = _object_schema(
    "foxglove.FrameTransform", "A transform between two reference frames in 3D space", {
        "timestamp": _time_schema("Timestamp of transform"),
        "parent_frame_id": {"type": "string", "description": "Name of the parent frame"},
        "child_frame_id": {"type": "string", "description": "Name of the child frame"},
        "translation": _vector3_schema("Translation component of the transform"),
        "rotation": _quaternion_schema("Rotation component of the transform"),
    })

SCHEMA_GRID = _object_schema("foxglove.Grid", "A 2D grid of data", {
    "timestamp": _time_schema("Timestamp of grid"),
    "frame_id": {"type": "string", "description": "Frame of reference"},
    "pose": _pose_schema("Origin of grid's corner relative to frame of reference; grid is "
                         "positioned in the x-y plane relative to this origin"),
    "column_count": {"type": "integer", "minimum": 0, "description": "Number of grid columns"},
    "cell_size": {"title": "foxglove.Vector2", "type": "object",
                  "description": "Size of single grid cell along x and y axes, relative to pose",
                  "properties": {k: {"type": "number", "description": f"{k} coordinate length"}
                                 for k in "xy"}},
    "row_stride": {"type": "integer", "minimum": 0,
                   "description": "Number of bytes between rows in data"},
    "cell_stride": {"type": "integer", "minimum": 0,
                    "description": "Number of bytes between cells within a row in data"},
    "fields": {"type": "array", "description": "Fields in data", "items": {
        "title": "foxglove.PackedElementField", "type": "object",
        "description": "A field present within each element in a byte array of packed elements.",
        "properties": {
            "name": {"type": "string", "description": "Name of the field"},
            "offset": {"type": "integer", "minimum": 0,
                       "description": "Byte offset from start of data buffer"},
            "type": {"title": "foxglove.NumericType",
                     "description": "Type of data in the field. Integers are stored using "
                                    "little-endian byte order.",
                     "oneOf": [{"title": name, "const": code}
                               for code, name in enumerate(_NUMERIC_TYPES)]},
        }}},
    "data": {"type": "string", "contentEncoding": "base64",
             "description": "Grid cell data, interpreted using fields, in row-major (y-major) "
                            "order"},
    "origin": {"type": "object", "description": "navcore extension: world x, y [m] of the "
               "centre of cell [0, 0], exact to float64",
               "properties": {"x": {"type": "number"}, "y": {"type": "number"}}},
})

_SITE_FIELD_TYPES = {
    "float": {"type": ["number", "null"]},
    "int": {"type": "integer"},
    "bool": {"type": "boolean"},
    "list[str]": {"type": "array", "items": {"type": "string"}},
}

SCHEMA_SITES = _object_schema("navcore.Sites", "Landing sites found by the detector", {
    "t_ns": {"type": "integer", "minimum": 0, "description": "Detection time [ns]"},
    "sites": {"type": "array", "description": "Sites, best first", "items": {
        "title": "navcore.LandingSite", "type": "object",
        "properties": {f.name: _SITE_FIELD_TYPES.get(str(f.type), {})
                       for f in dataclasses.fields(LandingSite)}}},
})

SCHEMA_EVENT = _object_schema("navcore.Event", "A run event (state change, warning, query)", {
    "t_ns": {"type": "integer", "minimum": 0, "description": "Event time [ns]"},
    "kind": {"type": "string", "description": "Event kind, e.g. 'state' or 'warning'"},
    "message": {"type": "string", "description": "Human-readable message"},
    "data": {"description": "Any JSON value attached to the event"},
})

# topic -> schema; the channel order of every log
CHANNELS: dict[str, dict] = {
    TOPIC_DEPTH: SCHEMA_RAW_IMAGE,
    TOPIC_CALIBRATION: SCHEMA_CAMERA_CALIBRATION,
    TOPIC_POSE_ESTIMATE: SCHEMA_POSE_IN_FRAME,
    TOPIC_POSE_TRUTH: SCHEMA_POSE_IN_FRAME,
    TOPIC_TF: SCHEMA_FRAME_TRANSFORM,
    TOPIC_ELEVATION: SCHEMA_GRID,
    TOPIC_LANDING: SCHEMA_GRID,
    TOPIC_SITES: SCHEMA_SITES,
    TOPIC_EVENTS: SCHEMA_EVENT,
}


# --------------------------------------------------------------------------- records read back
class LoggedLanding(NamedTuple):
    """The landing products of one detection, as read back from a log.

    elevation : (rows, cols) float32 [m], NaN where unobserved
    label : (rows, cols) uint8 landing labels
    origin : world (x, y) [m] of the centre of cell [0, 0]; resolution [m / cell]
    """

    t_ns: int
    elevation: np.ndarray
    label: np.ndarray
    origin: tuple[float, float]
    resolution: float
    sites: list[LandingSite]


class LoggedEvent(NamedTuple):
    """One /events message."""

    t_ns: int
    kind: str
    message: str
    data: Any


# --------------------------------------------------------------------------- rotations
def quaternion_from_rotation(R: np.ndarray) -> tuple[float, float, float, float]:
    """Unit quaternion (x, y, z, w), w >= 0, of a rotation matrix `R` (3, 3) float64
    (Shepperd's method: the largest of w, x, y, z is taken from the diagonal)."""
    m = np.asarray(R, dtype=np.float64)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = s / 4, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = (m[0, 1] + m[1, 0]) / s, s / 4, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, s / 4, (m[1, 0] - m[0, 1]) / s
    qa = np.array(q, dtype=np.float64)
    qa /= np.linalg.norm(qa)
    if qa[3] < 0:
        qa = -qa
    return float(qa[0]), float(qa[1]), float(qa[2]), float(qa[3])


def rotation_from_quaternion(x: float, y: float, z: float, w: float) -> np.ndarray:
    """(3, 3) float64 rotation matrix of the quaternion (x, y, z, w) (normalised first)."""
    n = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


# --------------------------------------------------------------------------- encoders
def _stamp(t_ns: int) -> dict:
    return {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000}


def _b64(a: np.ndarray, dtype: str) -> str:
    return base64.b64encode(np.ascontiguousarray(a, dtype=dtype).tobytes()).decode("ascii")


def _pose_fields(T: np.ndarray) -> dict:
    """foxglove.Pose of a (4, 4) transform."""
    qx, qy, qz, qw = quaternion_from_rotation(T[:3, :3])
    return {"position": {"x": float(T[0, 3]), "y": float(T[1, 3]), "z": float(T[2, 3])},
            "orientation": {"x": qx, "y": qy, "z": qz, "w": qw}}


def encode_pose_in_frame(pose: PoseStamped) -> dict:
    """foxglove.PoseInFrame of `pose` in frame "world", with the exact 4x4 alongside."""
    T = np.asarray(pose.T_world_camera, dtype=np.float64)
    return {"timestamp": _stamp(pose.t_ns), "frame_id": FRAME_WORLD, "pose": _pose_fields(T),
            "T_world_camera": [float(v) for v in T.ravel()]}


def encode_frame_transform(pose: PoseStamped) -> dict:
    """foxglove.FrameTransform world -> camera."""
    p = _pose_fields(np.asarray(pose.T_world_camera, dtype=np.float64))
    return {"timestamp": _stamp(pose.t_ns), "parent_frame_id": FRAME_WORLD,
            "child_frame_id": FRAME_CAMERA, "translation": p["position"],
            "rotation": p["orientation"]}


def encode_raw_depth(t_ns: int, depth_mm: np.ndarray) -> dict:
    """foxglove.RawImage "16UC1" of `depth_mm` (H, W) uint16, little-endian rows."""
    h, w = depth_mm.shape
    return {"timestamp": _stamp(t_ns), "frame_id": FRAME_CAMERA, "width": int(w),
            "height": int(h), "encoding": "16UC1", "step": int(w) * 2,
            "data": _b64(depth_mm, "<u2")}


def encode_calibration(t_ns: int, intrinsics: tuple, baseline_m: float | None = None) -> dict:
    """foxglove.CameraCalibration of (width, height, f, cx, cy): plumb_bob, no distortion;
    a stereo baseline B goes into P[3] = -f·B as for the second camera of a stereo pair."""
    width, height, f, cx, cy = intrinsics
    f, cx, cy = float(f), float(cx), float(cy)
    tx = 0.0 if baseline_m is None else -f * float(baseline_m)
    return {"timestamp": _stamp(t_ns), "frame_id": FRAME_CAMERA, "width": int(width),
            "height": int(height), "distortion_model": "plumb_bob", "D": [0.0] * 5,
            "K": [f, 0.0, cx, 0.0, f, cy, 0.0, 0.0, 1.0],
            "R": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            "P": [f, 0.0, cx, tx, 0.0, f, cy, 0.0, 0.0, 0.0, 1.0, 0.0]}


def encode_grid(t_ns: int, values: np.ndarray, name: str, origin: tuple[float, float],
                resolution: float) -> dict:
    """foxglove.Grid of one float32 or uint8 layer (rows, cols), row = +y, col = +x; its
    pose is the corner of cell [0, 0], half a cell below-left of `origin` (the centre)."""
    dtype, code, size = {np.dtype(np.float32): ("<f4", NUMERIC_FLOAT32, 4),
                         np.dtype(np.float64): ("<f8", NUMERIC_FLOAT64, 8),
                         np.dtype(np.uint8): ("u1", NUMERIC_UINT8, 1)}[values.dtype]
    rows, cols = values.shape
    ox, oy, res = float(origin[0]), float(origin[1]), float(resolution)
    return {"timestamp": _stamp(t_ns), "frame_id": FRAME_WORLD,
            "pose": {"position": {"x": ox - res / 2, "y": oy - res / 2, "z": 0.0},
                     "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
            "column_count": int(cols), "cell_size": {"x": res, "y": res},
            "row_stride": int(cols) * size, "cell_stride": size,
            "fields": [{"name": name, "offset": 0, "type": code}],
            "data": _b64(values, dtype), "origin": {"x": ox, "y": oy}}


def _jsonable(value: Any) -> Any:
    """`value` with numpy scalars/arrays as Python values and non-finite floats as None."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, np.generic):
        return _jsonable(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _dumps(field: str, obj: Any) -> bytes:
    try:
        return json.dumps(obj, allow_nan=False, separators=(",", ":")).encode()
    except (TypeError, ValueError) as err:
        raise InvalidInput(field, obj, f"not JSON-serialisable ({err})") from None


# --------------------------------------------------------------------------- decoders
def decode_pose(msg: dict) -> np.ndarray:
    """(4, 4) float64 T_world_camera of a PoseInFrame: the exact matrix when the navcore
    extension is present, else from position and orientation."""
    if "T_world_camera" in msg:
        return np.array(msg["T_world_camera"], dtype=np.float64).reshape(4, 4)
    p, q = msg["pose"]["position"], msg["pose"]["orientation"]
    T = np.eye(4)
    T[:3, :3] = rotation_from_quaternion(q["x"], q["y"], q["z"], q["w"])
    T[:3, 3] = (p["x"], p["y"], p["z"])
    return T


def _t_of(stamp: dict) -> int:
    return int(stamp["sec"]) * 1_000_000_000 + int(stamp["nsec"])


def decode_raw_depth(msg: dict) -> np.ndarray:
    """(H, W) uint16 depth [mm] of a "16UC1" RawImage (rows may be padded: step >= 2W)."""
    h, w, step = int(msg["height"]), int(msg["width"]), int(msg["step"])
    if msg["encoding"] not in ("16UC1", "mono16"):
        raise ValueError(f"encoding {msg['encoding']!r} is not 16UC1")
    raw = base64.b64decode(msg["data"])
    if step < 2 * w or len(raw) < step * h:
        raise ValueError(f"data holds {len(raw)} bytes, need {h} rows of step {step} >= {2 * w}")
    rows = np.frombuffer(raw, dtype=np.uint8, count=step * h).reshape(h, step)[:, :2 * w]
    return np.ascontiguousarray(rows).view("<u2").astype(np.uint16)


def decode_calibration(msg: dict) -> tuple[tuple[int, int, float, float, float], float | None]:
    """(width, height, f, cx, cy) of a CameraCalibration (f = K[0, 0]) and its stereo
    baseline [m] (None when P[3] is 0)."""
    K, P = msg["K"], msg.get("P") or [0.0] * 12
    intr = int(msg["width"]), int(msg["height"]), float(K[0]), float(K[2]), float(K[5])
    return intr, (-float(P[3]) / intr[2] if P[3] else None)


_NATIVE = {"u1": np.uint8, "<f4": np.float32, "<f8": np.float64}


def decode_grid(msg: dict) -> tuple[np.ndarray, tuple[float, float], float]:
    """The first field of a Grid as (rows, cols) array, the world (x, y) of the centre of
    cell [0, 0] and the resolution [m / cell]."""
    field = msg["fields"][0]
    dtype = {NUMERIC_UINT8: "u1", NUMERIC_FLOAT32: "<f4", NUMERIC_FLOAT64: "<f8"}[field["type"]]
    item = np.dtype(dtype).itemsize
    cols, row_stride, cell_stride = int(msg["column_count"]), int(msg["row_stride"]), \
        int(msg["cell_stride"])
    raw = base64.b64decode(msg["data"])
    rows = len(raw) // row_stride if row_stride else 0
    buf = np.frombuffer(raw, dtype=np.uint8, count=rows * row_stride).reshape(rows, row_stride)
    idx = int(field["offset"]) + cell_stride * np.arange(cols)[:, None] + np.arange(item)
    cells = np.ascontiguousarray(buf[:, idx.ravel()]).view(dtype).reshape(rows, cols)
    res = float(msg["cell_size"]["x"])
    if "origin" in msg:
        origin = (float(msg["origin"]["x"]), float(msg["origin"]["y"]))
    else:
        p = msg["pose"]["position"]
        origin = (float(p["x"]) + res / 2, float(p["y"]) + res / 2)
    return cells.astype(_NATIVE[dtype]), origin, res


# --------------------------------------------------------------------------- writer
class LogWriter:
    """Writes one run to an MCAP file (zstd chunks, indexed, statistics in the summary).

    Parameters
    ----------
    path : the .mcap file to create (replaced if it exists)
    mission_json : the mission as JSON (`mission.model_dump_json()`), metadata "mission"
    run_info : JSON-ready facts about the run (source, seed, versions), metadata "run"
    chunk_size : bytes of messages per chunk; a crash loses at most the chunk in progress

    Not thread-safe: the caller serialises calls. `counts` maps topic -> messages written.
    """

    def __init__(self, path: str | os.PathLike, mission_json: str,
                 run_info: dict | None = None, chunk_size: int = 1 << 20):
        if not isinstance(mission_json, str):
            raise InvalidInput("mission_json", type(mission_json).__name__, "must be a str")
        try:
            json.loads(mission_json)
        except ValueError as err:
            raise InvalidInput("mission_json", mission_json[:80], f"not JSON ({err})") from None
        if int(chunk_size) <= 0:
            raise InvalidInput("chunk_size", chunk_size, "must be > 0 bytes")
        run_json = _dumps("run_info", _jsonable(run_info or {})).decode()
        self.path = Path(path)
        self.counts: dict[str, int] = {topic: 0 for topic in CHANNELS}
        self._closed = False
        self._last_frame_ns: int | None = None
        self._last_intrinsics: tuple | None = None
        try:
            self._file = open(self.path, "wb")
        except OSError as err:
            raise LogError(self.path, f"cannot create ({err.strerror})") from None
        self._writer = Writer(self._file, chunk_size=int(chunk_size),
                              compression=CompressionType.ZSTD, enable_data_crcs=True)
        self._writer.start(library=f"navcore.logio; {LIBRARY_IDENTIFIER}")
        schema_ids: dict[str, int] = {}
        self._channel_ids: dict[str, int] = {}
        for topic, schema in CHANNELS.items():
            name = schema["title"]
            if name not in schema_ids:
                schema_ids[name] = self._writer.register_schema(
                    name, "jsonschema", json.dumps(schema).encode())
            self._channel_ids[topic] = self._writer.register_channel(
                topic, "json", schema_ids[name])
        self._writer.add_metadata(METADATA_MISSION, {METADATA_KEY: mission_json})
        self._writer.add_metadata(METADATA_RUN, {METADATA_KEY: run_json})
        self._file.flush()

    # ------------------------------------------------------------------ context manager
    def __enter__(self) -> "LogWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def closed(self) -> bool:
        return self._closed

    # ------------------------------------------------------------------ messages
    def _add(self, topic: str, t_ns: int, obj: dict) -> None:
        if self._closed:
            raise LogError(self.path, f"writer is closed (writing {topic})")
        data = _dumps(topic, obj)
        before = self._file.tell()
        self._writer.add_message(self._channel_ids[topic], log_time=t_ns, data=data,
                                 publish_time=t_ns, sequence=self.counts[topic])
        self.counts[topic] += 1
        if self._file.tell() != before:
            # a chunk was just written: hand it to the OS so a crash keeps it
            self._file.flush()

    def write_frame(self, frame: DepthFrame) -> None:
        """Depth image, calibration (when it changes), estimated and true pose and the
        world -> camera transform of one frame, all at log time `frame.t_ns`."""
        t = _check_t("frame.t_ns", frame.t_ns)
        if self._last_frame_ns is not None and t <= self._last_frame_ns:
            raise InvalidInput("frame.t_ns", t, f"must increase (last frame {self._last_frame_ns})")
        depth = _check_depth(frame)
        pose = _check_pose("frame.pose", frame.pose)
        truth = None if frame.truth is None else _check_pose("frame.truth", frame.truth)
        intr = (*frame.intrinsics, frame.baseline_m)
        # everything is checked: a frame is written whole or not at all
        if self._last_intrinsics != intr:
            self._add(TOPIC_CALIBRATION, t, encode_calibration(t, intr[:5], frame.baseline_m))
            self._last_intrinsics = intr
        if truth is not None:
            self._add(TOPIC_POSE_TRUTH, t, encode_pose_in_frame(truth))
        self._add(TOPIC_POSE_ESTIMATE, t, encode_pose_in_frame(pose))
        self._add(TOPIC_TF, t, encode_frame_transform(pose))
        self._add(TOPIC_DEPTH, t, encode_raw_depth(t, depth))  # last: marks a whole frame
        self._last_frame_ns = t

    def write_landing(self, t_ns: int, lmap) -> None:
        """Elevation (float32, NaN kept) and label (uint8) grids and the sites of a
        `navcore.detect.LandingMap` at log time `t_ns`."""
        t = _check_t("t_ns", t_ns)
        elev = np.asarray(lmap.elevation, dtype=np.float32)
        label = np.asarray(lmap.label)
        if elev.ndim != 2 or label.shape != elev.shape or label.dtype != np.uint8:
            raise InvalidInput("lmap.label", f"{label.dtype}{label.shape}",
                               f"must be uint8 of the elevation's shape {elev.shape}")
        res = float(lmap.resolution)
        if not (res > 0 and math.isfinite(res)):
            raise InvalidInput("lmap.resolution", lmap.resolution, "must be > 0")
        origin = (float(lmap.origin[0]), float(lmap.origin[1]))
        self._add(TOPIC_ELEVATION, t, encode_grid(t, elev, "elevation", origin, res))
        self._add(TOPIC_LANDING, t, encode_grid(t, label, "label", origin, res))
        self._add(TOPIC_SITES, t, {"t_ns": t, "sites": [s.to_dict() for s in lmap.sites]})

    def write_event(self, t_ns: int, kind: str, message: str, data: Any = None) -> None:
        """One /events message; `data` is any JSON-ready value (numpy values converted,
        non-finite floats written as null)."""
        t = _check_t("t_ns", t_ns)
        data = _jsonable(data)
        _dumps("data", data)
        self._add(TOPIC_EVENTS, t, {"t_ns": t, "kind": str(kind), "message": str(message),
                                    "data": data})

    # ------------------------------------------------------------------ end
    def flush(self, fsync: bool = False) -> None:
        """Close the chunk in progress and hand the file to the OS (and to the disk when
        `fsync`), so that everything written so far survives a crash."""
        if self._closed:
            return
        self._writer.flush()
        if fsync:
            os.fsync(self._file.fileno())

    def close(self) -> None:
        """Write the last chunk, the indexes and the summary, and close the file.
        Calling it again does nothing."""
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.finish()
        finally:
            self._file.close()


def _check_t(field: str, t_ns: Any) -> int:
    if isinstance(t_ns, (bool, float)) or not isinstance(t_ns, (int, np.integer)) \
            or not 0 <= int(t_ns) < 1 << 64:
        raise InvalidInput(field, t_ns, "must be an integer number of ns in [0, 2**64)")
    return int(t_ns)


def _check_pose(field: str, pose: PoseStamped) -> PoseStamped:
    """`pose` with a float64 matrix, or InvalidInput naming the bad part."""
    t = _check_t(f"{field}.t_ns", pose.t_ns)
    T = np.asarray(pose.T_world_camera, dtype=np.float64)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise InvalidInput(f"{field}.T_world_camera", f"shape {T.shape}",
                           "must be a finite (4, 4) transform")
    return PoseStamped(t, T)


def _check_depth(frame: DepthFrame) -> np.ndarray:
    depth = np.asarray(frame.depth_mm)
    if depth.ndim != 2 or depth.dtype != np.uint16:
        raise InvalidInput("frame.depth_mm", f"{depth.dtype}{depth.shape}",
                           "must be a (H, W) uint16 image")
    width, height = int(frame.intrinsics[0]), int(frame.intrinsics[1])
    if depth.shape != (height, width):
        raise InvalidInput("frame.intrinsics", tuple(frame.intrinsics),
                           f"size (width, height) does not match depth_mm shape {depth.shape}")
    return depth


# --------------------------------------------------------------------------- record scanning
_READERS = {
    Opcode.HEADER: Header.read, Opcode.FOOTER: Footer.read, Opcode.SCHEMA: Schema.read,
    Opcode.CHANNEL: Channel.read, Opcode.CHUNK: Chunk.read,
    Opcode.MESSAGE_INDEX: MessageIndex.read, Opcode.CHUNK_INDEX: ChunkIndex.read,
    Opcode.ATTACHMENT: Attachment.read, Opcode.ATTACHMENT_INDEX: AttachmentIndex.read,
    Opcode.STATISTICS: Statistics.read, Opcode.METADATA: Metadata.read,
    Opcode.METADATA_INDEX: MetadataIndex.read, Opcode.SUMMARY_OFFSET: SummaryOffset.read,
    Opcode.DATA_END: DataEnd.read,
}


def _opcode_name(op: int) -> str:
    try:
        return Opcode(op).name
    except ValueError:
        return f"opcode 0x{op:02x}"


class _RecordScan:
    """Walks the records of an MCAP file in file order with their byte offsets, checking the
    data section CRC; stops cleanly at the first record that is cut off.

    After iteration: `complete` (footer and closing magic read), else `truncated_at` (byte
    offset of the first incomplete record) and `truncated_reason`.
    """

    def __init__(self, path: str | os.PathLike, f: io.BufferedReader, size: int):
        self.path, self._f, self.size = path, f, size
        self.complete = False
        self.truncated_at: int | None = None
        self.truncated_reason = ""
        self.footer: Footer | None = None
        self.footer_offset = 0
        self.chunks = 0

    def __iter__(self) -> Iterator[tuple[int, McapRecord]]:
        f, path = self._f, self.path
        f.seek(0)
        _check_magic(path, f.read(8))
        crc = zlib.crc32(_MAGIC)
        pos = 8
        while True:
            head = f.read(9)
            if len(head) < 9:
                self._cut(pos, "the file ends without a footer" if not head else
                          f"record header at byte {pos} is cut off")
                return
            op, length = _RECORD_HEADER.unpack(head)
            if length > self.size - pos - 9:
                what = (f"{_opcode_name(op)} record at byte {pos} claims {length} bytes, "
                        f"only {self.size - pos - 9} remain")
                if _has_footer(f, self.size):  # the file is whole: the length is corrupt
                    raise LogError(path, f"corrupt record length: {what}")
                self._cut(pos, what)
                return
            body = f.read(length)
            record = self._parse(op, length, body, pos)
            if isinstance(record, DataEnd) and record.data_section_crc not in (0, crc):
                raise LogError(path, f"CRC mismatch in the data section (DataEnd at byte {pos}:"
                               f" expected {record.data_section_crc:#010x}, computed {crc:#010x})")
            crc = zlib.crc32(body, zlib.crc32(head, crc))
            if isinstance(record, Chunk):
                self.chunks += 1
            if record is not None:
                yield pos, record
            if isinstance(record, Footer):
                self.footer, self.footer_offset = record, pos
                tail = f.read(8)
                if tail != _MAGIC:
                    if len(tail) < 8:
                        self._cut(pos + 9 + length, "the closing magic is cut off")
                        return
                    raise LogError(path, f"bad closing magic {tail!r} after the footer")
                self.complete = True
                return
            pos += 9 + length

    def _cut(self, pos: int, reason: str) -> None:
        self.truncated_at, self.truncated_reason = pos, reason

    def _parse(self, op: int, length: int, body: bytes, pos: int) -> McapRecord | None:
        reader = _READERS.get(op)
        if op == Opcode.MESSAGE:
            reader = lambda s: Message.read(s, length)  # noqa: E731
        if reader is None:
            return None  # unknown record types are skipped, as the spec asks
        try:
            return reader(ReadDataStream(io.BytesIO(body)))
        except (McapError, struct.error, UnicodeDecodeError, ValueError) as err:
            raise LogError(self.path, f"corrupt {_opcode_name(op)} record at byte {pos} "
                           f"({type(err).__name__}: {err})") from None


def _check_magic(path, head: bytes) -> None:
    if head != _MAGIC:
        raise LogError(path, f"not an MCAP file (bad magic {head[:8]!r}, "
                       f"expected {_MAGIC!r})")


def _chunk_contents(path, chunk: Chunk, offset: int, validate_crc: bool) -> list[McapRecord]:
    """Records inside a chunk, decompressed and (optionally) CRC-checked."""
    try:
        return breakup_chunk(chunk, validate_crc=validate_crc)
    except CRCValidationError as err:
        raise LogError(path, f"CRC mismatch in chunk at byte {offset} (messages "
                       f"{chunk.message_start_time}..{chunk.message_end_time} ns: expected "
                       f"{err.expected:#010x}, computed {err.actual:#010x})") from None
    except (zstandard.ZstdError, McapError, struct.error, UnicodeDecodeError,
            ValueError) as err:
        raise LogError(path, f"corrupt chunk at byte {offset}, cannot decompress or parse "
                       f"({type(err).__name__}: {err})") from None


def _open(path: str | os.PathLike) -> tuple[io.BufferedReader, int]:
    try:
        f = open(path, "rb")
    except OSError as err:
        raise LogError(path, f"cannot open ({err.strerror})") from None
    size = os.fstat(f.fileno()).st_size
    head = f.read(8)
    if len(head) < 8 or head != _MAGIC:
        f.close()
        _check_magic(path, head)
    return f, size


def _has_footer(f: io.BufferedReader, size: int) -> bool:
    if size < 8 + _FOOTER_RECORD_SIZE + 8:
        return False
    f.seek(size - 8 - _FOOTER_RECORD_SIZE)
    tail = f.read(_FOOTER_RECORD_SIZE + 8)
    return tail[0] == Opcode.FOOTER and tail[-8:] == _MAGIC


def _truncated_error(path, detail: str = "") -> LogError:
    return LogError(path, "truncated: no footer (the writer did not close it"
                    + (f"; {detail}" if detail else "")
                    + "); read it with allow_truncated=True to recover its complete chunks")


class _Source:
    """Messages of a log: through the chunk index when the file is complete (seek by time),
    else (allow_truncated) by walking the records up to the first incomplete one."""

    def __init__(self, path: str | os.PathLike, allow_truncated: bool):
        self.path = path
        f, size = _open(path)
        with f:
            self.indexed = _has_footer(f, size)
        if not self.indexed and not allow_truncated:
            raise _truncated_error(path)

    def messages(self, topics: Iterable[str], start_ns: int | None = None,
                 reverse: bool = False) -> Iterator[tuple[str, Message]]:
        """(topic, message) in log time order (file order for a truncated file)."""
        topics = list(topics)
        if self.indexed:
            yield from self._indexed(topics, start_ns, reverse)
        elif reverse:
            yield from reversed(list(self._walk(topics, start_ns)))
        else:
            yield from self._walk(topics, start_ns)

    def _indexed(self, topics, start_ns, reverse):
        with open(self.path, "rb") as f:
            try:
                reader = SeekingReader(f, validate_crcs=True)
                for _, channel, msg in reader.iter_messages(topics=topics, starting_at=start_ns,
                                                            reverse=reverse):
                    yield channel.topic, msg
            except CRCValidationError as err:
                raise LogError(self.path, f"CRC mismatch in a chunk ({err})") from None
            except (McapError, zstandard.ZstdError, struct.error, KeyError,
                    UnicodeDecodeError) as err:
                raise LogError(self.path, f"corrupt file ({type(err).__name__}: {err})") from None

    def _walk(self, topics, start_ns):
        wanted = set(topics)
        channels: dict[int, str] = {}
        f, size = _open(self.path)
        with f:
            scan = _RecordScan(self.path, f, size)
            for offset, record in scan:
                # every chunk is opened, even before start_ns: it may define channels
                inner = _chunk_contents(self.path, record, offset, validate_crc=True) \
                    if isinstance(record, Chunk) else [record]
                for r in inner:
                    if isinstance(r, Channel):
                        channels[r.id] = r.topic
                    elif isinstance(r, Message):
                        topic = channels.get(r.channel_id)
                        if topic in wanted and (start_ns is None or r.log_time >= start_ns):
                            yield topic, r
            if not scan.complete:
                log.info("log %s: truncated at byte %s (%s); read %d complete chunks",
                         self.path, scan.truncated_at, scan.truncated_reason, scan.chunks)


def _json(path, topic: str, msg: Message) -> dict:
    try:
        return json.loads(msg.data)
    except ValueError as err:
        raise LogError(path, f"{topic} message at {msg.log_time} ns is not JSON ({err})") from None


def _group_by_time(messages: Iterable[tuple[str, Message]]) -> Iterator[tuple[int, dict]]:
    """Runs of consecutive messages with the same log time, as (t_ns, {topic: message});
    a topic seen twice in a run keeps its first message (reading in reverse: the last
    one written)."""
    t, group = None, {}
    for topic, msg in messages:
        if msg.log_time != t and group:
            yield t, group
            group = {}
        t = msg.log_time
        group.setdefault(topic, msg)
    if group:
        yield t, group


# --------------------------------------------------------------------------- readers
def _metadata(path: str | os.PathLike, name: str) -> dict[str, str] | None:
    """The first metadata record called `name`, via the index when the file is complete,
    else by walking the records (a crashed run keeps its metadata: it is written first)."""
    f, size = _open(path)
    with f:
        if _has_footer(f, size):
            try:
                f.seek(0)
                reader = SeekingReader(f)
                summary = reader.get_summary()
                if summary is not None and summary.metadata_indexes:
                    for md in reader.iter_metadata():
                        if md.name == name:
                            return md.metadata
                    return None
            except (McapError, struct.error, UnicodeDecodeError) as err:
                raise LogError(path, f"corrupt summary ({type(err).__name__}: {err})") from None
        for _, record in _RecordScan(path, f, size):
            if isinstance(record, Metadata) and record.name == name:
                return record.metadata
    return None


def read_mission(path: str | os.PathLike) -> str:
    """The mission JSON stored in the log (`Mission.model_validate_json` reads it back).
    Works on truncated logs too."""
    md = _metadata(path, METADATA_MISSION)
    if md is None or METADATA_KEY not in md:
        raise LogError(path, f"missing mission metadata (record {METADATA_MISSION!r}, "
                       f"key {METADATA_KEY!r})")
    return md[METADATA_KEY]


def read_run_info(path: str | os.PathLike) -> dict:
    """The run info dict stored by LogWriter ({} when the log has none)."""
    md = _metadata(path, METADATA_RUN)
    if md is None or METADATA_KEY not in md:
        return {}
    try:
        return json.loads(md[METADATA_KEY])
    except ValueError as err:
        raise LogError(path, f"run metadata is not JSON ({err})") from None


def iter_frames(path: str | os.PathLike, start_ns: int | None = None,
                allow_truncated: bool = False) -> Iterator[DepthFrame]:
    """The logged DepthFrames in log time order, from `start_ns` on (seeks through the chunk
    index; a truncated log is walked from its start). Depth and poses are bit-exact."""
    src = _Source(path, allow_truncated)
    cal_times: list[int] = []
    cals: list[tuple] = []
    frame_topics = [TOPIC_DEPTH, TOPIC_POSE_ESTIMATE, TOPIC_POSE_TRUTH]
    if src.indexed:
        for _, msg in src.messages([TOPIC_CALIBRATION]):
            cal_times.append(msg.log_time)
            cals.append(decode_calibration(_json(path, TOPIC_CALIBRATION, msg)))
        stream = src.messages(frame_topics, start_ns)
    else:
        stream = src.messages([TOPIC_CALIBRATION, *frame_topics])
    for t, group in _group_by_time(stream):
        if TOPIC_CALIBRATION in group:
            cal_times.append(t)
            cals.append(decode_calibration(_json(path, TOPIC_CALIBRATION,
                                                 group[TOPIC_CALIBRATION])))
        if start_ns is not None and t < start_ns:
            continue
        if TOPIC_DEPTH not in group or TOPIC_POSE_ESTIMATE not in group:
            log.warning("log %s: incomplete frame at %d ns skipped (has %s)", path, t,
                        sorted(group))
            continue
        yield _frame(path, t, group, cal_times, cals)


def _frame(path, t: int, group: dict, cal_times: list[int], cals: list[tuple]) -> DepthFrame:
    i = bisect.bisect_right(cal_times, t) - 1
    if i < 0:
        raise LogError(path, f"frame at {t} ns has no {TOPIC_CALIBRATION} at or before it")
    try:
        depth = decode_raw_depth(_json(path, TOPIC_DEPTH, group[TOPIC_DEPTH]))
        est = _json(path, TOPIC_POSE_ESTIMATE, group[TOPIC_POSE_ESTIMATE])
        pose = PoseStamped(_t_of(est["timestamp"]), decode_pose(est))
        truth = None
        if TOPIC_POSE_TRUTH in group:
            tr = _json(path, TOPIC_POSE_TRUTH, group[TOPIC_POSE_TRUTH])
            truth = PoseStamped(_t_of(tr["timestamp"]), decode_pose(tr))
    except (KeyError, TypeError, ValueError) as err:
        raise LogError(path, f"malformed frame at {t} ns ({type(err).__name__}: {err})") from None
    return DepthFrame(t_ns=t, pose=pose, depth_mm=depth, intrinsics=cals[i][0], truth=truth,
                      baseline_m=cals[i][1])


def iter_events(path: str | os.PathLike, allow_truncated: bool = False) -> Iterator[LoggedEvent]:
    """The /events messages in log time order."""
    for topic, msg in _Source(path, allow_truncated).messages([TOPIC_EVENTS]):
        d = _json(path, topic, msg)
        yield LoggedEvent(msg.log_time, d.get("kind", ""), d.get("message", ""), d.get("data"))


def read_landing(path: str | os.PathLike, allow_truncated: bool = False) -> LoggedLanding | None:
    """The last landing products in the log (elevation and label grids and sites written
    together by `LogWriter.write_landing`), or None when there are none."""
    src = _Source(path, allow_truncated)
    stream = src.messages([TOPIC_ELEVATION, TOPIC_LANDING, TOPIC_SITES], reverse=True)
    for t, group in _group_by_time(stream):
        if TOPIC_ELEVATION not in group or TOPIC_LANDING not in group:
            continue
        try:
            elev, origin, res = decode_grid(_json(path, TOPIC_ELEVATION, group[TOPIC_ELEVATION]))
            label, _, _ = decode_grid(_json(path, TOPIC_LANDING, group[TOPIC_LANDING]))
            sites = []
            if TOPIC_SITES in group:
                sites = [LandingSite.from_dict(s)
                         for s in _json(path, TOPIC_SITES, group[TOPIC_SITES])["sites"]]
        except (KeyError, TypeError, ValueError, IndexError) as err:
            raise LogError(path, f"malformed landing grids at {t} ns "
                           f"({type(err).__name__}: {err})") from None
        return LoggedLanding(t, elev.astype(np.float32), label.astype(np.uint8), origin, res,
                             sites)
    return None


def validate_log(path: str | os.PathLike, require_mission: bool = True,
                 allow_truncated: bool = False) -> dict:
    """Read every record, checking chunk CRCs (mcap's `breakup_chunk(validate_crc=True)`),
    the data section CRC, the summary CRC and the summary statistics.

    Returns {"channels": {topic: message_count}, "messages": total, "start_ns", "end_ns"
    (None without messages), "mission": bool, "chunks": n, "truncated": bool,
    "truncated_at": byte offset of the first missing or incomplete record (None when whole)}.
    Raises LogError naming the problem: not an MCAP file, truncated (unless
    `allow_truncated`), CRC mismatch, corrupt record, missing mission metadata (when
    `require_mission`).
    """
    channels: dict[int, str] = {}
    schemas: set[int] = set()
    counts: dict[int, int] = {}
    metadata: set[str] = set()
    stats: Statistics | None = None
    start = end = None
    f, size = _open(path)
    with f:
        scan = _RecordScan(path, f, size)
        for offset, record in scan:
            inner = _chunk_contents(path, record, offset, True) \
                if isinstance(record, Chunk) else [record]
            for r in inner:
                if isinstance(r, Schema):
                    schemas.add(r.id)
                elif isinstance(r, Channel):
                    if r.schema_id and r.schema_id not in schemas:
                        raise LogError(path, f"channel {r.topic!r} uses unknown schema "
                                       f"{r.schema_id}")
                    channels[r.id] = r.topic
                elif isinstance(r, Message):
                    if r.channel_id not in channels:
                        raise LogError(path, f"message at {r.log_time} ns on unknown channel "
                                       f"{r.channel_id} (record near byte {offset})")
                    counts[r.channel_id] = counts.get(r.channel_id, 0) + 1
                    start = r.log_time if start is None else min(start, r.log_time)
                    end = r.log_time if end is None else max(end, r.log_time)
                elif isinstance(r, Metadata):
                    metadata.add(r.name)
                elif isinstance(r, Statistics):
                    stats = r
        if not scan.complete:
            if not allow_truncated:
                raise _truncated_error(path, f"cut at byte {scan.truncated_at}: "
                                       f"{scan.truncated_reason}; {scan.chunks} complete chunks")
        else:
            _check_summary_crc(path, f, scan)
    total = sum(counts.values())
    if stats is not None and scan.complete:
        if stats.message_count != total or any(
                stats.channel_message_counts.get(cid, 0) != n for cid, n in counts.items()):
            raise LogError(path, f"summary statistics count {stats.message_count} messages, "
                           f"the data section holds {total}")
    has_mission = METADATA_MISSION in metadata
    if require_mission and not has_mission:
        raise LogError(path, f"missing mission metadata (record {METADATA_MISSION!r})")
    return {"channels": {topic: counts.get(cid, 0) for cid, topic in channels.items()},
            "messages": total, "start_ns": start, "end_ns": end, "mission": has_mission,
            "chunks": scan.chunks, "truncated": not scan.complete,
            "truncated_at": scan.truncated_at}


def _check_summary_crc(path, f: io.BufferedReader, scan: _RecordScan) -> None:
    footer = scan.footer
    if footer is None or footer.summary_crc == 0:
        return
    begin = footer.summary_start or scan.footer_offset
    f.seek(begin)
    data = f.read(scan.footer_offset + 9 + 16 - begin)
    crc = zlib.crc32(data)
    if crc != footer.summary_crc:
        raise LogError(path, f"CRC mismatch in the summary section (expected "
                       f"{footer.summary_crc:#010x}, computed {crc:#010x})")


def frame_count(path: str | os.PathLike, allow_truncated: bool = False) -> int:
    """Number of /camera/depth messages: from the summary statistics when present, else
    by reading the depth messages."""
    f, size = _open(path)
    with f:
        if _has_footer(f, size):
            try:
                f.seek(0)
                summary = SeekingReader(f).get_summary()
            except (McapError, struct.error, UnicodeDecodeError) as err:
                raise LogError(path, f"corrupt summary ({type(err).__name__}: {err})") from None
            if summary is not None and summary.statistics is not None:
                ids = [c.id for c in summary.channels.values() if c.topic == TOPIC_DEPTH]
                return sum(summary.statistics.channel_message_counts.get(i, 0) for i in ids)
    return sum(1 for _ in _Source(path, allow_truncated).messages([TOPIC_DEPTH]))
