"""Query interface (paper Section 6): a circle in, ranked landing sites or the cause out.

Status values: `ok` (sites, nearest to the centre first), `insufficient_data` (less than
`min_coverage` of the circle observed), `no_valid_site` (observed, but nothing safe).
Emergency mode always answers one site: the best safe one if any, else the least bad
observed cell with the criteria it fails, else the centre itself marked `unobserved`.
Sites seen earlier stay in a `SiteMemory` after their cells leave the rolling window.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from navcore.config import DetectorConfig, QueryConfig
from navcore.detect import SAFE, UNOBSERVED, LandingMap, make_site, patch_centres
from navcore.errors import InvalidInput
from navcore.types import LandingSite

OK, INSUFFICIENT_DATA, NO_VALID_SITE = "ok", "insufficient_data", "no_valid_site"


@dataclass
class QueryResult:
    """Answer to a circle query; `coverage` is the observed fraction of the circle."""

    status: str
    sites: list[LandingSite]
    coverage: float
    x: float
    y: float
    radius: float
    emergency: bool = False

    def to_dict(self) -> dict:
        return {"status": self.status, "x": self.x, "y": self.y, "radius": self.radius,
                "emergency": self.emergency, "coverage": round(self.coverage, 4),
                "sites": [s.to_dict() for s in self.sites]}


@dataclass
class SiteMemory:
    """Sites remembered across detections, with the time each was last seen."""

    sites: list[LandingSite] = field(default_factory=list)
    next_id: int = 0

    def update(self, lmap: LandingMap, merge_distance: float) -> None:
        """Replace remembered sites inside the evaluated area of `lmap` by its fresh sites
        (a fresh site within `merge_distance` of an old one keeps the old id)."""
        inside = _evaluated_at(lmap, [(s.x, s.y) for s in self.sites])
        old = [s for s, i in zip(self.sites, inside) if i]
        kept = [s for s, i in zip(self.sites, inside) if not i]
        for site in lmap.sites:
            match = min(old, key=lambda o: math.hypot(o.x - site.x, o.y - site.y), default=None)
            if match is not None and math.hypot(match.x - site.x, match.y - site.y) <= merge_distance:
                site.id = match.id
                old.remove(match)
            else:
                site.id, self.next_id = self.next_id, self.next_id + 1
        self.sites = kept + list(lmap.sites)

    def to_list(self) -> list[dict]:
        return [s.to_dict() for s in self.sites]

    @classmethod
    def from_list(cls, items: list[dict]) -> "SiteMemory":
        sites = [LandingSite.from_dict(d) for d in items]
        return cls(sites, max((s.id for s in sites), default=-1) + 1)


def _evaluated_at(lmap: LandingMap, xy: list[tuple[float, float]]) -> list[bool]:
    """Whether each point lies on an observed cell of the landing map."""
    n = lmap.label.shape[0]
    out = []
    for x, y in xy:
        r, c = lmap.cell_of(x, y)
        out.append(0 <= r < n and 0 <= c < n and lmap.label[r, c] != UNOBSERVED)
    return out


def validate_circle(x: float, y: float, radius: float) -> None:
    """Raise `InvalidInput` naming the bad field."""
    for name, v in (("x", x), ("y", y)):
        if not isinstance(v, (int, float)) or not math.isfinite(v):
            raise InvalidInput(name, v, "must be a finite number [m]")
    if not isinstance(radius, (int, float)) or not math.isfinite(radius) or radius <= 0:
        raise InvalidInput("radius", radius, "must be a positive finite number [m]")


def _circle(lmap: LandingMap, x: float, y: float, radius: float):
    """Window slice of the circle's bounding box and the in-circle mask within it."""
    n = lmap.label.shape[0]
    span = n * lmap.resolution
    if not (lmap.origin[0] - radius - span <= x <= lmap.origin[0] + radius + 2 * span
            and lmap.origin[1] - radius - span <= y <= lmap.origin[1] + radius + 2 * span):
        empty = slice(0, 0)
        return (empty, empty), np.zeros((0, 0), bool)   # far outside the window
    r0, c0 = lmap.cell_of(x - radius, y - radius)
    r1, c1 = lmap.cell_of(x + radius, y + radius)
    rs, cs = slice(max(r0, 0), max(min(r1 + 1, n), 0)), slice(max(c0, 0), max(min(c1 + 1, n), 0))
    rows = np.arange(rs.start, rs.stop)
    cols = np.arange(cs.start, cs.stop)
    xs, ys = lmap.world_of(rows, cols)
    mask = (xs[None, :] - x) ** 2 + (ys[:, None] - y) ** 2 <= radius * radius
    return (rs, cs), mask


def query(lmap: LandingMap | None, memory: SiteMemory, x: float, y: float, radius: float,
          qcfg: QueryConfig, dcfg: DetectorConfig, emergency: bool = False) -> QueryResult:
    """Sites inside the circle (x, y, radius) [m], nearest to the centre first."""
    validate_circle(x, y, radius)
    sites, coverage, window_mask = [], 0.0, None
    if lmap is not None:
        win, mask = _circle(lmap, x, y, radius)
        window_mask = (win, mask)
        label = lmap.label[win]
        total = max(math.pi * radius * radius / lmap.resolution**2, float(mask.sum()), 1.0)
        coverage = min(float(((label != UNOBSERVED) & mask).sum()) / total, 1.0)
        safe = (label == SAFE) & mask
        rows, cols = patch_centres(safe, lmap.clearance_m[win])
        sites = [make_site(lmap, int(r) + win[0].start, int(c) + win[1].start, dcfg, lmap.t_ns)
                 for r, c in zip(rows, cols)]
    _adopt_ids(sites, memory, qcfg.merge_distance)
    fresh = {(round(s.x, 3), round(s.y, 3)) for s in sites}
    outside = _remembered_outside(lmap, memory, x, y, radius)
    sites += [s for s in outside if (round(s.x, 3), round(s.y, 3)) not in fresh]
    sites.sort(key=lambda s: math.hypot(s.x - x, s.y - y))
    if emergency:
        return _emergency(lmap, window_mask, sites, coverage, x, y, radius, dcfg)
    if sites:
        status = OK
    elif coverage < qcfg.min_coverage:
        status = INSUFFICIENT_DATA
    else:
        status = NO_VALID_SITE
    return QueryResult(status, sites, coverage, x, y, radius)


def _adopt_ids(sites: list[LandingSite], memory: SiteMemory, merge_distance: float) -> None:
    """Give each site the id of the remembered site it coincides with (within merge_distance)."""
    for site in sites:
        near = min(memory.sites, key=lambda m: math.hypot(m.x - site.x, m.y - site.y), default=None)
        if near is not None and math.hypot(near.x - site.x, near.y - site.y) <= merge_distance:
            site.id = near.id


def _remembered_outside(lmap, memory: SiteMemory, x, y, radius) -> list[LandingSite]:
    """Remembered sites in the circle whose cells are no longer in the map window."""
    inside = _evaluated_at(lmap, [(s.x, s.y) for s in memory.sites]) if lmap else []
    out = []
    for k, s in enumerate(memory.sites):
        if math.hypot(s.x - x, s.y - y) <= radius and not (inside and inside[k]):
            out.append(LandingSite(**{**s.__dict__, "remembered": True}))
    return out


def _emergency(lmap, window_mask, sites, coverage, x, y, radius, dcfg) -> QueryResult:
    """Best site within the circle, even one that fails the criteria (listed in `failed`)."""
    if sites:
        best = max(sites, key=lambda s: s.score)
        return QueryResult(OK, [best], coverage, x, y, radius, emergency=True)
    pick = None
    if window_mask is not None:
        (rs, cs), mask = window_mask
        pick = _least_bad(lmap, rs, cs, mask, dcfg)
    if pick is None:
        z = float("nan")
        site = LandingSite(x=x, y=y, z=z, clearance_m=0.0, slope_deg=float("nan"),
                           roughness_m=float("nan"), confidence=0.0, score=0.0,
                           failed=["unobserved"])
        return QueryResult(OK, [site], coverage, x, y, radius, emergency=True)
    return QueryResult(OK, [pick], coverage, x, y, radius, emergency=True)


def _least_bad(lmap: LandingMap, rs: slice, cs: slice, mask: np.ndarray,
               dcfg: DetectorConfig) -> LandingSite | None:
    """The observed cell in the circle whose worst criterion is least violated."""
    observed = (lmap.label[rs, cs] != UNOBSERVED) & mask
    if not observed.any():
        return None
    slope = np.nan_to_num(lmap.slope_deg[rs, cs], nan=90.0) / dcfg.slope_max_deg
    rough = np.nan_to_num(lmap.roughness_m[rs, cs], nan=1.0) / dcfg.roughness_max
    conf = dcfg.min_confidence / np.maximum(np.nan_to_num(lmap.confidence[rs, cs]), 1e-3)
    badness = np.where(observed, np.maximum.reduce([slope, rough, conf]), np.inf)
    r, c = np.unravel_index(int(np.argmin(badness)), badness.shape)
    row, col = r + rs.start, c + cs.start
    site = make_site(lmap, row, col, dcfg, lmap.t_ns)
    site.failed = [name for name, bad in (
        ("slope", site.slope_deg > dcfg.slope_max_deg),
        ("roughness", site.roughness_m > dcfg.roughness_max),
        ("confidence", site.confidence < dcfg.min_confidence)) if bad] or ["clearance"]
    return site
