"""Landing behaviour (paper Section 6, "Searching for Landing Sites", Figure 7): pure logic.

Case 1, target: query the target circle; `insufficient_data` -> survey it with a lawnmower
at low height -> query again -> land at the site nearest the centre. Case 2, fallback (the
target has `no_valid_site`): among the sites seen so far within `fallback_radius` (the
take-off point counts as one), pick the highest score within the remaining range (with
reserve), re-evaluate it on approach, land. Case 3, emergency (operator or fault): an
emergency query within reach, go at once, land, reporting the criteria the site fails.

Every decision is an `Event` carrying its reason. The behaviour reads the vehicle (position,
remaining range) and the pipeline's query interface, and returns mobility commands.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from navcore.config import LandingConfig, LawnmowerPattern, Mission
from navcore.errors import InvalidInput
from navcore.geometry import Intrinsics, ground_footprint
from navcore.query import INSUFFICIENT_DATA, OK, QueryResult
from navcore.sim.flight import lawnmower_waypoints, plan_waypoints
from navcore.sim.vehicle import Command
from navcore.types import LandingSite

TARGET, FALLBACK, EMERGENCY = "target", "fallback", "emergency"


@dataclass
class Event:
    """One decision: `kind` (e.g. `query`, `survey`, `site_selected`), a human-readable
    `message` with the reason, and `data` (JSON-ready)."""

    t_ns: int
    kind: str
    message: str
    data: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"t_ns": self.t_ns, "kind": self.kind, "message": self.message, "data": self.data}


class VehicleView(Protocol):
    pos: np.ndarray
    landed: bool

    def remaining_range_m(self, reserve: bool = True) -> float: ...
    def at(self, x: float, y: float, tol_m: float = ...) -> bool: ...


class Querier(Protocol):
    def query(self, x: float, y: float, radius: float, emergency: bool = False) -> QueryResult: ...


def swath_width_m(intr: Intrinsics, height_m: float) -> float:
    """Cross-track ground width [m] of the nadir image at `height_m`: with yaw along the
    flight line the image rows (its `height` side) span the cross-track direction."""
    return ground_footprint(intr, height_m)[1]


def survey_pattern(cfg: LandingConfig, intr: Intrinsics) -> LawnmowerPattern:
    """Lawnmower over the target circle at `survey_height`, line spacing = swath width ×
    (1 − overlap)."""
    spacing = swath_width_m(intr, cfg.survey_height) * (1 - cfg.overlap)
    return LawnmowerPattern(kind="lawnmower", circle=(cfg.x, cfg.y, cfg.radius),
                            spacing=spacing, height=cfg.survey_height)


def site_dict(s: LandingSite) -> dict:
    return {k: v for k, v in s.to_dict().items()
            if k in ("id", "x", "y", "z", "score", "failed", "remembered")}


def choose_fallback(sites: list[LandingSite], x: float, y: float, range_m: float,
                    rejected: list[tuple[float, float]], tol_m: float = 0.5
                    ) -> tuple[LandingSite | None, list[dict]]:
    """The highest-score site within `range_m` [m] of (x, y), not near a rejected one;
    also the reason each other site was passed over."""
    passed, best = [], None
    for s in sites:
        d = math.hypot(s.x - x, s.y - y)
        if any(math.hypot(s.x - rx, s.y - ry) <= tol_m for rx, ry in rejected):
            passed.append({**site_dict(s), "reason": "rejected earlier"})
        elif d > range_m:
            passed.append({**site_dict(s), "reason": f"beyond range ({d:.1f} m > {range_m:.1f} m)"})
        elif best is None or s.score > best.score:
            best = s
    return best, passed


class LandingBehaviour:
    """State machine: route -> query target -> (survey -> query) -> approach -> land, with
    fallback and emergency branches. Call `tick` at the camera frame rate."""

    def __init__(self, mission: Mission, intr: Intrinsics, home_xy: tuple[float, float]):
        if mission.landing is None:
            raise InvalidInput("landing", None, "the mission has no landing block")
        self.cfg = mission.landing
        self.intr = intr
        self.route = [tuple(w) for w in plan_waypoints(mission.flight)]
        self.home = LandingSite(x=home_xy[0], y=home_xy[1], z=float("nan"), clearance_m=0.0,
                                slope_deg=0.0, roughness_m=0.0, confidence=1.0, score=0.0,
                                id=-2)  # take-off point: known safe, lowest priority
        self.state = "route"
        self.case: str | None = None
        self.events: list[Event] = []
        self.legs: list[tuple[float, float, float]] = list(self.route)
        self.site: LandingSite | None = None
        self.reevaluated = False
        self.surveyed = False
        self.rejected: list[tuple[float, float]] = []
        self.t_ns = 0
        self._emergency_reason: str | None = None
        self._new_target: tuple[float, float, float] | None = None

    # ----------------------------------------------------------------- api
    def emergency(self, reason: str = "operator command") -> None:
        """Request an emergency landing (taken at the next tick)."""
        if self.case != EMERGENCY:
            self._emergency_reason = reason

    def set_target(self, x: float, y: float, radius: float) -> None:
        """Change the target circle [m] (taken at the next tick, unless already descending
        or in an emergency): the behaviour then queries the new target from where it is."""
        self._new_target = (float(x), float(y), float(radius))

    def _retarget(self) -> None:
        x, y, radius = self._new_target
        self._new_target = None
        if self.state in ("landing", "landed") or self.case == EMERGENCY:
            self.note("target_ignored", f"new target ({x:.1f}, {y:.1f}, r={radius:.1f}) ignored:"
                      f" {self.state if self.case != EMERGENCY else 'emergency'}", x=x, y=y,
                      radius=radius)
            return
        self.cfg = self.cfg.model_copy(update={"x": x, "y": y, "radius": radius})
        self.case, self.site, self.surveyed, self.rejected = None, None, False, []
        self.state, self.legs = "route", []
        self.note("target_changed", f"target changed to ({x:.1f}, {y:.1f}, r={radius:.1f})",
                  x=x, y=y, radius=radius)

    def tick(self, t_ns: int, pipe: Querier, veh: VehicleView) -> Command | None:
        """Advance the state machine; the new command, or None to keep the current one."""
        self.t_ns = t_ns
        if self.state == "landed":
            return None
        if self._new_target is not None:
            self._retarget()
        if veh.landed and self.state == "landing":
            self.state = "landed"
            self.note("touchdown", f"touched down at ({veh.pos[0]:.2f}, {veh.pos[1]:.2f})",
                        x=float(veh.pos[0]), y=float(veh.pos[1]), case=self.case)
            return None
        if self._emergency_reason is None and self.case != EMERGENCY \
                and veh.remaining_range_m(True) <= 0 and self.state != "landing":
            self._emergency_reason = "battery reserve reached"
        if self._emergency_reason is not None and self.state == "landing":
            self.note("emergency_ignored", f"emergency ({self._emergency_reason}) while already"
                      " descending: landing continues", reason=self._emergency_reason)
            self._emergency_reason = None
        if self._emergency_reason is not None and self.case != EMERGENCY:
            return self._start_emergency(pipe, veh)
        return getattr(self, f"_on_{self.state}")(pipe, veh)

    # ----------------------------------------------------------------- states
    def _on_route(self, pipe: Querier, veh: VehicleView) -> Command | None:
        return self._follow_legs(veh, then=lambda: self._query_target(pipe, veh))

    def _on_survey(self, pipe: Querier, veh: VehicleView) -> Command | None:
        return self._follow_legs(veh, then=lambda: self._query_target(pipe, veh))

    def _follow_legs(self, veh: VehicleView, then) -> Command | None:
        """Fly the queued legs; call `then` after the last one."""
        if self.legs and veh.at(*self.legs[0][:2]):
            self.legs.pop(0)
            if self.legs:
                return Command("fly_to", *self.legs[0])
        if not self.legs:
            return then()
        return Command("fly_to", *self.legs[0])

    def _query_target(self, pipe: Querier, veh: VehicleView) -> Command | None:
        c = self.cfg
        q = pipe.query(c.x, c.y, c.radius)
        self.note("query", f"target circle ({c.x:.1f}, {c.y:.1f}, r={c.radius:.1f}): {q.status}"
                    f" (coverage {q.coverage:.0%}, {len(q.sites)} sites)",
                    status=q.status, coverage=round(q.coverage, 3), sites=len(q.sites))
        if q.status == OK:
            best = q.sites[0]
            rng = veh.remaining_range_m(True)
            if math.hypot(best.x - veh.pos[0], best.y - veh.pos[1]) <= rng:
                self.case = TARGET
                return self._select(best, "nearest valid site to the target centre", veh)
            return self._start_fallback(pipe, veh, f"target site beyond remaining range"
                                        f" ({rng:.1f} m)")
        if q.status == INSUFFICIENT_DATA and not self.surveyed:
            return self._start_survey(veh)
        why = ("target still insufficiently observed after survey" if q.status == INSUFFICIENT_DATA
               else "no valid site in the target circle")
        return self._start_fallback(pipe, veh, why)

    def _start_survey(self, veh: VehicleView) -> Command:
        pattern = survey_pattern(self.cfg, self.intr)
        self.legs = [tuple(w) for w in lawnmower_waypoints(pattern)]
        self.surveyed, self.state = True, "survey"
        self.note("survey", f"target area unseen: lawnmower of {len(self.legs)} waypoints at"
                    f" {pattern.height:.1f} m, line spacing {pattern.spacing:.2f} m",
                    spacing_m=round(pattern.spacing, 3), height_m=pattern.height,
                    waypoints=[[round(v, 2) for v in w] for w in self.legs])
        return Command("fly_to", *self.legs[0])

    def _start_fallback(self, pipe: Querier, veh: VehicleView, why: str) -> Command | None:
        self.case = FALLBACK
        x, y = float(veh.pos[0]), float(veh.pos[1])
        q = pipe.query(x, y, self.cfg.fallback_radius)
        sites = list(q.sites) + [self.home]
        rng = veh.remaining_range_m(True)
        best, passed = choose_fallback(sites, x, y, rng, self.rejected)
        self.note("fallback", f"{why}: {len(sites)} candidate sites within"
                    f" {self.cfg.fallback_radius:.0f} m (take-off point included),"
                    f" remaining range {rng:.1f} m", reason=why, candidates=len(sites),
                    range_m=round(rng, 2), passed_over=passed[:20])
        if best is None:
            self._emergency_reason = "no reachable fallback site"
            return self._start_emergency(pipe, veh)
        label = "take-off point" if best is self.home else f"highest-score site {best.score:.2f}"
        return self._select(best, f"{label} within reach", veh)

    def _select(self, site: LandingSite, why: str, veh: VehicleView) -> Command:
        self.site, self.reevaluated, self.state = site, False, "approach"
        d = math.hypot(site.x - veh.pos[0], site.y - veh.pos[1])
        self.note("site_selected", f"{self.case}: {why} at ({site.x:.2f}, {site.y:.2f}),"
                    f" {d:.1f} m away", case=self.case, site=site_dict(site),
                    distance_m=round(d, 2))
        return Command("fly_to", site.x, site.y, self.cfg.cruise_height)

    def _on_approach(self, pipe: Querier, veh: VehicleView) -> Command | None:
        s = self.site
        d = math.hypot(s.x - veh.pos[0], s.y - veh.pos[1])
        if not self.reevaluated and d <= self.cfg.reevaluate_distance:
            self.reevaluated = True
            cmd = self._reevaluate(pipe, veh)
            if cmd is not None:
                return cmd
            s = self.site
        if veh.at(s.x, s.y):
            self.state = "landing"
            self.note("land", f"descending onto ({s.x:.2f}, {s.y:.2f})", site=site_dict(s))
            return Command("land", s.x, s.y)
        return None

    def _reevaluate(self, pipe: Querier, veh: VehicleView) -> Command | None:
        """Query a small circle around the chosen site; None when it stays valid."""
        s, r = self.site, self.cfg.reevaluate_radius
        q = pipe.query(s.x, s.y, r)
        if q.status == OK:
            self.site = q.sites[0] if s is not self.home else s
            self.note("site_confirmed", f"re-evaluated at {self.cfg.reevaluate_distance:.1f} m:"
                        " still valid", site=site_dict(self.site), coverage=round(q.coverage, 3))
            return Command("fly_to", self.site.x, self.site.y, self.cfg.cruise_height)
        if s is self.home and q.status == INSUFFICIENT_DATA:
            self.note("site_confirmed", "take-off point not re-observed; known safe",
                        site=site_dict(s))
            return None
        why = f"re-evaluation answered {q.status} (coverage {q.coverage:.0%})"
        self.rejected.append((s.x, s.y))
        self.note("site_rejected", f"site ({s.x:.2f}, {s.y:.2f}) rejected: {why}",
                    site=site_dict(s), reason=why)
        return self._start_fallback(pipe, veh, f"site rejected on approach ({why})")

    def _start_emergency(self, pipe: Querier, veh: VehicleView) -> Command:
        why, self._emergency_reason = self._emergency_reason, None
        self.case, self.state = EMERGENCY, "approach"
        reach = veh.remaining_range_m(False)
        radius = float(np.clip(reach, 0.5, self.cfg.fallback_radius))
        x, y = float(veh.pos[0]), float(veh.pos[1])
        q = pipe.query(x, y, radius, emergency=True)
        site = q.sites[0] if q.sites else LandingSite(
            x=x, y=y, z=float("nan"), clearance_m=0.0, slope_deg=float("nan"),
            roughness_m=float("nan"), confidence=0.0, score=0.0, failed=["unobserved"])
        failed = ", ".join(site.failed) or "none"
        self.note("emergency", f"emergency ({why}): site ({site.x:.2f}, {site.y:.2f}) within"
                    f" {radius:.1f} m, failed criteria: {failed}", reason=why,
                    radius_m=round(radius, 2), site=site_dict(site), failed=list(site.failed))
        self.site, self.reevaluated = site, True
        self.state = "landing"
        return Command("land", site.x, site.y)

    def _on_landing(self, pipe: Querier, veh: VehicleView) -> Command | None:
        return None

    def note(self, kind: str, message: str, **data) -> None:
        """Record an event (also used by the loop for faults)."""
        self.events.append(Event(self.t_ns, kind, message, data))
