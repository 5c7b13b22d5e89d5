"""Map layers: PNG for display, .npy (+ headers and a JSON side document) for programs."""

from __future__ import annotations

import io
from typing import Literal

import numpy as np
from fastapi import APIRouter, Query
from fastapi.responses import Response

from server.deps import RunDep
from server.maps import layer_array, layer_png

router = APIRouter(prefix="/runs/{run_id}", tags=["maps"])

Layer = Literal["elevation", "landing", "variance", "slope", "roughness", "count"]


@router.get("/map", responses={200: {"content": {"image/png": {}, "application/x-npy": {}}}})
def get_map(run: RunDep, layer: Layer = "elevation",
            format: Literal["png", "npy"] = Query("png")) -> Response:
    """A map layer of the run's current window on the finest grid.

    `npy`: the array in row = +y order (NaN where unobserved for float layers), with
    `X-Map-Origin` (x,y of the centre of cell [0, 0]), `X-Map-Resolution` and `X-Map-Shape`.
    `png`: north up, transparent where unobserved.
    """
    data, meta = layer_array(run, layer)
    headers = {"X-Map-Origin": f"{meta['origin'][0]:.6f},{meta['origin'][1]:.6f}",
               "X-Map-Resolution": f"{meta['resolution']:.6f}",
               "X-Map-Shape": f"{meta['shape'][0]},{meta['shape'][1]}",
               "X-Map-Layer": layer, "X-Map-T-Ns": str(meta["t_ns"]), "Cache-Control": "no-store"}
    if format == "npy":
        buf = io.BytesIO()
        np.save(buf, data, allow_pickle=False)
        return Response(buf.getvalue(), media_type="application/x-npy", headers=headers)
    png, extra = layer_png(layer, data, meta["resolution"])
    return Response(png, media_type="image/png", headers={**headers, **extra})


@router.get("/map.json")
def get_map_meta(run: RunDep, layer: Layer = "elevation") -> dict:
    """The side document of a map layer: origin, resolution, shape, convention, time."""
    _, meta = layer_array(run, layer)
    return meta
