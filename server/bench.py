"""Server benchmarks: `python -m server.bench` prints one JSON object per line.

- ws_latency: N WebSocket clients on one run at 5 map updates/s; end-to-end latency from the
  pipeline's publication (t_pub_ns in each map header) to receipt by the client.
- stalled_client: the pipeline's frame rate at full speed with and without one client that
  never reads.
- landing_query: POST landing-query round trips on a 512 x 512 map, timed at the HTTP client.
The server runs as a real uvicorn process on a free port.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import socket
import time

import httpx
import numpy as np

from navcore.link import unpack
from server.process import ServerProcess as _Server

TOKEN = "bench-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}

BENCH_MISSION = """\
# Benchmark flight: a long straight line over rocks, 512 x 512 map at 6 cm.
name: bench
terrain:
  size: [60.0, 30.0]
  resolution: 0.02
  plane: {slope_deg: 5.0}
  rocks: {density: 0.15, sfd: {d_min: 0.12, d_max: 0.6, exponent: 2.0}}
  seed: 5
flight:
  waypoints: [[3.0, 15.0, 5.5], [57.0, 15.0, 5.5]]
  speed: 1.0
  frame_rate: 2.0
map: {layers: 3, resolution: 0.06, size: 512}
detector: {roughness_max: 0.05}
"""


def _emit(name: str, value: float, unit: str, **extra) -> None:
    print(json.dumps({"name": name, "value": round(value, 3), "unit": unit, **extra}), flush=True)


class ServerProcess(_Server):
    """The server with the benchmark mission; `start_run` and `run` over HTTP."""

    def __init__(self, map_rate_hz: float = 5.0):
        super().__init__({"bench": BENCH_MISSION}, TOKEN, {"LANDING_MAP_RATE_HZ": str(map_rate_hz)})

    def start_run(self, speed: float) -> str:
        r = httpx.post(f"{self.url}/api/v1/runs", json={"mission": "bench", "speed": speed},
                       headers=AUTH, timeout=30)
        r.raise_for_status()
        return r.json()["id"]

    def run(self, run_id: str) -> dict:
        return httpx.get(f"{self.url}/api/v1/runs/{run_id}", timeout=10).json()


async def _client(url: str, seconds: float, latencies: list[float], spans: list[float]) -> int:
    import websockets

    received = 0
    first = last = None
    async with websockets.connect(url, max_size=None) as ws:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                msg = await asyncio.wait_for(ws.recv(), timeout=max(end - time.monotonic(), 0.01))
            except asyncio.TimeoutError:
                break
            now = time.time_ns()
            if isinstance(msg, bytes):
                header, _ = unpack(msg)
                if header.get("type") == "map" and header.get("t_pub_ns"):
                    latencies.append((now - header["t_pub_ns"]) / 1e6)
                    first, last = first or now, now
                received += 1
    if first and last > first:
        spans.append((last - first) / 1e9)
    return received


def bench_ws_latency(clients: int, seconds: float) -> None:
    # 2 frames/s x 2.5 = 5 frames/s; the map rate limit above it, so each frame's update goes out
    srv = ServerProcess(map_rate_hz=10.0)
    try:
        run_id = srv.start_run(speed=2.5)
        url = f"ws://127.0.0.1:{srv.port}/api/v1/runs/{run_id}/stream?token={TOKEN}"
        latencies: list[float] = []
        spans: list[float] = []

        async def main():
            return await asyncio.gather(*[_client(url, seconds, latencies, spans)
                                          for _ in range(clients)])

        counts = asyncio.run(main())
        a = np.asarray(latencies)
        _emit("ws_map_latency_p99", float(np.percentile(a, 99)), "ms", clients=clients,
              p50=round(float(np.percentile(a, 50)), 2), max=round(float(a.max()), 2),
              map_messages=int(a.size), messages_per_client=int(np.mean(counts)),
              map_rate_per_client=round((a.size / clients - 1) / float(np.mean(spans)), 2))
    finally:
        srv.close()


def _stalled_socket(port: int, path: str) -> socket.socket:
    """A WebSocket client that completes the handshake and never reads again."""
    s = socket.create_connection(("127.0.0.1", port))
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    key = "dGhlIHNhbXBsZSBub25jZQ=="
    s.sendall((f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n"
               f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
               "Sec-WebSocket-Version: 13\r\n\r\n").encode())
    return s


def _throughput(srv: ServerProcess, run_id: str) -> float:
    """Frames per second a run at full speed processes, from its start to its end."""
    t0 = time.monotonic()
    while (run := srv.run(run_id))["state"] in ("starting", "running"):
        time.sleep(0.2)
    return run["frame"] / (time.monotonic() - t0)


def bench_stalled(repeat: int = 2) -> None:
    """Throughput of the same full-speed flight, alternately without and with a client that
    never reads (interleaved, `repeat` times each, to average out machine noise)."""
    srv = ServerProcess(map_rate_hz=5.0)
    try:
        base, stalled_rates = [], []
        for _ in range(repeat):
            base.append(_throughput(srv, srv.start_run(speed=100.0)))
            run_id = srv.start_run(speed=100.0)
            stalled = _stalled_socket(srv.port, f"/api/v1/runs/{run_id}/stream?token={TOKEN}")
            stalled_rates.append(_throughput(srv, run_id))
            stalled.close()
        b, w = float(np.mean(base)), float(np.mean(stalled_rates))
        _emit("pipeline_rate_change_with_stalled_client", (w - b) / b * 100, "%",
              frames_per_s=round(b, 2), frames_per_s_with_stalled=round(w, 2),
              runs=[round(x, 2) for x in base], runs_stalled=[round(x, 2) for x in stalled_rates])
    finally:
        srv.close()


def bench_query(n: int) -> None:
    srv = ServerProcess()
    try:
        run_id = srv.start_run(speed=4.0)
        while srv.run(run_id)["frame"] < 30:
            time.sleep(0.5)
        times = []
        with httpx.Client(timeout=10) as client:
            for k in range(n):
                body = {"x": 6.0 + (k % 10), "y": 15.0, "radius": 3.0}
                t0 = time.perf_counter()
                r = client.post(f"{srv.url}/api/v1/runs/{run_id}/landing-query", json=body,
                                headers=AUTH)
                times.append((time.perf_counter() - t0) * 1e3)
                r.raise_for_status()
        a = np.asarray(times)
        _emit("landing_query_p50", float(np.percentile(a, 50)), "ms", p99=round(float(np.percentile(a, 99)), 2),
              max=round(float(a.max()), 2), queries=n, map="512x512", while_flying=True)
    finally:
        srv.close()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="server.bench", description=__doc__)
    p.add_argument("--clients", type=int, default=20)
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--queries", type=int, default=50)
    p.add_argument("--only", choices=["ws", "stalled", "query"])
    args = p.parse_args(argv)
    if args.only in (None, "ws"):
        bench_ws_latency(args.clients, args.seconds)
    if args.only in (None, "stalled"):
        bench_stalled()
    if args.only in (None, "query"):
        bench_query(args.queries)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
