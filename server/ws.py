"""WebSockets: /runs/{id}/stream (server -> console) and /runs/{id}/ingest (vehicle -> server).

Binary frames are `pack(header, payload)`: 4-byte big-endian header length, JSON header,
zlib-compressed payload.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import queue
import time

import numpy as np
from fastapi import APIRouter, WebSocket, WebSocketDisconnect

from navcore.geometry import Intrinsics
from server.deps import token_ok
from server.hub import Subscriber
from navcore.link import decode_depth_frame, pack
from server.runs import NotFound, Run

router = APIRouter(tags=["websocket"])

ELEV_SCALE = 0.005  # [m] per int16 step: ±163 m around the offset
_STATE_ORDER = ("status", "pose", "landing", "sites")


# --------------------------------------------------------------------------- composition
def window(run: Run) -> dict:
    m = run.pipeline.map
    return {"start_col": int(m.start[0]), "start_row": int(m.start[1]), "size": m.cfg.size,
            "resolution": m.resolution, "origin": list(m.origin())}


def _cached(run: Run, key: tuple, build):
    """Messages are built once per (kind, map state, region) and shared by every client."""
    cache = run.__dict__.setdefault("_msg_cache", {})
    if key not in cache:
        cache[key] = build()
        while len(cache) > 32:
            cache.pop(next(iter(cache)))
    return cache[key]


def _elevation(run: Run) -> np.ndarray:
    """The window's finest elevation, computed once per fused frame."""
    key = ("elevation", run.frame_index, id(run.pipeline))
    return _cached(run, key, lambda: run.pipeline.map.view().elevation)


def map_message(run: Run, box: tuple[int, int, int, int] | None, t_pub_ns: int) -> bytes | None:
    """Elevation of the global finest region `box` (rows r0:r1, cols c0:c1) clipped to the
    window, as int16; the whole window when box is None."""
    key = ("map", t_pub_ns, box)  # one publication = one map state: a cache hit needs no lock
    return _cached(run, key, lambda: _map_message(run, box, t_pub_ns))


def _map_message(run: Run, box, t_pub_ns: int) -> bytes | None:
    with run.lock:
        win = window(run)
        n = run.pipeline.map.cfg.size
        r0, r1, c0, c1 = box or (win["start_row"], win["start_row"] + n,
                                 win["start_col"], win["start_col"] + n)
        r0, r1 = max(r0, win["start_row"]), min(r1, win["start_row"] + n)
        c0, c1 = max(c0, win["start_col"]), min(c1, win["start_col"] + n)
        if r0 >= r1 or c0 >= c1:
            return None
        elev = _elevation(run)[r0 - win["start_row"]:r1 - win["start_row"],
                               c0 - win["start_col"]:c1 - win["start_col"]].copy()
    finite = np.isfinite(elev)
    offset = float(np.round(np.median(elev[finite]), 2)) if finite.any() else 0.0
    q = np.clip(np.round((np.nan_to_num(elev, nan=offset) - offset) / ELEV_SCALE), -32767, 32767)
    q = np.where(finite, q, -32768).astype("<i2")
    header = {"type": "map", "v": 1, "layer": "elevation", "window": win, "row0": r0, "col0": c0,
              "rows": r1 - r0, "cols": c1 - c0, "dtype": "int16", "scale": ELEV_SCALE,
              "offset": offset, "t_pub_ns": t_pub_ns}
    return pack(header, q.tobytes())


def landing_message(run: Run, t_pub_ns: int) -> bytes | None:
    lmap = run.pipeline.landing
    key = ("landing", id(lmap), t_pub_ns)
    return _cached(run, key, lambda: _landing_message(run, t_pub_ns))


def _landing_message(run: Run, t_pub_ns: int) -> bytes | None:
    with run.lock:
        lmap = run.pipeline.landing
        if lmap is None:
            return None
        n = lmap.label.shape[0]
        # the detection's own window: the map may have moved since it ran
        win = {"start_col": int(round(lmap.origin[0] / lmap.resolution - 0.5)),
               "start_row": int(round(lmap.origin[1] / lmap.resolution - 0.5)), "size": n,
               "resolution": lmap.resolution, "origin": list(lmap.origin)}
        label = np.ascontiguousarray(lmap.label)
    header = {"type": "landing", "v": 1, "window": win, "rows": label.shape[0],
              "cols": label.shape[1], "dtype": "uint8", "t_ns": lmap.t_ns, "t_pub_ns": t_pub_ns}
    return pack(header, label.tobytes())


def sites_message(run: Run) -> dict:
    with run.lock:
        lmap = run.pipeline.landing
        current = [s.to_dict() for s in lmap.sites] if lmap else []
        remembered = run.pipeline.memory.to_list()
    return {"type": "sites", "v": 1, "t_ns": lmap.t_ns if lmap else 0, "current": current,
            "remembered": remembered}


def footprint(run: Run) -> list[tuple[float, float]]:
    """Ground corners of the camera image at the vehicle's height above its last points."""
    pose = run.pose
    if pose is None:
        return []
    intr = Intrinsics.from_config(run.mission.camera)
    u = (np.array([0, intr.width - 1, intr.width - 1, 0]) - intr.cx) / intr.f
    v = (np.array([0, 0, intr.height - 1, intr.height - 1]) - intr.cy) / intr.f
    rays = np.stack([u, v, np.ones(4)], axis=1)  # image corners, camera frame, z = 1
    height = run.health.get("agl_m") or 5.0  # height above the last frame's ground [m]
    corners = pose.position + height * rays @ pose.T_world_camera[:3, :3].T
    return [(float(x), float(y)) for x, y, _ in corners]


def pose_message(run: Run, t_pub_ns: int) -> dict | None:
    pub = run.public()
    if pub["pose"] is None:
        return None
    return {"type": "pose", "v": 1, "pose": pub["pose"], "footprint": footprint(run),
            "t_pub_ns": t_pub_ns}


def snapshot(run: Run) -> dict:
    with run.lock:
        return {"type": "snapshot", "v": 1, "run": run.public(), "window": window(run),
                "circles": [c.public() for c in run.circles.values()],
                "trajectory": list(run.trajectory[-5000:]), "events": list(run.events[-500:])}


# --------------------------------------------------------------------------- stream
async def _send_kind(ws: WebSocket, run: Run, kind: str, t_pub: int) -> None:
    if kind == "status":
        await ws.send_json({"type": "status", "v": 1, "run": run.public()})
    elif kind == "pose":
        msg = pose_message(run, t_pub)
        if msg:
            await ws.send_json(msg)
    elif kind == "landing":
        data = await asyncio.to_thread(landing_message, run, t_pub)
        if data:
            await ws.send_bytes(data)
    elif kind == "sites":
        await ws.send_json(await asyncio.to_thread(sites_message, run))
    elif kind.startswith("circle:"):
        circle = run.circles.get(kind.split(":", 1)[1])
        if circle is not None:
            await ws.send_json({"type": "circle", "v": 1, "circle": circle.public(), "deleted": False})


async def _pump(ws: WebSocket, run: Run, sub: Subscriber) -> None:
    await ws.send_json(await asyncio.to_thread(snapshot, run))
    for data in (await asyncio.to_thread(map_message, run, None, time.time_ns()),
                 await asyncio.to_thread(landing_message, run, time.time_ns())):
        if data:
            await ws.send_bytes(data)
    await ws.send_json(await asyncio.to_thread(sites_message, run))
    while True:
        batch = await sub.take()
        if sub.overflowed:
            await ws.close(code=4408, reason="client too slow: event queue overflowed")
            return
        for ev in batch.events:
            await ws.send_json(ev)
        kinds = sorted(batch.kinds, key=lambda k: _STATE_ORDER.index(k) if k in _STATE_ORDER else 9)
        for kind in kinds:
            await _send_kind(ws, run, kind, batch.t_pub_ns.get(kind, 0))
        if batch.map_box is not None:
            data = await asyncio.to_thread(map_message, run, batch.map_box, batch.t_pub_ns["map"])
            if data:
                await ws.send_bytes(data)


async def _drain(ws: WebSocket) -> None:
    """Read (and ignore) client messages until it disconnects."""
    while True:
        msg = await ws.receive()
        if msg["type"] == "websocket.disconnect":
            return


async def _authorised_run(ws: WebSocket, run_id: str, token: str) -> Run | None:
    """The run, or None after closing with 4401 (token) / 4404 (unknown run); the socket is
    accepted first so that browsers see the close code and reason."""
    if not token_ok(ws.app.state.settings, token):
        await ws.accept()
        await ws.close(code=4401, reason="missing or wrong token (?token=...)")
        return None
    try:
        return ws.app.state.runs.get(run_id)
    except NotFound as err:
        await ws.accept()
        await ws.close(code=4404, reason=str(err))
        return None


@router.websocket("/runs/{run_id}/stream")
async def stream(ws: WebSocket, run_id: str, token: str = "") -> None:
    """Snapshot on connect, then status, pose, map regions, landing map, sites, circles and
    events as they change (see docs/API.md)."""
    run = await _authorised_run(ws, run_id, token)
    if run is None:
        return
    await ws.accept()
    sub = Subscriber(asyncio.get_running_loop(), ws.app.state.settings.client_queue_events)
    run.hub.add(sub)
    pump = asyncio.create_task(_pump(ws, run, sub))
    drain = asyncio.create_task(_drain(ws))
    try:
        await asyncio.wait({pump, drain}, return_when=asyncio.FIRST_COMPLETED)
    finally:
        run.hub.remove(sub)
        for task in (pump, drain):
            task.cancel()
        for task in (pump, drain):
            with contextlib.suppress(asyncio.CancelledError, WebSocketDisconnect, RuntimeError):
                await task
        if pump.done() and not pump.cancelled() and pump.exception():
            exc = pump.exception()
            if not isinstance(exc, (WebSocketDisconnect, RuntimeError)):
                raise exc


# --------------------------------------------------------------------------- ingest
@router.websocket("/runs/{run_id}/ingest")
async def ingest(ws: WebSocket, run_id: str, token: str = "") -> None:
    """Vehicle link of a live run: binary depth frames (see docs/API.md); a text message
    {"type": "end"} ends the run. Frames that find the pipeline busy are dropped and counted."""
    run = await _authorised_run(ws, run_id, token)
    if run is None:
        return
    if run.source != "live":
        await ws.accept()
        await ws.close(code=4409, reason=f"run {run.id} is a {run.source} run, not live")
        return
    await ws.accept()
    try:
        while True:
            msg = await ws.receive()
            if msg["type"] == "websocket.disconnect":
                break
            if msg.get("text"):
                if json.loads(msg["text"]).get("type") == "end":
                    break
                continue
            try:
                frame = decode_depth_frame(msg["bytes"])
            except ValueError as err:
                await ws.send_json({"type": "error", "v": 1, "message": str(err)})
                continue
            try:
                run.ingest.put_nowait(frame)
            except queue.Full:
                run.health["frames_dropped"] += 1
                run.health["state"] = "behind"
    finally:
        with contextlib.suppress(Exception):
            run.ingest.put(None, timeout=5)
