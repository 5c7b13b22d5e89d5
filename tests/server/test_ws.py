"""WebSocket stream and ingest: every JSON message validates against GET /schemas/messages,
binary map and landing messages decode with navcore.link.unpack, a circle PUT during a run is
pushed, run_finished arrives; token and run checks close with 44xx codes; a client that stops
reading neither stalls the run nor the other clients."""

from __future__ import annotations

import base64
import json
import os
import socket
import struct
import time

import jsonschema
import numpy as np
import pytest

from navcore.detect import HAZARD, UNOBSERVED
from navcore.link import encode_depth_frame, pack, unpack
from navcore.sim.source import SimulatedFlight

from conftest import (API, AUTH, TINY, TINY_FRAMES, cell_index, decode, make_app, map_npy,
                      mission_of, parse_xy, rocks_of, run_to_end, serve, start_run, wait_run,
                      ws_close, ws_receive)

ITEMSIZE = {"int16": 2, "uint8": 1}


class Checker:
    """Validates each received message against the server's own message schemas."""

    def __init__(self, schemas: dict):
        self.validators = {k: jsonschema.Draft202012Validator(s) for k, s in schemas.items()}
        self.seen: dict[str, int] = {}

    def json(self, msg: dict) -> dict:
        assert msg.get("v") == 1, msg
        assert msg["type"] in self.validators, f"message type {msg['type']!r} has no schema"
        self.validators[msg["type"]].validate(msg)
        self.seen[msg["type"]] = self.seen.get(msg["type"], 0) + 1
        return msg

    def binary(self, data: bytes) -> tuple[dict, np.ndarray]:
        header, payload = unpack(data)
        assert header["type"] in ("map", "landing"), header
        self.json(header)
        dtype = {"int16": "<i2", "uint8": "u1"}[header["dtype"]]
        assert len(payload) == header["rows"] * header["cols"] * ITEMSIZE[header["dtype"]]
        array = np.frombuffer(payload, dtype).reshape(header["rows"], header["cols"])
        win = header["window"]
        if header["type"] == "map":
            assert win["start_row"] <= header["row0"]
            assert header["row0"] + header["rows"] <= win["start_row"] + win["size"]
            assert win["start_col"] <= header["col0"]
            assert header["col0"] + header["cols"] <= win["start_col"] + win["size"]
        else:
            assert (header["rows"], header["cols"]) == (win["size"], win["size"])
            assert set(np.unique(array).tolist()) <= {0, 1, 2, 3}
        return header, array


def receive(ws, checker: Checker, timeout: float = 10.0):
    """('json', msg) / ('binary', (header, array)), validated."""
    kind, value = decode(ws_receive(ws, timeout))
    assert kind != "close", f"closed with {value}"
    if kind == "json":
        return kind, checker.json(value)
    return kind, checker.binary(value)


def elevation_of(header: dict, q: np.ndarray) -> np.ndarray:
    return np.where(q == -32768, np.nan, q.astype(np.float64) * header["scale"] + header["offset"])


# =========================================================================== auth and ids
@pytest.mark.parametrize("query", ["", "?token=", "?token=wrong", "?token=T"])
def test_stream_without_right_token_closes_4401(client, query):
    run = run_to_end(client)
    code, reason = ws_close(client, f"{API}/runs/{run['id']}/stream{query}")
    assert code == 4401 and "token" in reason
    assert client.get(f"{API}/runs/{run['id']}").json()["counts"]["clients"] == 0


def test_stream_of_unknown_run_closes_4404(client):
    code, reason = ws_close(client, f"{API}/runs/nope/stream?token=t")
    assert code == 4404 and "nope" in reason


def test_ingest_checks_token_and_source(client):
    run = run_to_end(client)
    code, reason = ws_close(client, f"{API}/runs/{run['id']}/ingest?token=wrong")
    assert code == 4401 and "token" in reason
    code, reason = ws_close(client, f"{API}/runs/nope/ingest?token=t")
    assert code == 4404
    code, reason = ws_close(client, f"{API}/runs/{run['id']}/ingest?token=t")
    assert code == 4409 and "sim" in reason


def test_real_server_closes_wrong_token_with_4401(tmp_path):
    """Over a real server (uvicorn), a browser must see close code 4401 (the console stops
    reconnecting on it, frontend/js/stream.js), not a failed handshake."""
    from websockets.exceptions import ConnectionClosed, InvalidStatus
    from websockets.sync.client import connect

    app = make_app(tmp_path)
    with serve(app) as port:
        run = app.state.runs.create("tiny", app.state.missions.load("tiny"), "sim", 100.0)
        url = f"ws://127.0.0.1:{port}{API}/runs/{run.id}/stream?token=wrong"
        try:
            with connect(url, open_timeout=5) as ws:
                ws.recv(timeout=5)
            pytest.fail("the server kept a connection with a wrong token open")
        except InvalidStatus as err:
            pytest.fail(f"handshake rejected with HTTP {err.response.status_code}; "
                        "expected an accepted connection closed with code 4401")
        except ConnectionClosed as err:
            assert err.rcvd is not None and err.rcvd.code == 4401


# =========================================================================== stream
def test_stream_messages_validate_and_circle_is_pushed(client, message_schemas):
    checker = Checker(message_schemas)
    run = start_run(client, speed=3.0)
    rid = run["id"]
    got: list[tuple[str, object]] = []
    with client.websocket_connect(f"{API}/runs/{rid}/stream?token=t") as ws:
        kind, first = receive(ws, checker)
        assert kind == "json" and first["type"] == "snapshot"
        assert first["run"]["id"] == rid
        assert [e["kind"] for e in first["events"]][:1] == ["run_started"]
        circle_put = circle_deleted = finished_event = finished_status = False
        frames = []
        deadline = time.monotonic() + 30
        while not (finished_event and finished_status):
            assert time.monotonic() < deadline
            kind, msg = receive(ws, checker)
            got.append((kind, msg))
            if kind == "binary":
                continue
            if msg["type"] == "status":
                frames.append(msg["run"]["frame"])
                if msg["run"]["state"] == "running" and not circle_put:
                    r = client.put(f"{API}/runs/{rid}/circles/c1",
                                   json={"x": 6.0, "y": 6.0, "radius": 3.0, "label": "ws"},
                                   headers=AUTH)
                    assert r.status_code == 200
                    circle_put = True
                finished_status |= msg["run"]["state"] == "finished"
            elif msg["type"] == "circle":
                assert msg["circle"]["id"] == "c1"
                if msg["deleted"]:
                    circle_deleted = True
                else:
                    assert msg["circle"]["label"] == "ws" and msg["circle"]["radius"] == 3.0
                    assert msg["circle"]["result"]["radius"] == 3.0
                    if not circle_deleted:
                        assert client.delete(f"{API}/runs/{rid}/circles/c1",
                                             headers=AUTH).status_code == 204
            elif msg["type"] == "pose":
                assert len(msg["footprint"]) == 4
                for x, y in msg["footprint"]:
                    assert abs(x - msg["pose"]["x"]) < 10 and abs(y - msg["pose"]["y"]) < 10
            elif msg["type"] == "event":
                finished_event |= msg["kind"] == "run_finished"
    assert circle_put and circle_deleted
    assert frames == sorted(frames) and frames[-1] == TINY_FRAMES
    assert {"snapshot", "status", "pose", "map", "landing", "sites", "circle", "event"} \
        <= set(checker.seen), checker.seen
    binaries = [m[0]["type"] for k, m in got if k == "binary"]
    assert "map" in binaries and "landing" in binaries


def test_snapshot_of_finished_run_matches_rest(client, message_schemas):
    checker = Checker(message_schemas)
    run = run_to_end(client)
    rid = run["id"]
    elev, eh = map_npy(client, rid)
    label, _ = map_npy(client, rid, "landing")
    with client.websocket_connect(f"{API}/runs/{rid}/stream?token=t") as ws:
        _, snap = receive(ws, checker)
        assert snap["type"] == "snapshot"
        _, (mh, q) = receive(ws, checker)
        _, (lh, lab) = receive(ws, checker)
        _, sites = receive(ws, checker)
    rest = client.get(f"{API}/runs/{rid}").json()
    assert snap["run"]["state"] == "finished"
    assert {k: v for k, v in snap["run"].items() if k != "counts"} == \
        {k: v for k, v in rest.items() if k != "counts"}
    assert len(snap["trajectory"]) == TINY_FRAMES
    assert [e["kind"] for e in snap["events"]] == ["run_started", "run_finished"]
    assert snap["circles"] == []
    win = snap["window"]
    assert win["origin"] == pytest.approx(list(parse_xy(eh["x-map-origin"])), abs=1e-6)
    assert win["size"] == 128 and win["resolution"] == pytest.approx(0.1)
    # the first map message is the whole window, row 0 at the window's south edge
    assert (mh["type"], mh["row0"], mh["col0"], mh["rows"], mh["cols"]) == \
        ("map", win["start_row"], win["start_col"], 128, 128)
    decoded = elevation_of(mh, q)
    np.testing.assert_array_equal(np.isnan(decoded), np.isnan(elev))
    ok = np.isfinite(elev)
    assert np.abs(decoded[ok] - elev[ok]).max() <= mh["scale"] / 2 + 1e-6
    assert lh["type"] == "landing" and lh["t_ns"] == int(map_npy(client, rid, "landing")[1]
                                                             ["x-map-t-ns"])
    np.testing.assert_array_equal(lab, label)
    assert sites["type"] == "sites" and sites["t_ns"] == lh["t_ns"]


def test_landing_message_known_answer_rocks_are_hazards(client, message_schemas):
    """Located with the landing header's own window, each observed 0.2 m rock centre is
    HAZARD (0.1 m roughness limit)."""
    checker = Checker(message_schemas)
    run = run_to_end(client)
    with client.websocket_connect(f"{API}/runs/{run['id']}/stream?token=t") as ws:
        receive(ws, checker)
        _, (mh, q) = receive(ws, checker)
        _, (lh, lab) = receive(ws, checker)
    elev = elevation_of(mh, q)
    win = lh["window"]
    checked = []
    for x, y, _ in rocks_of(TINY):
        r, c = cell_index(x, y, tuple(win["origin"]), win["resolution"])
        re_, ce = cell_index(x, y, tuple(mh["window"]["origin"]), mh["window"]["resolution"])
        if 0 <= r < 128 and 0 <= c < 128 and lab[r, c] != UNOBSERVED and 0 <= re_ < 128 \
                and 0 <= ce < 128 and np.isfinite(elev[re_, ce]):
            checked.append(((float(round(x, 2)), float(round(y, 2))), int(lab[r, c])))
    assert len(checked) >= 3
    assert all(v == HAZARD for _, v in checked), \
        f"rock centre -> label with landing window origin {win['origin']}: {checked}"


def test_stalled_client_does_not_stall_run_or_others(tmp_path):
    """A client that stops reading (real sockets under uvicorn, small send buffer) while a run
    proceeds: the run finishes, another client receives everything, and the stalled client,
    once it reads again, gets the current state with superseded messages coalesced and every
    event exactly once."""
    from websockets.sync.client import connect

    app = make_app(tmp_path, map_rate_hz=50)  # a map region with every frame
    raw = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    with serve(app, sndbuf=4096) as port, raw:
        run = app.state.runs.create("long", app.state.missions.load("long"), "sim", 10.0)
        frames_total = run.frames_total
        # the stalled client: handshake on a raw socket with a tiny receive buffer, never read
        raw.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        raw.connect(("127.0.0.1", port))
        key = base64.b64encode(os.urandom(16)).decode()
        raw.sendall((f"GET {API}/runs/{run.id}/stream?token=t HTTP/1.1\r\nHost: 127.0.0.1\r\n"
                     "Upgrade: websocket\r\nConnection: Upgrade\r\n"
                     f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n").encode())
        fast = {"status": 0, "finished": False, "binary": 0}
        with connect(f"ws://127.0.0.1:{port}{API}/runs/{run.id}/stream?token=t",
                     max_size=None, open_timeout=5) as ws:
            deadline = time.monotonic() + 60
            while not fast["finished"]:
                assert time.monotonic() < deadline, fast
                m = ws.recv(timeout=20)
                if isinstance(m, bytes):
                    fast["binary"] += 1
                    continue
                d = json.loads(m)
                fast["status"] += d["type"] == "status"
                fast["finished"] |= d["type"] == "event" and d["kind"] == "run_finished"
        assert run.state == "finished" and run.frame_index == frames_total
        assert fast["status"] > frames_total // 2, fast
        # now read what the stalled client was sent, until it has caught up
        raw.settimeout(0.5)
        data = b""
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline:
            try:
                chunk = raw.recv(1 << 20)
            except socket.timeout:
                chunk = None
            if chunk == b"":
                break
            data += chunk or b""
            texts = [json.loads(p) for op, p in _ws_frames(data.partition(b"\r\n\r\n")[2])
                     if op == 1]
            if any(t["type"] == "event" and t["kind"] == "run_finished" for t in texts) and \
                    any(t["type"] == "status" and t["run"]["state"] == "finished" for t in texts):
                break
    head, _, body = data.partition(b"\r\n\r\n")
    assert head.startswith(b"HTTP/1.1 101")
    messages = _ws_frames(body)
    texts = [json.loads(p) for op, p in messages if op == 1]
    assert texts[0]["type"] == "snapshot"
    statuses = [t for t in texts if t["type"] == "status"]
    events = [t["kind"] for t in texts if t["type"] == "event"]
    assert events.count("run_finished") == 1
    assert statuses[-1]["run"]["state"] == "finished"
    assert statuses[-1]["run"]["frame"] == frames_total
    print(f"statuses: fast client {fast['status']}, stalled client {len(statuses)}")
    assert len(statuses) < fast["status"], "the stalled client was sent every status"


def _ws_frames(buf: bytes) -> list[tuple[int, bytes]]:
    """(opcode, payload) of the unmasked server frames in `buf` (complete frames only)."""
    out = []
    while len(buf) >= 2:
        op, n, i = buf[0] & 15, buf[1] & 127, 2
        if n >= 126:
            i = 4 if n == 126 else 10
            if len(buf) < i:
                break
            n = struct.unpack(">H" if n == 126 else ">Q", buf[2:i])[0]
        if len(buf) < i + n:
            break
        out.append((op, buf[i:i + n]))
        buf = buf[i + n:]
    return out


# =========================================================================== ingest
def test_ingest_reports_bad_frames_and_ends_run(client):
    run = start_run(client, source="live", speed=100.0)
    rid = run["id"]
    frame = next(SimulatedFlight(mission_of(TINY)).depth_frames())
    good = encode_depth_frame(frame)
    header, payload = unpack(good)
    bad = {
        "garbage": (b"\x00\x00\x00\x05{}{}{", "malformed"),
        "short payload": (pack(header, payload[:-2]), "payload"),
        "wrong type": (pack({**header, "type": "map"}, payload), "type"),
        "bad pose": (pack({**header, "T_world_camera": [0.0] * 15}, payload), "T_world_camera"),
    }
    with client.websocket_connect(f"{API}/runs/{rid}/ingest?token=t") as ws:
        for label, (data, word) in bad.items():
            ws.send_bytes(data)
            kind, msg = decode(ws_receive(ws))
            assert kind == "json" and msg["type"] == "error" and msg["v"] == 1, label
            assert word in msg["message"], (label, msg)
        assert client.get(f"{API}/runs/{rid}").json()["frame"] == 0
        ws.send_bytes(good)
        wait_run(client, rid, ("running",), pred=lambda r: r["frame"] == 1)
        ws.send_text(json.dumps({"type": "end"}))
    end = wait_run(client, rid)
    assert end["state"] == "finished" and end["frame"] == 1
    assert end["health"]["frames_dropped"] == 0
