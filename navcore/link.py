"""Vehicle link codec: depth frames as one binary message.

Message = 4-byte big-endian header length, JSON header, zlib-compressed payload. Header:
{"type": "depth", "v": 1, "t_ns", "T_world_camera": 16 floats row-major, "truth": 16 floats
or null, "intrinsics": [width, height, f, cx, cy], "rows", "cols", "dtype": "uint16"};
payload: depth [mm] little-endian uint16, row-major.
"""

from __future__ import annotations

import json
import struct
import zlib

import numpy as np

from navcore.types import DepthFrame, PoseStamped


def pack(header: dict, payload: bytes) -> bytes:
    head = json.dumps(header, separators=(",", ":")).encode()
    return struct.pack(">I", len(head)) + head + zlib.compress(payload, 1)


def unpack(message: bytes) -> tuple[dict, bytes]:
    """Header and decompressed payload; ValueError on a malformed message."""
    try:
        (n,) = struct.unpack(">I", message[:4])
        header = json.loads(message[4:4 + n])
        return header, zlib.decompress(message[4 + n:])
    except (struct.error, json.JSONDecodeError, zlib.error, UnicodeDecodeError) as err:
        raise ValueError(f"malformed link message: {err}") from None


def encode_depth_frame(frame: DepthFrame) -> bytes:
    rows, cols = frame.depth_mm.shape
    header = {"type": "depth", "v": 1, "t_ns": int(frame.t_ns),
              "T_world_camera": frame.pose.T_world_camera.reshape(-1).tolist(),
              "truth": frame.truth.T_world_camera.reshape(-1).tolist() if frame.truth else None,
              "intrinsics": list(frame.intrinsics), "baseline_m": frame.baseline_m,
              "rows": rows, "cols": cols, "dtype": "uint16"}
    return pack(header, frame.depth_mm.astype("<u2").tobytes())


def _pose(t_ns: int, values) -> PoseStamped:
    T = np.asarray(values, dtype=np.float64)
    if T.shape != (16,) or not np.isfinite(T).all():
        raise ValueError(f"T_world_camera: expected 16 finite numbers (got {values!r})")
    return PoseStamped(t_ns, T.reshape(4, 4))


def decode_depth_frame(message: bytes) -> DepthFrame:
    """The frame of a link message; ValueError naming the bad field otherwise."""
    header, payload = unpack(message)
    if header.get("type") != "depth" or header.get("v") != 1:
        raise ValueError(f"type/v: expected 'depth' v1 (got {header.get('type')!r} v{header.get('v')!r})")
    rows, cols = int(header["rows"]), int(header["cols"])
    if len(payload) != rows * cols * 2:
        raise ValueError(f"payload: expected {rows * cols * 2} bytes for {rows}x{cols} uint16 (got {len(payload)})")
    intr = header.get("intrinsics")
    if not (isinstance(intr, list) and len(intr) == 5):
        raise ValueError(f"intrinsics: expected [width, height, f, cx, cy] (got {intr!r})")
    t_ns = int(header["t_ns"])
    truth = _pose(t_ns, header["truth"]) if header.get("truth") else None
    depth = np.frombuffer(payload, dtype="<u2").reshape(rows, cols).astype(np.uint16)
    baseline = header.get("baseline_m")
    if baseline is not None and not (isinstance(baseline, (int, float)) and baseline > 0):
        raise ValueError(f"baseline_m: expected a positive number or null (got {baseline!r})")
    return DepthFrame(t_ns, _pose(t_ns, header["T_world_camera"]), depth,
                      (int(intr[0]), int(intr[1]), float(intr[2]), float(intr[3]), float(intr[4])),
                      truth, None if baseline is None else float(baseline))
