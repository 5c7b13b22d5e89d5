"""Fan-out from a run's worker thread to WebSocket clients.

Each client owns a `Subscriber`: events queue up (never dropped; a client that lets
`max_events` pile up is disconnected), while state messages (status, pose, landing, sites,
circles) are only marked dirty and map updates only grow a dirty region, so a slow client
skips superseded frames and is sent the current state when it catches up. The publisher
never blocks and never waits for a client.
"""

from __future__ import annotations

import asyncio
import threading
from collections import deque
from dataclasses import dataclass, field


@dataclass
class Batch:
    """What a client has pending: events in order, dirty kinds, a map region and the
    publication time [ns] of the newest change of each kind."""

    events: list[dict] = field(default_factory=list)
    kinds: set[str] = field(default_factory=set)
    map_box: tuple[int, int, int, int] | None = None  # global finest rows [r0, r1), cols [c0, c1)
    t_pub_ns: dict[str, int] = field(default_factory=dict)


class Subscriber:
    """Pending output of one client; `offer_*` / `mark*` are thread-safe and non-blocking."""

    def __init__(self, loop: asyncio.AbstractEventLoop, max_events: int = 1000):
        self._loop = loop
        self._lock = threading.Lock()
        self._wake = asyncio.Event()
        self._events: deque[dict] = deque()
        self._kinds: set[str] = set()
        self._box: tuple[int, int, int, int] | None = None
        self._t_pub: dict[str, int] = {}
        self.max_events = max_events
        self.overflowed = False
        self.closed = False

    def _notify(self) -> None:
        try:
            self._loop.call_soon_threadsafe(self._wake.set)
        except RuntimeError:  # the client's loop is gone
            self.closed = True

    def offer_event(self, event: dict) -> None:
        with self._lock:
            if len(self._events) >= self.max_events:
                self.overflowed = True
            else:
                self._events.append(event)
        self._notify()

    def mark(self, kind: str, t_pub_ns: int) -> None:
        with self._lock:
            self._kinds.add(kind)
            self._t_pub[kind] = t_pub_ns
        self._notify()

    def mark_map(self, box: tuple[int, int, int, int], t_pub_ns: int) -> None:
        with self._lock:
            self._box = box if self._box is None else _union(self._box, box)
            self._t_pub["map"] = t_pub_ns
        self._notify()

    async def take(self) -> Batch:
        """Wait for pending output and take all of it."""
        await self._wake.wait()
        with self._lock:
            self._wake.clear()
            batch = Batch(list(self._events), set(self._kinds), self._box, dict(self._t_pub))
            self._events.clear()
            self._kinds.clear()
            self._box = None
            self._t_pub.clear()
        return batch


class Hub:
    """The set of subscribers of one run."""

    def __init__(self):
        self._lock = threading.Lock()
        self._subs: set[Subscriber] = set()

    def add(self, sub: Subscriber) -> None:
        with self._lock:
            self._subs.add(sub)

    def remove(self, sub: Subscriber) -> None:
        with self._lock:
            self._subs.discard(sub)

    def __len__(self) -> int:
        return len(self._subs)

    def _each(self) -> list[Subscriber]:
        with self._lock:
            return [s for s in self._subs if not s.closed]

    def event(self, event: dict) -> None:
        for s in self._each():
            s.offer_event(event)

    def mark(self, kind: str, t_pub_ns: int) -> None:
        for s in self._each():
            s.mark(kind, t_pub_ns)

    def mark_map(self, box: tuple[int, int, int, int], t_pub_ns: int) -> None:
        for s in self._each():
            s.mark_map(box, t_pub_ns)


def _union(a: tuple[int, int, int, int], b: tuple[int, int, int, int]) -> tuple[int, int, int, int]:
    return min(a[0], b[0]), max(a[1], b[1]), min(a[2], b[2]), max(a[3], b[3])
