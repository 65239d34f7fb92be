"""The in-process reference engine: a whole scenario integrated with numpy, no ROS graph.

It is the oracle the distributed runtime is tested against, and the engine for sweeps:
``simulate(s, a=..., b=...)`` runs many sensitivities of one scenario at once, and
``simulate_batch(scenarios)`` any runs that share their array shapes (:func:`batch_key`),
vectorised across runs and vehicles. It models the same channel (``model.channel``), the same
disturbances and the same faults (``model.faults``: channel faults after the receivers'
validation, OVM fallback while the leader is stale, the timeout policy for dead vehicles) as the
world node, so a lockstep ROS run equals it step for step; and each run of a batch equals the
same run done alone, bit for bit.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from platoon_ros.model.batch import Batch, batch_key, group, typed
from platoon_ros.model.errors import ScenarioError
from platoon_ros.model.fleet_schedule import source_of
from platoon_ros.model.kernel import StepKernel, run_batch
from platoon_ros.model.platoon import Platoon
from platoon_ros.model.spec import Scenario

__all__ = ["BatchResult", "Batches", "RunResult", "batch_key", "find_collisions", "group", "simulate", "simulate_batch"]


@dataclass
class RunResult:
    """Histories have shape (steps + 1, runs, count); ``acceleration[j]`` is applied from j to j + 1."""

    scenario: Any  # the scenario as given: a resolved mapping or a spec.Scenario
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


def simulate(s: Scenario | Mapping[str, Any], a: Any = None, b: Any = None) -> RunResult:
    """Integrate a resolved scenario. ``a`` and ``b`` (arrays of equal length R) sweep the sensitivities."""
    sc = typed(s)
    own = sc.model.params
    a_arr = np.atleast_1d(np.asarray(own.get("a", 0.0) if a is None else a, dtype=float))
    b_arr = np.atleast_1d(np.asarray(own.get("b", 0.0) if b is None else b, dtype=float))
    a_arr, b_arr = np.broadcast_arrays(a_arr, b_arr)
    sweep = {k: v for k, v in (("a", a_arr), ("b", b_arr)) if k in own}
    batch = Batch([sc], np.zeros(a_arr.size, dtype=int), sweep)
    sumo = None
    if sc.world.engine == "sumo":  # SUMO advances the state (platoon_ros.sumo)
        from platoon_ros.errors import InputError
        from platoon_ros.sumo.world import SumoWorld

        if a_arr.size != 1:
            raise InputError("world.engine sumo: one run at a time (no sweeps of a, b)")
        sumo = SumoWorld(sc, gui=sc.world.gui)
    try:
        kernel = _run(batch, sumo)
    finally:
        if sumo is not None:
            sumo.close()
    p = kernel.p
    time = np.arange(p.steps + 1) * p.dt
    return RunResult(
        s, time, kernel.position, kernel.velocity, kernel.acceleration, find_collisions(kernel.position, p), sumo
    )


@dataclass
class BatchResult:
    """The runs of one batch: ``run(r)`` is ``simulate(scenarios[r])``, bit for bit, as views of
    the batch's (steps + 1, runs, count) histories (no copies)."""

    scenarios: list[Any]  # as given
    platoons: list[Platoon]
    time: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray

    def __len__(self) -> int:
        return len(self.scenarios)

    def run(self, r: int) -> RunResult:
        """Run ``r`` alone, with its collisions (run index 0, as ``simulate`` gives them)."""
        scenario = self.scenarios[r]  # an IndexError past the end, as a list gives
        r %= len(self)
        sl = slice(r, r + 1)
        position = self.position[:, sl]
        return RunResult(
            scenario,
            self.time,
            position,
            self.velocity[:, sl],
            self.acceleration[:, sl],
            find_collisions(position, self.platoons[r]),
        )


def simulate_batch(scenarios: Sequence[Scenario | Mapping[str, Any]]) -> BatchResult | Batches:
    """Integrate resolved scenarios; ``run(r)`` is ``simulate(scenarios[r])``, bit for bit. Runs
    sharing their array shapes (one :func:`batch_key`) go into one batch: every controller
    parameter, V's parameters, the initial perturbation, the leader's profile, delays, jitter,
    loss, seeds, faults, disturbances, dynamics and the ring's length may differ per run. Runs of
    other shapes form other batches (:func:`group`); a SUMO-world run is simulated alone."""
    scenarios = list(scenarios)
    if not scenarios:
        raise ScenarioError("simulate_batch: no scenarios")
    typed_runs = [typed(s) for s in scenarios]
    members = group(typed_runs)
    if len(members) == 1 and typed_runs[0].world.engine != "sumo":
        return _one_batch(scenarios, typed_runs)
    parts: list[Any] = []
    where: dict[int, tuple[int, int]] = {}
    for m in members:
        if typed_runs[m[0]].world.engine == "sumo":
            for i in m:
                where[i] = (len(parts), 0)
                parts.append(simulate(scenarios[i]))
            continue
        for k, i in enumerate(m):
            where[i] = (len(parts), k)
        parts.append(_one_batch([scenarios[i] for i in m], [typed_runs[i] for i in m]))
    return Batches(scenarios, parts, where)


def _one_batch(scenarios: list[Any], typed_runs: list[Scenario]) -> BatchResult:
    batch = Batch(typed_runs)
    kernel = _run(batch)
    time = np.arange(batch.steps + 1) * batch.dt
    return BatchResult(scenarios, batch.platoons, time, kernel.position, kernel.velocity, kernel.acceleration)


@dataclass
class Batches:
    """Runs of several batches (several :func:`batch_key`): ``run(r)`` is scenario r's RunResult."""

    scenarios: list[Any]
    parts: list[Any]  # BatchResult of a batch, or RunResult of a run simulated alone
    where: dict[int, tuple[int, int]]  # scenario index -> (part, run within it)

    def __len__(self) -> int:
        return len(self.scenarios)

    def run(self, r: int) -> RunResult:
        scenario = self.scenarios[r]  # an IndexError past the end, as a list gives
        part, k = self.where[r % len(self)]
        one = self.parts[part].run(k)
        one.scenario = scenario
        return one


def _run(batch: Batch, sumo: Any = None) -> StepKernel:
    kernel = StepKernel(batch, world_engine=sumo)
    p, params = batch.fleet_platoon()
    source: Any = source_of(p, params, batch.runs)  # a Fleet, or one per segment of a controller schedule
    if sumo is not None:
        from platoon_ros.sumo.sensed import SensedFleet

        source = SensedFleet(source, sumo)
    run_batch(kernel, source)
    return kernel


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
