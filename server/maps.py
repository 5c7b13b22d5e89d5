"""Map layers of a run as arrays (row = +y) and as display PNGs (north up, RGBA)."""

from __future__ import annotations

import cv2
import numpy as np

from navcore.detect import HAZARD, NOT_EVALUATED, SAFE
from navcore.products import hillshade
from server.runs import Run

LAYERS = ("elevation", "landing", "variance", "slope", "roughness", "count")
_LABEL_RGBA = {SAFE: (60, 190, 60, 200), HAZARD: (230, 50, 50, 200),
               NOT_EVALUATED: (230, 210, 40, 170)}


def layer_array(run: Run, layer: str) -> tuple[np.ndarray, dict]:
    """(n, n) array of a layer (finest grid, world order) and its metadata."""
    with run.lock:
        view = run.pipeline.map.view()
        meta = {"layer": layer, "origin": list(view.origin), "resolution": view.resolution,
                "shape": list(view.elevation.shape), "t_ns": run.t_ns,
                "convention": "row = +y (north), col = +x (east); origin = centre of cell [0, 0]"}
        if layer == "elevation":
            return view.elevation.copy(), meta
        if layer == "variance":
            return np.where(view.count > 0, view.variance, np.nan).astype(np.float32), meta
        if layer == "count":
            return view.count.copy(), meta
        lmap = run.landing()
        # the detection's own grid: the window may have moved since it ran
        meta.update({"t_ns": lmap.t_ns, "origin": list(lmap.origin),
                     "resolution": lmap.resolution, "shape": list(lmap.label.shape)})
        return {"landing": lmap.label, "slope": lmap.slope_deg,
                "roughness": lmap.roughness_m}[layer].copy(), meta


def layer_png(layer: str, data: np.ndarray, resolution: float) -> tuple[bytes, dict]:
    """PNG bytes (north up, transparent where unobserved) and display headers."""
    n_rows, n_cols = data.shape
    rgba = np.zeros((n_rows, n_cols, 4), np.uint8)
    extra = {}
    if layer == "landing":
        for label, colour in _LABEL_RGBA.items():
            rgba[data == label] = colour
    elif layer == "elevation":
        shade = hillshade(data, resolution)
        rgba[..., :3] = shade[..., None]
        rgba[..., 3] = np.where(np.isfinite(data), 255, 0)
    else:
        values = data.astype(np.float32)
        valid = np.isfinite(values) & ((values > 0) if layer == "count" else True)
        lo, hi = (float(np.percentile(values[valid], q)) for q in (1, 99)) if valid.any() else (0.0, 1.0)
        hi = hi if hi > lo else lo + 1e-9
        scaled = np.clip((np.nan_to_num(values, nan=lo) - lo) / (hi - lo) * 255, 0, 255).astype(np.uint8)
        rgb = cv2.applyColorMap(scaled, cv2.COLORMAP_VIRIDIS)[..., ::-1]
        rgba[..., :3] = rgb
        rgba[..., 3] = np.where(valid, 255, 0)
        extra["X-Map-Range"] = f"{lo:.6g},{hi:.6g}"
    ok, png = cv2.imencode(".png", cv2.cvtColor(np.flipud(rgba), cv2.COLOR_RGBA2BGRA))
    return png.tobytes(), extra
