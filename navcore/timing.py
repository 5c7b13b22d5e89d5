"""Per-stage wall-clock timings for summaries and benchmarks."""

from __future__ import annotations

import time
from collections import defaultdict
from contextlib import contextmanager

import numpy as np


class StageTimer:
    """Collects durations [ms] per stage name; `clock` [s] is wall time by default
    (time.process_time for CPU time in benchmarks)."""

    def __init__(self, clock=time.perf_counter):
        self.samples: dict[str, list[float]] = defaultdict(list)
        self.clock = clock

    @contextmanager
    def stage(self, name: str):
        t0 = self.clock()
        try:
            yield
        finally:
            self.samples[name].append((self.clock() - t0) * 1e3)

    def summary(self) -> dict[str, dict[str, float]]:
        """Per stage: calls, total, mean, p50 and max [ms]."""
        out = {}
        for name, v in self.samples.items():
            a = np.asarray(v)
            out[name] = {"calls": int(a.size), "total_ms": round(float(a.sum()), 3),
                         "mean_ms": round(float(a.mean()), 3),
                         "p50_ms": round(float(np.median(a)), 3),
                         "max_ms": round(float(a.max()), 3)}
        return out
