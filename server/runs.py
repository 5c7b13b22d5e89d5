"""Run manager: each run's pipeline works in a background thread, paced at real time x speed.

A run reads depth frames from its source (the simulator, a recorded log, or the live ingest
queue), feeds the navcore pipeline, records everything to logs/<run>.mcap and tells its hub
what changed. HTTP handlers read state under the run's lock and never wait for a frame.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from navcore import logio
from navcore.closed_loop import ClosedLoop
from navcore.config import Mission
from navcore.errors import InvalidInput
from navcore.depth import range_image
from navcore.pipeline import Pipeline
from navcore.query import QueryResult, query, validate_circle
from navcore.sim.source import SimulatedFlight
from navcore.types import DepthFrame
from server.hub import Hub
from server.settings import Settings

log = logging.getLogger("server.runs")

ACTIVE = ("starting", "running", "paused")
MAX_CLOSED_LOOP_S = 900.0  # a closed-loop landing run gives up after this flight time [s]


class NotFound(LookupError):
    """An id or name that does not exist; the message names it."""


class Conflict(RuntimeError):
    """A request that the current state does not allow; the message says why."""


def _yaw_deg(T: np.ndarray) -> float:
    return float(np.degrees(np.arctan2(T[1, 0], T[0, 0])))


class Circle:
    """A persistent landing circle and its latest result."""

    def __init__(self, cid: str, x: float, y: float, radius: float, emergency: bool, label: str):
        self.id, self.x, self.y, self.radius = cid, x, y, radius
        self.emergency, self.label = emergency, label
        self.result: QueryResult | None = None

    def public(self) -> dict:
        return {"id": self.id, "x": self.x, "y": self.y, "radius": self.radius,
                "emergency": self.emergency, "label": self.label,
                "result": self.result.to_dict() if self.result else None}


class Run:
    """One flight being processed; see the module docstring."""

    def __init__(self, run_id: str, mission_name: str, mission: Mission, source: str,
                 settings: Settings, log_in: Path | None = None, speed: float = 1.0):
        self.id = run_id
        self.mission_name = mission_name
        self.mission = mission
        self.source = source
        self.settings = settings
        self.log_in = log_in
        self.speed = speed
        self.lock = threading.RLock()
        self.hub = Hub()
        self.pipeline = Pipeline(mission)
        self.state = "starting"
        self.error: str | None = None
        self.t0_ns: int | None = None
        self.t_ns = 0
        self.frame_index = 0
        self.frames_total: int | None = None
        self.duration_ns: int | None = None
        self.pose = None
        self.trajectory: list[tuple[float, float, float]] = []
        self.events: list[dict] = []
        self.circles: dict[str, Circle] = {}
        self.health = {"state": "nominal", "lag_ms": 0.0, "frames_dropped": 0,
                       "map_ms": 0.0, "detect_ms": 0.0}
        self.log_path = settings.logs_dir / f"{run_id}.mcap"
        self.ingest: queue.Queue[DepthFrame | None] = queue.Queue(maxsize=4)
        self._controls: queue.Queue[tuple[str, float | None]] = queue.Queue()
        self._recorder: logio.LogWriter | None = None
        self._recorded_until = -1
        self._last_map_pub = 0.0
        self._pending_box: tuple[int, int, int, int] | None = None
        self._detect_wall = 0.0
        self._flight: SimulatedFlight | None = None
        self._world = None
        self._stopped = False
        self.loop: ClosedLoop | None = None
        self._behaviour_seen = 0
        self._thread = threading.Thread(target=self._work, name=f"run-{run_id}", daemon=True)

    # ----------------------------------------------------------------- lifecycle
    def start(self) -> None:
        """Prepare the source (may raise: nothing is left behind), open the log, start."""
        if self.source == "sim" and self.mission.landing is not None:
            # closed loop: the vehicle obeys the landing behaviour, which sees this run's map
            self.loop = ClosedLoop(self.mission, pipeline=self.pipeline, lock=self.lock)
        elif self.source == "sim":
            self._flight = SimulatedFlight(self.mission)
            poses = self._flight.poses
            self.frames_total = len(poses)
            self.duration_ns = poses[-1].t_ns - poses[0].t_ns
        elif self.source == "log":
            info = logio.validate_log(self.log_in, allow_truncated=True)
            self.frames_total = info["channels"].get(logio.TOPIC_DEPTH, 0)
            if info["start_ns"] is not None and info["end_ns"] is not None:
                self.duration_ns = info["end_ns"] - info["start_ns"]
        self.settings.logs_dir.mkdir(parents=True, exist_ok=True)
        info = {"id": self.id, "mission": self.mission_name, "source": self.source,
                "log": self.log_in.name if self.log_in else None}
        self._recorder = logio.LogWriter(self.log_path, self.mission.model_dump_json(), info)
        self._thread.start()

    def control(self, action: str, value: float | None = None) -> None:
        """Queue a control for the worker (pause, resume, stop, seek [s], speed)."""
        if self.state not in ACTIVE:
            raise Conflict(f"run {self.id} is {self.state}; '{action}' needs an active run")
        if action == "seek" and self.source == "live":
            raise Conflict("seek is not available for live runs")
        if action == "seek" and self.loop is not None:
            raise Conflict("seek is not available for closed-loop landing runs (the operator's"
                           " commands cannot be replayed)")
        if action == "speed":
            self.speed = float(value)
        self._controls.put((action, value))

    def join(self, timeout: float | None = None) -> None:
        if self._thread.ident is not None:
            self._thread.join(timeout)

    # ----------------------------------------------------------------- worker
    def _frames(self, start_ns: int | None) -> Iterator[DepthFrame]:
        if self.loop is not None:
            for frame in self.loop.frames(MAX_CLOSED_LOOP_S):
                self._publish_behaviour()
                yield frame
            self._publish_behaviour()
        elif self.source == "sim":
            flight, self._flight = self._flight, None
            if flight is None:  # replaying again after a seek: same world, same noise seed
                flight = SimulatedFlight(self.mission, world=self._world)
            self._world = flight.world
            yield from flight.depth_frames()
        elif self.source == "log":
            yield from logio.iter_frames(self.log_in, allow_truncated=True)
        else:
            while True:
                frame = self.ingest.get()
                if frame is None:
                    return
                yield frame

    def _work(self) -> None:
        ending, message = "finished", ""
        try:
            self._set_state("running")
            self.event("run_started", f"{self.source} run of {self.mission_name} started")
            seek_to: int | None = None
            while True:
                seek_to = self._play(seek_to)
                if seek_to is None:
                    break
            if self._stopped:
                ending, message = "stopped", "stopped by the operator"
            else:
                message = f"run finished after {self.frame_index} frames"
        except Exception as err:  # noqa: BLE001 - a failed run must report, not vanish
            log.exception("run %s failed", self.id)
            self.error = f"{type(err).__name__}: {err}"
            ending, message = "failed", self.error
        finally:
            self._finish(ending, message)

    def _finish(self, ending: str, message: str) -> None:
        """Final detection, then the log is completed and closed, and only then the
        terminal state is announced (a client that sees it can download a whole log)."""
        kind = {"finished": "run_finished", "stopped": "run_stopped", "failed": "run_failed"}[ending]
        t_abs = (self.t0_ns or 0) + self.t_ns
        try:
            with self.lock:
                if self.frame_index:
                    self.pipeline.detect()
                    self._evaluate_circles()
                lmap = self.pipeline.landing
            if self._recorder is not None:
                if lmap is not None:
                    self._recorder.write_landing(t_abs, lmap)
                self._recorder.write_event(t_abs, kind, message)
        except Exception:  # noqa: BLE001 - the log must still be closed
            log.exception("run %s: final detection or log write failed", self.id)
        finally:
            if self._recorder is not None:
                self._recorder.close()
            ev = {"type": "event", "v": 1, "t_ns": self.t_ns, "kind": kind, "message": message,
                  "data": {}}
            with self.lock:
                self.events.append(ev)
            self.state = ending
            now = time.time_ns()
            for mark in ("status", "landing", "sites", *(f"circle:{c}" for c in self.circles)):
                self.hub.mark(mark, now)
            self.hub.event(ev)

    def _play(self, seek_to: int | None) -> int | None:
        """Process frames from the start (fast-forwarding to `seek_to` [ns since the first
        frame]); returns a new seek target, or None when done or stopped."""
        if seek_to is not None:
            with self.lock:
                self.pipeline = Pipeline(self.mission)
                self.frame_index, self.trajectory = 0, []
        anchor_wall, anchor_t = time.monotonic(), None
        for frame in self._frames(None):
            if self.t0_ns is None:
                self.t0_ns = frame.t_ns
            t_rel = frame.t_ns - self.t0_ns
            fast = seek_to is not None and t_rel < seek_to
            if not fast:
                if anchor_t is None:
                    anchor_wall, anchor_t = time.monotonic(), t_rel
                    if seek_to is not None:
                        self.event("seeked", f"replay at {t_rel / 1e9:.1f} s", {"t_s": t_rel / 1e9})
                        self._publish_window()
                action = self._wait_until(anchor_wall + (t_rel - anchor_t) / 1e9 / self.speed)
                if action == "stop":
                    return None
                if isinstance(action, tuple):          # ("seek", t) or ("reanchor", None)
                    if action[0] == "seek":
                        return int(action[1] * 1e9)
                    anchor_wall, anchor_t = time.monotonic(), t_rel
                behind = time.monotonic() - anchor_wall - (t_rel - anchor_t) / 1e9 / self.speed
                self.health["lag_ms"] = round(max(behind, 0.0) * 1e3, 1)
                self.health["state"] = "behind" if behind > 1.0 else "nominal"
            self._process(frame, t_rel, publish=not fast)
        return None

    def _wait_until(self, wall: float):
        """Sleep until `wall` while obeying controls; returns 'stop', ('seek', t),
        ('reanchor', None) after a pause or speed change, or None."""
        result = None
        while True:
            try:
                timeout = max(wall - time.monotonic(), 0.0) if self.state != "paused" else 0.2
                action, value = self._controls.get(timeout=timeout if timeout > 0 else 0.0001)
            except queue.Empty:
                if self.state != "paused" and time.monotonic() >= wall:
                    return result
                continue
            if action == "stop":
                self._stopped = True
                return "stop"
            if action == "pause":
                self._set_state("paused")
                self.event("run_paused", "paused by the operator")
            elif action == "resume" and self.state == "paused":
                self._set_state("running")
                self.event("run_resumed", "resumed by the operator")
                return ("reanchor", None)
            elif action == "speed":
                self.event("speed", f"speed x{value:g}", {"speed": value})
                return ("reanchor", None)
            elif action == "seek":
                self._set_state("running")
                return ("seek", value)

    def _process(self, frame: DepthFrame, t_rel: int, publish: bool) -> None:
        """Fuse one frame, record it, re-evaluate circles after a detection, publish."""
        t_start = time.perf_counter()
        with self.lock:
            image = range_image(frame, self.mission.stereo_noise)
            detected = self.pipeline.feed(image)
            if detected:
                self._detect_wall = time.monotonic()
                self._evaluate_circles()
            self.frame_index += 1
            self.t_ns = t_rel
            self.pose = frame.pose
            x, y, z = (float(v) for v in frame.pose.position)
            self.trajectory.append((x, y, z))
            box = self._frame_box(image.points_world)
            ground = image.points_world[::16, ::16, 2]
            if np.isfinite(ground).any():
                self.health["agl_m"] = round(float(frame.pose.position[2] - np.nanmedian(ground)), 2)
        timings = self.pipeline.timer.samples
        self.health["map_ms"] = round(timings["map"][-1], 2) if timings.get("map") else 0.0
        if detected and timings.get("detect"):
            self.health["detect_ms"] = round(timings["detect"][-1], 2)
        self._record(frame, detected)
        if publish:
            self._publish(box, detected)
        self.health["frame_ms"] = round((time.perf_counter() - t_start) * 1e3, 2)

    def _frame_box(self, points: np.ndarray) -> tuple[int, int, int, int] | None:
        """Global finest (rows [r0, r1), cols [c0, c1)) touched by a frame's points."""
        z = points[..., 2]
        ok = np.isfinite(z)
        if not ok.any():
            return None
        res = self.pipeline.map.resolution
        x, y = points[..., 0][ok], points[..., 1][ok]
        return (int(np.floor(y.min() / res)), int(np.floor(y.max() / res)) + 1,
                int(np.floor(x.min() / res)), int(np.floor(x.max() / res)) + 1)

    def _record(self, frame: DepthFrame, detected: bool) -> None:
        if self._recorder is None or frame.t_ns <= self._recorded_until:
            return
        self._recorder.write_frame(frame)
        if detected:
            with self.lock:
                self._recorder.write_landing(frame.t_ns, self.pipeline.landing)
        self._recorded_until = frame.t_ns

    def _publish(self, box, detected: bool) -> None:
        now = time.time_ns()
        self.hub.mark("status", now)
        self.hub.mark("pose", now)
        if box is not None:
            self._pending_box = box if self._pending_box is None else (
                min(self._pending_box[0], box[0]), max(self._pending_box[1], box[1]),
                min(self._pending_box[2], box[2]), max(self._pending_box[3], box[3]))
        # 10 % slack so that frames arriving at exactly the map rate are not skipped by jitter
        if self._pending_box and time.monotonic() - self._last_map_pub >= 0.9 / self.settings.map_rate_hz:
            self.hub.mark_map(self._pending_box, now)
            self._pending_box, self._last_map_pub = None, time.monotonic()
        if detected:
            self.hub.mark("landing", now)
            self.hub.mark("sites", now)
            for cid in list(self.circles):
                self.hub.mark(f"circle:{cid}", now)

    def _publish_window(self) -> None:
        """Mark the whole map window changed (after a seek rebuilt the map)."""
        with self.lock:
            m = self.pipeline.map
            r0, c0, n = int(m.start[1]), int(m.start[0]), m.cfg.size
        now = time.time_ns()
        self.hub.mark_map((r0, r0 + n, c0, c0 + n), now)
        self.hub.mark("landing", now)
        self.hub.mark("sites", now)

    def _set_state(self, state: str) -> None:
        self.state = state
        self.hub.mark("status", time.time_ns())

    # ----------------------------------------------------------------- behaviour
    def _behaviour_loop(self) -> ClosedLoop:
        if self.loop is None:
            raise Conflict(f"run {self.id} has no landing behaviour (its mission has no"
                           " 'landing' block)")
        if self.state not in ACTIVE:
            raise Conflict(f"run {self.id} is {self.state}; the landing behaviour has ended")
        return self.loop

    def command_emergency(self, reason: str) -> None:
        """Operator's emergency landing: taken by the behaviour at its next tick."""
        self._behaviour_loop().behaviour.emergency(reason or "operator command")

    def set_target(self, x: float, y: float, radius: float) -> None:
        validate_circle(x, y, radius)
        loop = self._behaviour_loop()
        x0, y0, x1, y1 = loop.world.dem.extent
        if not (x0 <= x - radius and x + radius <= x1 and y0 <= y - radius and y + radius <= y1):
            raise InvalidInput("target", {"x": x, "y": y, "radius": radius},
                               f"must lie inside the terrain [{x0:g}, {y0:g}, {x1:g}, {y1:g}] m")
        loop.behaviour.set_target(x, y, radius)

    def behaviour_state(self) -> dict:
        if self.loop is None:
            raise NotFound(f"run {self.id} has no landing behaviour")
        b, v = self.loop.behaviour, self.loop.vehicle
        return {"state": b.state, "case": b.case, "end": self.loop.end if self.state not in ACTIVE else None,
                "target": {"x": b.cfg.x, "y": b.cfg.y, "radius": b.cfg.radius},
                "site": b.site.to_dict() if b.site else None,
                "vehicle": {"x": float(v.pos[0]), "y": float(v.pos[1]),
                            "height_agl_m": round(float(v.height_agl()), 3),
                            "energy_wh": round(float(v.energy_wh), 4),
                            "remaining_range_m": round(float(v.remaining_range_m(True)), 2)},
                "events": [e.to_dict() for e in b.events]}

    def _publish_behaviour(self) -> None:
        """Every new behaviour decision becomes a run event (WebSocket, log, history)."""
        events = self.loop.behaviour.events
        for ev in events[self._behaviour_seen:]:
            d = ev.to_dict()
            self.event(f"behaviour.{d['kind']}", d["message"], d.get("data") or {})
        self._behaviour_seen = len(events)

    # ----------------------------------------------------------------- events
    def event(self, kind: str, message: str, data: dict | None = None) -> dict:
        """Record an event (log, history) and push it to every client."""
        ev = {"type": "event", "v": 1, "t_ns": self.t_ns, "kind": kind, "message": message,
              "data": data or {}}
        with self.lock:
            self.events.append(ev)
        if self._recorder is not None:
            try:
                self._recorder.write_event((self.t0_ns or 0) + self.t_ns, kind, message, data)
            except Exception:  # noqa: BLE001 - a closed recorder after the run ended
                pass
        self.hub.event(ev)
        return ev

    # ----------------------------------------------------------------- queries
    def landing(self):
        """The latest landing map, re-detected when older than `query_max_age_s`."""
        with self.lock:
            stale = time.monotonic() - self._detect_wall > self.settings.query_max_age_s
            if self.pipeline.landing is None or (stale and self.state in ACTIVE):
                self.pipeline.detect()
                self._detect_wall = time.monotonic()
            return self.pipeline.landing

    def query(self, x: float, y: float, radius: float, emergency: bool) -> QueryResult:
        validate_circle(x, y, radius)
        with self.lock:
            lmap = self.landing()
            m = self.mission
            return query(lmap, self.pipeline.memory, x, y, radius, m.query, m.detector, emergency)

    def put_circle(self, cid: str, x: float, y: float, radius: float, emergency: bool,
                   label: str) -> Circle:
        validate_circle(x, y, radius)
        circle = Circle(cid, x, y, radius, emergency, label)
        with self.lock:
            circle.result = self.query(x, y, radius, emergency)
            self.circles[cid] = circle
        self.hub.mark(f"circle:{cid}", time.time_ns())
        return circle

    def delete_circle(self, cid: str) -> None:
        with self.lock:
            if cid not in self.circles:
                raise NotFound(f"unknown circle id '{cid}' in run {self.id}")
            del self.circles[cid]
        self.hub.event({"type": "circle", "v": 1, "deleted": True,
                        "circle": {"id": cid, "x": 0, "y": 0, "radius": 1, "emergency": False,
                                   "label": "", "result": None}})

    def _evaluate_circles(self) -> None:
        m = self.mission
        for c in self.circles.values():
            c.result = query(self.pipeline.landing, self.pipeline.memory, c.x, c.y, c.radius,
                             m.query, m.detector, c.emergency)

    # ----------------------------------------------------------------- views
    def public(self) -> dict:
        pose = None
        if self.pose is not None:
            x, y, z = (float(v) for v in self.pose.position)
            pose = {"t_ns": self.t_ns, "x": x, "y": y, "z": z,
                    "yaw_deg": _yaw_deg(self.pose.T_world_camera)}
        mmap = self.pipeline.map
        counts = {"frames": self.frame_index, "points_fused": mmap.points_fused,
                  "points_rejected": mmap.points_rejected, "events": len(self.events),
                  "sites_remembered": len(self.pipeline.memory.sites),
                  "circles": len(self.circles), "clients": len(self.hub)}
        return {"id": self.id, "mission": self.mission_name, "source": self.source,
                "state": self.state, "speed": self.speed, "t_ns": self.t_ns,
                "duration_ns": self.duration_ns, "frame": self.frame_index,
                "frames_total": self.frames_total, "pose": pose, "health": dict(self.health),
                "counts": counts, "log": self.log_path.name,
                "source_log": self.log_in.name if self.log_in else None, "error": self.error}


class RunManager:
    """All runs of this server process."""

    def __init__(self, settings: Settings):
        self.settings = settings
        self.runs: dict[str, Run] = {}
        self._lock = threading.Lock()

    def create(self, mission_name: str, mission: Mission, source: str, speed: float,
               log_in: Path | None = None) -> Run:
        with self._lock:
            active = sum(r.state in ACTIVE for r in self.runs.values())
            if active >= self.settings.max_runs:
                raise Conflict(f"{active} runs are active (max_runs = {self.settings.max_runs})")
            run_id = uuid.uuid4().hex[:10]
            run = Run(run_id, mission_name, mission, source, self.settings, log_in, speed)
            run.start()  # raises before anything is kept when the source cannot be prepared
            self.runs[run_id] = run
        return run

    def get(self, run_id: str) -> Run:
        run = self.runs.get(run_id)
        if run is None:
            raise NotFound(f"unknown run id '{run_id}'")
        return run

    def shutdown(self, timeout: float = 5.0) -> None:
        """Stop every active run and wait for its log to be closed."""
        for run in list(self.runs.values()):
            if run.state in ACTIVE:
                if run.source == "live":
                    run.ingest.put(None)
                try:
                    run.control("stop")
                except Conflict:
                    pass
        for run in list(self.runs.values()):
            run.join(timeout)
