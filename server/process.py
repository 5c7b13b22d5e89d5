"""A real ground-station server in a child process (uvicorn on a free port), for the
benchmarks and the end-to-end tests."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parent.parent


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class ServerProcess:
    """`python -m server` with its own missions (name -> YAML text) and logs folders.

    Use as a context manager; `url` and `port` once started; `env` adds LANDING_* settings.
    """

    def __init__(self, missions: dict[str, str], token: str, env: dict[str, str] | None = None,
                 root: Path | None = None, timeout_s: float = 60.0):
        self._tmp = None if root else tempfile.TemporaryDirectory()
        self.root = Path(root or self._tmp.name)
        self.missions_dir = self.root / "missions"
        self.missions_dir.mkdir(parents=True, exist_ok=True)
        for name, text in missions.items():
            (self.missions_dir / f"{name}.yaml").write_text(text)
        self.logs_dir = self.root / "logs"
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        full_env = {**os.environ, "LANDING_API_TOKEN": token,
                    "LANDING_MISSIONS_DIR": str(self.missions_dir),
                    "LANDING_LOGS_DIR": str(self.logs_dir), "LANDING_DEMO_MISSION": "",
                    "LANDING_VIEWER_PORT": "0", **(env or {})}
        self.proc = subprocess.Popen([sys.executable, "-m", "server", "--port", str(self.port)],
                                     cwd=ROOT, env=full_env, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT)
        self._wait(timeout_s)

    def _wait(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                break
            try:
                if httpx.get(f"{self.url}/api/v1/health", timeout=1).status_code == 200:
                    return
            except httpx.HTTPError:
                time.sleep(0.2)
        output = self.close()
        raise RuntimeError(f"server did not start: {output[-2000:]}")

    def close(self) -> str:
        """Stop the server (gracefully: runs close their logs); returns its output."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
        output = self.proc.stdout.read().decode(errors="replace") if self.proc.stdout else ""
        if self._tmp is not None:
            self._tmp.cleanup()
        return output

    def __enter__(self) -> "ServerProcess":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
