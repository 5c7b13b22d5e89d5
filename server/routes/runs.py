"""Runs: start (sim, log replay, live), list, inspect, control; landing queries, circles."""

from __future__ import annotations

from fastapi import APIRouter, status

from navcore import logio
from navcore.config import Mission
from server.deps import Auth, LogsDep, MissionsDep, RunDep, RunsDep
from server.runs import NotFound
from server.schemas import (BehaviourPublic, CirclePublic, CirclePut, ControlRequest,
                            EmergencyCommand, LandingQuery, QueryResultPublic, RunCreate,
                            RunPublic, TargetPut)
from server.store import check_name

router = APIRouter(prefix="/runs", tags=["runs"])


@router.post("", response_model=RunPublic, status_code=status.HTTP_201_CREATED,
             dependencies=[Auth])
def create_run(body: RunCreate, runs: RunsDep, missions: MissionsDep, logs: LogsDep) -> dict:
    log_path = None
    if body.source == "log":
        log_path = logs.path(body.log)
        mission = Mission.model_validate_json(logio.read_mission(log_path))
        logio.validate_log(log_path, allow_truncated=True)
        name = body.mission or mission.name
    else:
        name = check_name(body.mission, field="mission")
        mission = missions.load(name)
    run = runs.create(name, mission, body.source, body.speed, log_path)
    return run.public()


@router.get("", response_model=list[RunPublic])
def list_runs(runs: RunsDep) -> list[dict]:
    return [r.public() for r in runs.runs.values()]


@router.get("/{run_id}", response_model=RunPublic)
def get_run(run: RunDep) -> dict:
    return run.public()


@router.post("/{run_id}/control", response_model=RunPublic, dependencies=[Auth])
def control_run(body: ControlRequest, run: RunDep) -> dict:
    value = body.t_s if body.action == "seek" else body.speed
    run.control(body.action, value)
    return run.public()


@router.post("/{run_id}/landing-query", response_model=QueryResultPublic, dependencies=[Auth])
def landing_query(body: LandingQuery, run: RunDep) -> dict:
    return run.query(body.x, body.y, body.radius, body.emergency).to_dict()


@router.get("/{run_id}/circles", response_model=list[CirclePublic])
def list_circles(run: RunDep) -> list[dict]:
    return [c.public() for c in run.circles.values()]


@router.get("/{run_id}/circles/{circle_id}", response_model=CirclePublic)
def get_circle(circle_id: str, run: RunDep) -> dict:
    circle = run.circles.get(check_name(circle_id, field="circle_id"))
    if circle is None:
        raise NotFound(f"unknown circle id '{circle_id}' in run {run.id}")
    return circle.public()


@router.put("/{run_id}/circles/{circle_id}", response_model=CirclePublic, dependencies=[Auth])
def put_circle(circle_id: str, body: CirclePut, run: RunDep) -> dict:
    cid = check_name(circle_id, field="circle_id")
    return run.put_circle(cid, body.x, body.y, body.radius, body.emergency, body.label).public()


@router.delete("/{run_id}/circles/{circle_id}", status_code=status.HTTP_204_NO_CONTENT,
               dependencies=[Auth])
def delete_circle(circle_id: str, run: RunDep) -> None:
    run.delete_circle(check_name(circle_id, field="circle_id"))


@router.get("/{run_id}/behaviour", response_model=BehaviourPublic)
def get_behaviour(run: RunDep) -> dict:
    """State and history of a closed-loop run's landing behaviour (404 for other runs)."""
    return run.behaviour_state()


@router.post("/{run_id}/emergency", response_model=BehaviourPublic, dependencies=[Auth])
def command_emergency(body: EmergencyCommand, run: RunDep) -> dict:
    """Emergency landing now: 409 when the run has no landing behaviour or has ended."""
    run.command_emergency(body.reason)
    return run.behaviour_state()


@router.put("/{run_id}/target", response_model=BehaviourPublic, dependencies=[Auth])
def put_target(body: TargetPut, run: RunDep) -> dict:
    """Change the landing target circle; 422 when it leaves the terrain."""
    run.set_target(body.x, body.y, body.radius)
    return run.behaviour_state()
