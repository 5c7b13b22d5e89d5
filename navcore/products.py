"""Run products on disk: maps, sites, summary, picture and the full state for re-use.

DIR/elevation.npy  float32 (n, n) finest-layer elevation [m], NaN where unobserved
DIR/landing.npy    uint8 (n, n) 0 unobserved, 1 safe, 2 hazard, 3 observed, not evaluated
DIR/map.json       origin, resolution, shape, layer resolutions (row = +y, col = +x)
DIR/sites.json     remembered and current sites
DIR/landing.png    hillshade, safe green, hazard red, not evaluated yellow, sites as circles
DIR/summary.json   frames, per-stage timings, counts
DIR/state.npz      every map layer in memory layout + window position (for query/detect)
DIR/mission.json   the validated mission the state was built with
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from navcore.config import Mission
from navcore.detect import HAZARD, NOT_EVALUATED, SAFE, LandingMap
from navcore.errors import InvalidInput
from navcore.mapping import MultiResolutionMap
from navcore.pipeline import Pipeline
from navcore.query import SiteMemory

_COLOURS = {SAFE: (60, 190, 60), HAZARD: (50, 50, 230), NOT_EVALUATED: (40, 210, 230)}  # BGR


def map_metadata(mmap: MultiResolutionMap) -> dict:
    n = mmap.cfg.size
    return {"origin": list(mmap.origin()), "resolution": mmap.resolution, "shape": [n, n],
            "convention": "row = +y (north), col = +x (east); origin = centre of cell [0, 0]",
            "layers": [{"index": k, "resolution": layer.resolution, "size": layer.size,
                        "origin": list(mmap.origin(k))} for k, layer in enumerate(mmap.layers)]}


def hillshade(elevation: np.ndarray, resolution: float) -> np.ndarray:
    """(n, n) uint8 shaded relief, sun from the north-west at 45°; 0 where NaN."""
    z = np.nan_to_num(elevation, nan=float(np.nanmean(elevation)) if np.isfinite(elevation).any() else 0)
    gy, gx = np.gradient(z, resolution)
    az, alt = np.deg2rad(315.0), np.deg2rad(45.0)
    sx, sy = np.cos(alt) * np.cos(az), np.cos(alt) * np.sin(az)
    # sun vector pointing from -x+y (north-west); normal = (-gx, -gy, 1)
    shade = (-gx * -sx + -gy * -sy + np.sin(alt)) / np.sqrt(gx**2 + gy**2 + 1)
    out = np.clip(shade, 0, 1) * 255
    out[~np.isfinite(elevation)] = 0
    return out.astype(np.uint8)


def landing_picture(lmap: LandingMap, scale: int = 2) -> np.ndarray:
    """(H, W, 3) BGR picture, north up, as in the paper's figures."""
    shade = hillshade(lmap.elevation, lmap.resolution).astype(np.float32)
    img = np.repeat(shade[..., None], 3, axis=2)
    for label, colour in _COLOURS.items():
        m = lmap.label == label
        img[m] = 0.45 * img[m] + 0.55 * np.asarray(colour, np.float32)
    img = np.flipud(img).astype(np.uint8)
    img = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    n = lmap.label.shape[0]
    for s in lmap.sites:
        r, c = lmap.cell_of(s.x, s.y)
        centre = (int((c + 0.5) * scale), int((n - 1 - r + 0.5) * scale))
        radius = max(int(s.clearance_m / lmap.resolution * scale), 3)
        cv2.circle(img, centre, radius, (255, 255, 255), 1, cv2.LINE_AA)
        cv2.drawMarker(img, centre, (255, 255, 255), cv2.MARKER_CROSS, 8, 1)
    return img


def write_landing(out: Path, lmap: LandingMap, memory: SiteMemory) -> None:
    """landing.npy, sites.json and landing.png."""
    np.save(out / "landing.npy", lmap.label)
    sites = {"t_ns": lmap.t_ns, "current": [s.to_dict() for s in lmap.sites],
             "remembered": memory.to_list()}
    (out / "sites.json").write_text(json.dumps(sites, indent=1))
    cv2.imwrite(str(out / "landing.png"), landing_picture(lmap))


def write_products(out: Path, pipeline: Pipeline, summary: dict) -> None:
    """Every product of a finished run into `out` (created if missing)."""
    out.mkdir(parents=True, exist_ok=True)
    lmap = pipeline.landing if pipeline.landing is not None else pipeline.detect()
    np.save(out / "elevation.npy", lmap.elevation.astype(np.float32))
    (out / "map.json").write_text(json.dumps(map_metadata(pipeline.map), indent=1))
    write_landing(out, lmap, pipeline.memory)
    np.savez_compressed(out / "state.npz", **pipeline.map.state())
    (out / "mission.json").write_text(pipeline.mission.model_dump_json(indent=1))
    (out / "summary.json").write_text(json.dumps(summary, indent=1))


def load_pipeline(run_dir: Path) -> Pipeline:
    """A pipeline restored from a run directory's state, mission and remembered sites."""
    needed = [run_dir / f for f in ("state.npz", "mission.json", "sites.json")]
    missing = [p.name for p in needed if not p.exists()]
    if missing:
        raise InvalidInput("run_dir", str(run_dir), f"not a run directory (missing {missing})")
    mission = Mission.model_validate_json((run_dir / "mission.json").read_text())
    with np.load(run_dir / "state.npz") as state:
        mmap = MultiResolutionMap.from_state(mission.map, dict(state))
    sites = json.loads((run_dir / "sites.json").read_text())
    pipe = Pipeline(mission, mmap, SiteMemory.from_list(sites["remembered"]))
    pipe.t_ns = int(sites["t_ns"])
    return pipe
