"""Missions (YAML files in missions/) and logs (.mcap files in logs/) on disk.

Names are checked before any path is built: a name is a plain file stem, never a path.
"""

from __future__ import annotations

import os
import re
import tempfile
from pathlib import Path

import yaml

from navcore import logio
from navcore.config import Mission, mission_from_dict
from navcore.errors import InvalidInput, MissionError
from server.runs import Conflict, NotFound

NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_-]{0,63}$")
LOG_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,95}\.mcap$")


def check_name(name: str, pattern: re.Pattern = NAME, field: str = "name") -> str:
    """`name` if it is a plain file name (letters, digits, '_', '-'), else InvalidInput."""
    if not isinstance(name, str) or not pattern.fullmatch(name) or ".." in name:
        raise InvalidInput(field, name, f"must match {pattern.pattern} (no paths)")
    return name


def _description(text: str) -> str:
    """The first line of the mission's leading comment block."""
    for line in text.splitlines():
        line = line.strip()
        if line.startswith("#"):
            return line.lstrip("#").strip()
        if line:
            break
    return ""


class MissionStore:
    """CRUD over missions/<name>.yaml, validated by navcore's mission model."""

    def __init__(self, root: Path):
        self.root = root

    def path(self, name: str) -> Path:
        return self.root / f"{check_name(name)}.yaml"

    def parse(self, name: str, text: str) -> Mission:
        """Validate YAML text as a mission; MissionError lists each bad field."""
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as err:
            raise MissionError(name, [f"<yaml>: {err}"]) from None
        return mission_from_dict(data, name, str(self.root))

    def list(self) -> list[dict]:
        if not self.root.is_dir():
            return []
        return [self.summary(p.stem) for p in sorted(self.root.glob("*.yaml")) if NAME.fullmatch(p.stem)]

    def summary(self, name: str) -> dict:
        text = self.text(name)
        try:
            m = self.parse(name, text)
            return {"name": name, "description": _description(text), "depth": m.depth,
                    "terrain": "dem" if m.terrain.dem else "generated", "valid": True, "error": None}
        except MissionError as err:
            return {"name": name, "description": _description(text), "depth": "unknown",
                    "terrain": "generated", "valid": False, "error": str(err)}

    def text(self, name: str) -> str:
        p = self.path(name)
        if not p.is_file():
            raise NotFound(f"unknown mission '{name}'")
        return p.read_text()

    def get(self, name: str) -> dict:
        out = self.summary(name)
        out["yaml"] = self.text(name)
        out["mission"] = self.load(name).model_dump(mode="json") if out["valid"] else None
        return out

    def load(self, name: str) -> Mission:
        return self.parse(name, self.text(name))

    def create(self, name: str, text: str) -> dict:
        p = self.path(name)
        if p.exists():
            raise Conflict(f"mission '{name}' exists; use PUT to change it")
        self.parse(name, text)
        self._write(p, text)
        return self.get(name)

    def update(self, name: str, text: str) -> dict:
        p = self.path(name)
        if not p.is_file():
            raise NotFound(f"unknown mission '{name}'")
        self.parse(name, text)
        self._write(p, text)
        return self.get(name)

    def delete(self, name: str) -> None:
        p = self.path(name)
        if not p.is_file():
            raise NotFound(f"unknown mission '{name}'")
        p.unlink()

    def _write(self, path: Path, text: str) -> None:
        """Atomic write: a crash leaves the old file or the new one, never half of one."""
        self.root.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=self.root, suffix=".tmp")
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, path)


class LogStore:
    """logs/*.mcap: list, locate, and accept uploads only once they validate as mcap."""

    def __init__(self, root: Path, max_bytes: int):
        self.root = root
        self.max_bytes = max_bytes

    def path(self, name: str) -> Path:
        p = self.root / check_name(name, LOG_NAME)
        if not p.is_file():
            raise NotFound(f"unknown log '{name}'")
        return p

    def list(self) -> list[dict]:
        if not self.root.is_dir():
            return []
        return [self.info(p) for p in sorted(self.root.glob("*.mcap")) if LOG_NAME.fullmatch(p.name)]

    def info(self, p: Path) -> dict:
        out = {"name": p.name, "size_bytes": p.stat().st_size, "messages": None,
               "channels": None, "start_ns": None, "end_ns": None, "error": None}
        try:
            summary = logio.validate_log(p, allow_truncated=True)
            out.update({k: summary.get(k) for k in ("messages", "channels", "start_ns", "end_ns")})
            if summary.get("truncated"):
                out["error"] = "truncated (the run did not close it): readable up to its last chunk"
        except Exception as err:  # noqa: BLE001 - a log being written or damaged
            out["error"] = str(err)
        return out

    async def receive(self, name: str, chunks) -> dict:
        """Store an upload streamed as `chunks` (async iterator of bytes) under `name`,
        after checking its size and validating it (CRCs included); else nothing is kept."""
        check_name(name, LOG_NAME)
        dest = self.root / name
        if dest.exists():
            raise Conflict(f"log '{name}' exists")
        self.root.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=self.root, suffix=".upload")
        size = 0
        try:
            with os.fdopen(fd, "wb") as f:
                async for chunk in chunks:
                    size += len(chunk)
                    if size > self.max_bytes:
                        raise InvalidInput("file", f"{size}+ bytes",
                                           f"larger than the upload limit of {self.max_bytes} bytes")
                    f.write(chunk)
            try:
                logio.validate_log(Path(tmp))
            except logio.LogError as err:
                raise InvalidInput("file", name, f"not a valid mcap log: {err.reason}") from None
            os.replace(tmp, dest)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
        return self.info(dest)
