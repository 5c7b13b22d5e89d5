"""Request and response bodies, named by role, and the WebSocket message records.

Every WebSocket message is a JSON object with `type` and `v` (schema version). Binary
messages (maps) are one frame: a 4-byte big-endian header length, the JSON header, then the
zlib-compressed payload the header describes.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

WS_VERSION = 1


class _Body(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


# --------------------------------------------------------------------------- errors
class ErrorPublic(BaseModel):
    """Every 4xx body: `detail` is a message, or a list of `field.path: reason (got value)`
    lines; `field` names the offending input and `source` the mission when known."""

    detail: str | list[str]
    field: str | None = None
    source: str | None = None


# --------------------------------------------------------------------------- health
class HealthPublic(BaseModel):
    status: Literal["ok"]
    version: str
    api_version: str
    runs_active: int


# --------------------------------------------------------------------------- missions
class MissionCreate(_Body):
    """A new mission: its `name` (file stem in missions/) and its YAML text."""

    name: str = Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_-]{0,63}$")
    yaml: str = Field(max_length=1_000_000)


class MissionUpdate(_Body):
    yaml: str = Field(max_length=1_000_000)


class MissionSummary(BaseModel):
    name: str
    description: str
    depth: str
    terrain: Literal["dem", "generated"]
    valid: bool
    error: str | None = None


class MissionPublic(MissionSummary):
    yaml: str
    mission: dict[str, Any] | None = None


# --------------------------------------------------------------------------- runs
class RunCreate(_Body):
    """Start a run of `mission`: simulated, replayed from `log` (mission optional: the log
    carries it), or fed live over ingest."""

    mission: str | None = None
    source: Literal["sim", "log", "live"] = "sim"
    log: str | None = None
    speed: float = Field(1.0, gt=0, le=100)

    @model_validator(mode="after")
    def _needs(self) -> "RunCreate":
        if self.source == "log" and not self.log:
            raise ValueError("source 'log' needs 'log': the name of a log in logs/")
        if self.source != "log" and not self.mission:
            raise ValueError(f"source '{self.source}' needs 'mission': a mission name")
        return self


class Pose(BaseModel):
    t_ns: int
    x: float
    y: float
    z: float
    yaw_deg: float


class RunPublic(BaseModel):
    """A run's state; `t_ns` is flight time since the first frame."""

    id: str
    mission: str
    source: str
    state: Literal["starting", "running", "paused", "finished", "stopped", "failed"]
    speed: float
    t_ns: int
    duration_ns: int | None
    frame: int
    frames_total: int | None
    pose: Pose | None
    health: dict[str, Any]
    counts: dict[str, int]
    log: str | None
    source_log: str | None = None
    error: str | None


class ControlRequest(_Body):
    """pause | resume | stop | seek (to `t_s` seconds, log replays) | speed (to `speed`)."""

    action: Literal["pause", "resume", "stop", "seek", "speed"]
    t_s: float | None = Field(None, ge=0, le=1e7)
    speed: float | None = Field(None, gt=0, le=100)

    @model_validator(mode="after")
    def _needs(self) -> "ControlRequest":
        if self.action == "seek" and self.t_s is None:
            raise ValueError("action 'seek' needs 't_s' [s]")
        if self.action == "speed" and self.speed is None:
            raise ValueError("action 'speed' needs 'speed'")
        return self


# --------------------------------------------------------------------------- landing
class LandingQuery(_Body):
    """A circle [m] in world coordinates; `emergency` returns the best site even if it fails."""

    x: float = Field(ge=-1e7, le=1e7)
    y: float = Field(ge=-1e7, le=1e7)
    radius: float = Field(gt=0, le=1000)
    emergency: bool = False


class SitePublic(BaseModel):
    x: float
    y: float
    z: float | None
    clearance_m: float
    slope_deg: float | None
    roughness_m: float | None
    confidence: float
    score: float
    t_last_seen_ns: int
    remembered: bool
    failed: list[str]
    id: int


class QueryResultPublic(BaseModel):
    status: Literal["ok", "insufficient_data", "no_valid_site"]
    x: float
    y: float
    radius: float
    emergency: bool
    coverage: float
    sites: list[SitePublic]


class CirclePut(LandingQuery):
    label: str = Field("", max_length=64)


class CirclePublic(BaseModel):
    id: str
    x: float
    y: float
    radius: float
    emergency: bool
    label: str
    result: QueryResultPublic | None


# --------------------------------------------------------------------------- behaviour
class EmergencyCommand(_Body):
    """Command an emergency landing of a closed-loop run: the best site within reach, now."""

    reason: str = Field("operator command", max_length=200)


class TargetPut(_Body):
    """A new target circle [m] for a closed-loop run's landing behaviour."""

    x: float = Field(ge=-1e7, le=1e7)
    y: float = Field(ge=-1e7, le=1e7)
    radius: float = Field(gt=0, le=1000)


class BehaviourEvent(BaseModel):
    t_ns: int
    kind: str
    message: str
    data: dict[str, Any]


class BehaviourPublic(BaseModel):
    """The landing behaviour of a closed-loop run: its state (route | survey | approach |
    landing | landed), case (target | fallback | emergency), target circle, chosen site,
    vehicle (position, height, energy, remaining range with reserve) and every decision."""

    state: str
    case: str | None
    end: str | None
    target: dict[str, float]
    site: dict[str, Any] | None
    vehicle: dict[str, float]
    events: list[BehaviourEvent]


# --------------------------------------------------------------------------- logs
class LogPublic(BaseModel):
    name: str
    size_bytes: int
    messages: int | None
    channels: dict[str, int] | None
    start_ns: int | None
    end_ns: int | None
    error: str | None = None


# --------------------------------------------------------------------------- websocket
class MapWindow(BaseModel):
    """The map window: global index of its south-west finest cell and its geometry."""

    start_col: int
    start_row: int
    size: int
    resolution: float
    origin: tuple[float, float]


class MsgStatus(BaseModel):
    type: Literal["status"] = "status"
    v: int = WS_VERSION
    run: RunPublic


class MsgPose(BaseModel):
    type: Literal["pose"] = "pose"
    v: int = WS_VERSION
    pose: Pose
    footprint: list[tuple[float, float]]
    t_pub_ns: int


class MsgMapHeader(BaseModel):
    """Binary map region: int16 elevation, value * scale + offset [m], -32768 = unobserved,
    rows x cols, row 0 at global finest row `row0` (row = +y), col 0 at global col `col0`."""

    type: Literal["map"] = "map"
    v: int = WS_VERSION
    layer: Literal["elevation"] = "elevation"
    window: MapWindow
    row0: int
    col0: int
    rows: int
    cols: int
    dtype: Literal["int16"] = "int16"
    scale: float
    offset: float
    t_pub_ns: int


class MsgLandingHeader(BaseModel):
    """Binary landing map of the whole window: uint8 labels (0 unobserved, 1 safe,
    2 hazard, 3 not evaluated), size x size, row 0 at the window's south edge."""

    type: Literal["landing"] = "landing"
    v: int = WS_VERSION
    window: MapWindow
    rows: int
    cols: int
    dtype: Literal["uint8"] = "uint8"
    t_ns: int
    t_pub_ns: int


class MsgSites(BaseModel):
    type: Literal["sites"] = "sites"
    v: int = WS_VERSION
    t_ns: int
    current: list[SitePublic]
    remembered: list[SitePublic]


class MsgCircle(BaseModel):
    type: Literal["circle"] = "circle"
    v: int = WS_VERSION
    circle: CirclePublic
    deleted: bool = False


class MsgEvent(BaseModel):
    type: Literal["event"] = "event"
    v: int = WS_VERSION
    t_ns: int
    kind: str
    message: str
    data: dict[str, Any] = {}


class MsgSnapshot(BaseModel):
    """First message on connect; map and landing binaries follow it."""

    type: Literal["snapshot"] = "snapshot"
    v: int = WS_VERSION
    run: RunPublic
    window: MapWindow
    circles: list[CirclePublic]
    trajectory: list[tuple[float, float, float]]
    events: list[MsgEvent]


WS_MESSAGES: dict[str, type[BaseModel]] = {
    m.model_fields["type"].default: m
    for m in (MsgSnapshot, MsgStatus, MsgPose, MsgMapHeader, MsgLandingHeader, MsgSites,
              MsgCircle, MsgEvent)
}
