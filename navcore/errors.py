"""Named errors; every message names the offending field and its value."""

from __future__ import annotations


class NavcoreError(Exception):
    """Base class of all errors navcore raises on purpose."""


class InvalidInput(NavcoreError, ValueError):
    """A value given by the user is out of range or malformed."""

    def __init__(self, field: str, value: object, reason: str):
        self.field = field
        self.value = value
        self.reason = reason
        super().__init__(f"{field}: {reason} (got {value!r})")


class MissionError(NavcoreError):
    """A mission file cannot be read or does not validate."""

    def __init__(self, path: str, problems: list[str]):
        self.path = path
        self.problems = problems
        lines = "\n".join(f"  - {p}" for p in problems)
        super().__init__(f"invalid mission {path}:\n{lines}")


class DemError(NavcoreError):
    """A DEM file is missing, unreadable or holds invalid heights."""

    def __init__(self, path: str, reason: str):
        self.path = path
        self.reason = reason
        super().__init__(f"terrain.dem: {reason} (got {path!r})")
