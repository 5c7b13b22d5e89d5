"""Missions: YAML files in missions/, validated by navcore's mission model."""

from __future__ import annotations

import io
from typing import Literal

import numpy as np
from fastapi import APIRouter, Query, status
from fastapi.responses import Response

from server.deps import Auth, MissionsDep
from server.planning import flight_plan, prior_png, prior_slope
from server.schemas import MissionCreate, MissionPublic, MissionSummary, MissionUpdate

router = APIRouter(prefix="/missions", tags=["missions"])


@router.get("", response_model=list[MissionSummary])
def list_missions(missions: MissionsDep) -> list[dict]:
    return missions.list()


@router.post("", response_model=MissionPublic, status_code=status.HTTP_201_CREATED,
             dependencies=[Auth])
def create_mission(body: MissionCreate, missions: MissionsDep) -> dict:
    return missions.create(body.name, body.yaml)


@router.get("/{name}", response_model=MissionPublic)
def get_mission(name: str, missions: MissionsDep) -> dict:
    return missions.get(name)


@router.put("/{name}", response_model=MissionPublic, dependencies=[Auth])
def update_mission(name: str, body: MissionUpdate, missions: MissionsDep) -> dict:
    return missions.update(name, body.yaml)


@router.delete("/{name}", status_code=status.HTTP_204_NO_CONTENT, dependencies=[Auth])
def delete_mission(name: str, missions: MissionsDep) -> None:
    missions.delete(name)


@router.get("/{name}/plan")
def mission_plan(name: str, missions: MissionsDep) -> dict:
    """The planned path: waypoints [x, y, h above terrain] and the camera's ground footprint
    [image width, image height] in metres at each waypoint; the image x axis points along
    the direction of flight, so the first is along-track, the second across-track."""
    return flight_plan(missions.load(name))


@router.get("/{name}/prior", responses={200: {"content": {"image/png": {}, "application/x-npy": {}}}})
def mission_prior(name: str, missions: MissionsDep,
                  format: Literal["png", "npy"] = Query("png")) -> Response:
    """The mission's prior terrain screened for slope at the DEM's resolution (block-averaged
    only when the safe landing area would span more than 31 cells): PNG (green: slope up to
    half the limit, yellow: up to the limit, red: beyond) or the slope [deg] as .npy."""
    mission = missions.load(name)
    slope, heights, dem = prior_slope(mission)
    headers = {"X-Map-Origin": f"{dem.origin[0]:.6f},{dem.origin[1]:.6f}",
               "X-Map-Resolution": f"{dem.resolution:.6f}",
               "X-Map-Shape": f"{slope.shape[0]},{slope.shape[1]}", "X-Map-Layer": "slope",
               "X-Slope-Max-Deg": f"{mission.detector.slope_max_deg:g}"}
    if format == "npy":
        buf = io.BytesIO()
        np.save(buf, slope, allow_pickle=False)
        return Response(buf.getvalue(), media_type="application/x-npy", headers=headers)
    png = prior_png(slope, heights, dem.resolution, mission.detector.slope_max_deg)
    return Response(png, media_type="image/png", headers=headers)
