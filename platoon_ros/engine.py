"""The in-process reference engine: a whole scenario integrated with numpy, no ROS graph.

It is the oracle the distributed runtime is tested against, and the engine for sweeps:
``simulate(s, a=..., b=...)`` runs many sensitivities at once, vectorised across runs
and vehicles. It models the same channel (``model.channel``), the same disturbances and
the same faults (``model.faults``: channel faults after the receivers' validation, OVM
fallback while the leader is stale, the timeout policy for dead vehicles) as the world
node, so a lockstep ROS run equals it step for step.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from platoon_ros.model import spec
from platoon_ros.model.fleet import Fleet
from platoon_ros.model.kernel import StepKernel, run_batch
from platoon_ros.model.platoon import Platoon
from platoon_ros.model.spec import Scenario


@dataclass
class RunResult:
    """Histories have shape (steps + 1, runs, count); ``acceleration[j]`` is applied from j to j + 1."""

    scenario: Scenario
    time: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    collisions: list[tuple[int, int, int, float]] = field(default_factory=list)  # (run, step, vehicle, headway)
    world: Any = None  # world.engine sumo: the SumoWorld (its cut-in events and traffic)

    def run(self, r: int = 0) -> RunResult:
        """One run of a sweep, keeping the (steps + 1, 1, count) shape."""
        sl = slice(r, r + 1)
        return RunResult(
            self.scenario,
            self.time,
            self.position[:, sl],
            self.velocity[:, sl],
            self.acceleration[:, sl],
            [c for c in self.collisions if c[0] == r],
            self.world,
        )


def simulate(s: Scenario, a=None, b=None) -> RunResult:
    """Integrate a resolved scenario. ``a`` and ``b`` (arrays of equal length R) sweep the sensitivities."""
    p = Platoon.from_scenario(s)
    a_arr = np.atleast_1d(np.asarray(p.a if a is None else a, dtype=float))
    b_arr = np.atleast_1d(np.asarray(p.b if b is None else b, dtype=float))
    a_arr, b_arr = np.broadcast_arrays(a_arr, b_arr)
    params: dict = dict(p.params or {})
    params.update((k, v) for k, v in (("a", a_arr), ("b", b_arr)) if k in params)
    source: Any = Fleet(p, params, a_arr.size)
    sumo = None
    if s.world.engine == "sumo":  # SUMO advances the state (platoon_ros.sumo)
        from platoon_ros.errors import InputError
        from platoon_ros.sumo.sensed import SensedFleet
        from platoon_ros.sumo.world import SumoWorld

        if a_arr.size != 1:
            raise InputError("world.engine sumo: one run at a time (no sweeps of a, b)")
        sumo = SumoWorld(s, gui=s.world.gui)
        source = SensedFleet(source, sumo)
    kernel = StepKernel(s, runs=a_arr.size, world_engine=sumo)
    try:
        run_batch(kernel, source)
    finally:
        if sumo is not None:
            sumo.close()
    time = np.arange(p.steps + 1) * p.dt
    return RunResult(
        s, time, kernel.position, kernel.velocity, kernel.acceleration, find_collisions(kernel.position, p), sumo
    )


def find_collisions(
    position: np.ndarray, p: Platoon, block_elements: int = 1 << 17
) -> list[tuple[int, int, int, float]]:
    """(run, step, vehicle, headway) wherever a headway first drops below the vehicle length.

    One entry per episode: a vehicle that stays too close is reported once until it recovers.
    Works through the history in blocks of steps that stay in cache (``block_elements`` values).
    """
    per_step = max(1, int(np.prod(position.shape[1:])))
    block = max(1, block_elements // per_step)
    out = []
    previous = None  # "below" at the last step of the block before
    h = np.empty((min(block, position.shape[0]),) + position.shape[1:])
    for first in range(0, position.shape[0], block):
        chunk = position[first : first + block]
        hb = h[: chunk.shape[0]]
        _headways_into(chunk, p.ring_length, hb)
        below = hb < p.vehicle_length  # NaN (open-road leader) compares False
        if below.any():
            starts = below.copy()
            starts[1:] &= ~below[:-1]
            if previous is not None:
                starts[0] &= ~previous
            for step, run, k in zip(*np.nonzero(starts)):
                out.append((int(run), first + int(step), int(k) + 1, float(hb[step, run, k])))
        previous = below[-1]
    out.sort(key=lambda c: (c[0], c[1], c[2]))
    return out


def _headways_into(position: np.ndarray, ring_length: float | None, out: np.ndarray) -> None:
    """``out[...] = platoon.headways(position, ring_length)``, the same values, computed as one
    contiguous shifted subtraction (the wrapped-around leader column is then overwritten)."""
    xf, hf = np.ascontiguousarray(position).reshape(-1), out.reshape(-1)
    np.subtract(xf[1:], xf[:-1], out=hf[:-1])
    if ring_length is None:
        out[..., -1] = np.nan
    else:
        np.subtract(position[..., 0] + ring_length, position[..., -1], out=out[..., -1])


# --- STAND-IN for the batched engine (issue 15) -------------------------------------------------
# The engine engineer's vectorised ``simulate_batch`` replaces everything below at merge; this
# stand-in has the same contract (one BatchResult, ``len()``, ``run(r)`` bit-equal to
# ``simulate`` of scenario r alone) but vectorises only over ``model.a`` / ``model.b``, as
# ``simulate`` does: scenarios that differ in anything else are simulated one group at a time.

_VECTOR_KEYS = ("a", "b")  # model keys simulate() takes as arrays


def batch_key(s: Scenario) -> str:
    """Scenarios with equal keys go into one ``simulate`` call (everything but model.a, model.b)."""
    model = {k: v for k, v in s.model.params.items() if k not in _VECTOR_KEYS}
    # repr of the frozen tree: every field, floats exactly; the params mapping in its sorted order
    return repr((dataclasses.replace(s, model=spec.Model(s.model.type, {})), sorted(model.items())))


@dataclass
class BatchResult:
    """Runs of several scenarios: ``run(r)`` is scenario r's RunResult, shape (steps + 1, 1, count)."""

    scenarios: list[Scenario]
    _groups: list = field(default_factory=list)  # (RunResult of a group, its scenario indices)
    _where: dict = field(default_factory=dict)  # scenario index -> (group, run within it)

    def __len__(self) -> int:
        return len(self.scenarios)

    def run(self, r: int) -> RunResult:
        g, k = self._where[r]
        one = self._groups[g][0].run(k)
        one.scenario = self.scenarios[r]
        return one


def simulate_batch(scenarios: Iterable[Scenario | Mapping[str, Any]]) -> BatchResult:
    """Integrate resolved scenarios (typed, or resolved mappings); each run equals ``simulate`` of that
    scenario alone, bit for bit."""
    out = BatchResult([s if isinstance(s, Scenario) else Scenario.from_dict(s) for s in scenarios])
    groups: dict[str, list[int]] = {}
    for i, s in enumerate(out.scenarios):
        groups.setdefault(batch_key(s), []).append(i)
    for members in groups.values():
        base = out.scenarios[members[0]]
        a = [out.scenarios[i].model.params.get("a", 0.0) for i in members]
        b = [out.scenarios[i].model.params.get("b", 0.0) for i in members]
        out._groups.append((simulate(base, a=a, b=b), members))
        for k, i in enumerate(members):
            out._where[i] = (len(out._groups) - 1, k)
    return out
