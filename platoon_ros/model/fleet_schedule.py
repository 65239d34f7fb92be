"""The engine's acceleration source for a platoon whose vehicles switch controllers (``model.schedule``).

One :class:`~platoon_ros.model.fleet.Fleet` per stretch of steps with one configuration (the fleet
groups change at a switch step); at a switch the controller memory moves on to the next Fleet for
every vehicle that keeps its law, and starts at 0 for the vehicles that switch.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from platoon_ros.model import schedule
from platoon_ros.model.fleet import Fleet
from platoon_ros.model.platoon import Platoon


def source_of(p: Platoon, params: dict[str, Any], runs: int) -> Fleet | ScheduledFleet:
    """The Fleet of ``p``, or a :class:`ScheduledFleet` when some vehicle switches."""
    return ScheduledFleet(p, params, runs) if p.switches else Fleet(p, params, runs)


class ScheduledFleet:
    """A Fleet per segment of ``schedule.segments(p)``, each driving the steps of its segment."""

    def __init__(self, p: Platoon, params: dict[str, Any], runs: int):
        self.p = p
        parts = schedule.segments(p)
        self.starts = [k for k, _ in parts]
        self.fleets = [Fleet(q, params, runs) for _, q in parts]
        self.fields = frozenset().union(*(f.fields for f in self.fleets))
        self._j = 0  # the step of the next call
        self._at = 0  # the segment now driving

    def commands(self, *args: Any) -> None:
        """``Fleet.commands`` of the segment step j belongs to (called once per step, in order)."""
        j, at = self._j, self._at
        self._j += 1
        if at + 1 < len(self.starts) and j == self.starts[at + 1]:
            _hand_over(self.fleets[at], self.fleets[at + 1], schedule.switching_at(self.p, j))
            self.fleets[at].release()
            at = self._at = at + 1
        self.fleets[at].commands(*args)

    def release(self) -> None:
        for f in self.fleets:
            f.release()


def _hand_over(old: Fleet, new: Fleet, switching: list[int]) -> None:
    """The memory of ``old`` carried into ``new``: the scenario's law (every column), its fallback and
    ring closure as they are; an override group's memory per vehicle, where the vehicle ran the same
    law in ``old`` and does not switch now (else 0)."""
    for role in ("law", "fallback", "closure"):
        if old.memory.get(role):
            new.memory[role] = {m: np.array(a, dtype=float) for m, a in old.memory[role].items()}
    fresh = {vid - 1 for vid in switching}
    for g in new.groups:
        for suffix, cols in (("", g.cols), (":fallback", g.cols), (":closure", g.cols[-1:])):
            role = g.role + suffix
            carried: dict[str, np.ndarray] = {}
            for h in old.groups:
                held = old.memory.get(h.role + suffix)
                if h.law.name != g.law.name or not held:
                    continue
                old_cols = h.cols if suffix != ":closure" else h.cols[-1:]
                for pos, c in enumerate(cols.tolist()):
                    if c in fresh or c not in old_cols.tolist():
                        continue
                    src = old_cols.tolist().index(c)
                    for m, a in held.items():
                        a = np.broadcast_to(a, (old.runs, len(old_cols)))
                        out = carried.setdefault(m, np.zeros((new.runs, len(cols))))
                        out[:, pos] = a[:, src]
            if carried:
                new.memory[role] = carried
