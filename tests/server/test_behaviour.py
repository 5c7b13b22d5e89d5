"""Closed-loop landing runs: a sim run of a mission with a `landing` block flies the landing
behaviour; its decisions become run events (WebSocket, log); the operator can command an
emergency, change the target and read the behaviour's state and history."""

from __future__ import annotations

from conftest import API, AUTH, start_run, wait_log_closed, wait_run

from navcore import logio


def test_closed_loop_run_lands_and_records_its_decisions(client, app):
    run = start_run(client, mission="land_target", speed=50)
    done = wait_run(client, run["id"], timeout=60)
    assert done["state"] == "finished"
    b = client.get(f"{API}/runs/{run['id']}/behaviour").json()
    assert (b["state"], b["case"], b["end"]) == ("landed", "target", "touchdown")
    kinds = [e["kind"] for e in b["events"]]
    assert kinds[0] == "query" and "survey" in kinds and kinds[-1] == "touchdown"
    target = b["target"]
    touchdown = b["events"][-1]["data"]
    assert (touchdown["x"] - target["x"]) ** 2 + (touchdown["y"] - target["y"]) ** 2 \
        <= target["radius"] ** 2
    # every decision is a run event, and in the log's /events channel
    wait_log_closed(client, done["log"])
    logged = [e.kind for e in logio.iter_events(app.state.settings.logs_dir / done["log"])]
    assert [k for k in logged if k.startswith("behaviour.")] == [f"behaviour.{k}" for k in kinds]


def test_stereo_closed_loop_run_lands_from_the_real_chain(client):
    """missions/land_target_stereo: the server's closed loop flies the stereo chain (rendered
    images, IMU, LRF, VIO, BA, SGM) and still lands in the target circle."""
    run = start_run(client, mission="land_target_stereo", speed=100)
    done = wait_run(client, run["id"], timeout=240)
    assert done["state"] == "finished"
    b = client.get(f"{API}/runs/{run['id']}/behaviour").json()
    assert (b["state"], b["case"], b["end"]) == ("landed", "target", "touchdown")
    target, touchdown = b["target"], b["events"][-1]["data"]
    assert (touchdown["x"] - target["x"]) ** 2 + (touchdown["y"] - target["y"]) ** 2 \
        <= target["radius"] ** 2
    assert done["counts"]["points_fused"] > 0


def test_operator_emergency_lands_at_once_with_its_criteria(client):
    run = start_run(client, mission="land_target", speed=2)
    wait_run(client, run["id"], states=("running",), pred=lambda r: r["frame"] >= 3)
    r = client.post(f"{API}/runs/{run['id']}/emergency", json={"reason": "test"}, headers=AUTH)
    assert r.status_code == 200, r.text
    client.post(f"{API}/runs/{run['id']}/control", json={"action": "speed", "speed": 50},
                headers=AUTH)
    wait_run(client, run["id"], timeout=60)
    b = client.get(f"{API}/runs/{run['id']}/behaviour").json()
    assert b["case"] == "emergency" and b["state"] == "landed"
    emergency = next(e for e in b["events"] if e["kind"] == "emergency")
    assert "test" in emergency["message"] and isinstance(emergency["data"]["failed"], list)


def test_target_outside_the_world_is_422_and_changes_nothing(client):
    run = start_run(client, mission="land_fallback", speed=1)
    wait_run(client, run["id"], states=("running",))
    before = client.get(f"{API}/runs/{run['id']}/behaviour").json()["target"]
    r = client.put(f"{API}/runs/{run['id']}/target", json={"x": 500, "y": 1, "radius": 2},
                   headers=AUTH)
    assert r.status_code == 422 and r.json()["field"] == "target"
    assert client.get(f"{API}/runs/{run['id']}/behaviour").json()["target"] == before
    ok = client.put(f"{API}/runs/{run['id']}/target", json={"x": 10, "y": 10, "radius": 2},
                    headers=AUTH)
    assert ok.status_code == 200
    seek = client.post(f"{API}/runs/{run['id']}/control", json={"action": "seek", "t_s": 1},
                       headers=AUTH)
    assert seek.status_code == 409 and "closed-loop" in seek.json()["detail"]


def test_behaviour_commands_need_a_behaviour_and_an_active_run(client):
    plain = start_run(client, mission="tiny", speed=100)
    assert client.get(f"{API}/runs/{plain['id']}/behaviour").status_code == 404
    r = client.post(f"{API}/runs/{plain['id']}/emergency", json={}, headers=AUTH)
    assert r.status_code == 409 and "no landing behaviour" in r.json()["detail"]
    landed = start_run(client, mission="land_emergency", speed=100)
    wait_run(client, landed["id"], timeout=60)
    r = client.post(f"{API}/runs/{landed['id']}/emergency", json={}, headers=AUTH)
    assert r.status_code == 409 and "ended" in r.json()["detail"]
    assert client.post(f"{API}/runs/{landed['id']}/emergency", json={}).status_code == 401
