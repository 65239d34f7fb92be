"""The in-process reference engine: a whole scenario integrated with numpy, no ROS graph.

It is the oracle the distributed runtime is tested against, and the engine for sweeps:
``simulate(s, a=..., b=...)`` runs many sensitivities at once, vectorised across runs
and vehicles. It models the same channel (``model.channel``), the same disturbances and
the same faults (``model.faults``: channel faults after the receivers' validation, OVM
fallback while the leader is stale, the timeout policy for dead vehicles) as the world
node, so a lockstep ROS run equals it step for step.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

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
        )


def simulate(s: Scenario, a=None, b=None) -> RunResult:
    """Integrate a resolved scenario. ``a`` and ``b`` (arrays of equal length R) sweep the sensitivities."""
    p = Platoon.from_scenario(s)
    a_arr = np.atleast_1d(np.asarray(p.a if a is None else a, dtype=float))
    b_arr = np.atleast_1d(np.asarray(p.b if b is None else b, dtype=float))
    a_arr, b_arr = np.broadcast_arrays(a_arr, b_arr)
    kernel = StepKernel(s, runs=a_arr.size)
    params: dict = dict(p.params or {})
    params.update((k, v) for k, v in (("a", a_arr), ("b", b_arr)) if k in params)
    run_batch(kernel, Fleet(p, params, a_arr.size))
    time = np.arange(p.steps + 1) * p.dt
    return RunResult(
        s, time, kernel.position, kernel.velocity, kernel.acceleration, find_collisions(kernel.position, p)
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
