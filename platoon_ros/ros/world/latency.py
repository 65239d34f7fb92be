"""Command latency: for every command the world takes, its arrival (when the world takes it)
minus the publication of the state it answers (the vehicle's ego state of that step). The run
summary and the bag's ``custom_data`` report its p50, p99 and max with the held count."""

from __future__ import annotations

import numpy as np


class CommandLatency:
    """Latencies in seconds, one per command taken; at most ``capacity`` (steps + 1) x N are kept
    (the size of the kernel's command history, so memory is bounded as the run's is; pages are
    touched only as commands come)."""

    def __init__(self, capacity: int) -> None:
        self.values = np.empty(max(int(capacity), 0))
        self.count = 0

    def add(self, seconds: float) -> None:
        if self.count < self.values.size:
            self.values[self.count] = seconds
            self.count += 1

    def summary(self) -> dict[str, float | int | None]:
        """``count`` and ``p50_ms``, ``p99_ms``, ``max_ms`` (numpy's linear percentiles; None
        without a command)."""
        if not self.count:
            return {"count": 0, "p50_ms": None, "p99_ms": None, "max_ms": None}
        v = self.values[: self.count] * 1e3
        p50, p99 = np.percentile(v, [50, 99])
        return {"count": self.count, "p50_ms": float(p50), "p99_ms": float(p99), "max_ms": float(v.max())}

    def custom_data(self) -> dict[str, str]:
        """The bag's ``custom_data`` keys (strings; milliseconds with microsecond digits, "" without a command)."""
        stats = self.summary()
        out = {"command_latency_count": str(stats["count"])}
        for key in ("p50", "p99", "max"):
            value = stats[f"{key}_ms"]
            out[f"command_latency_{key}_ms"] = "" if value is None else f"{value:.3f}"
        return out
