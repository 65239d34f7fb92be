"""The safe delay: the largest link delay at which a scenario's platoon never collides, by simulation.

A collision is a headway below the vehicle length at any step of the run (README
"Conventions"). The channel works in whole steps (d = round(tau / dt)), so the search is a
bisection over integers d in [0, max_steps] on the reference engine, vectorised: every
sensitivity whose bisection probes the same d runs in one ``engine.simulate`` call.
The bisection assumes collisions are monotone in the delay (a collision at d implies one at
every d' > d); ``scan_collisions`` checks that on a grid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from platoon_ros import engine
from platoon_ros.model.platoon import headways
from platoon_ros.model.spec import Scenario

LINK_KEYS = {"leader": "leader", "predecessor": "predecessor"}


@dataclass(frozen=True)
class SafeDelay:
    """Per sensitivity: the largest safe delay in steps and seconds.

    ``steps`` is -1 when the platoon collides even without delay, and ``max_steps`` with
    ``bounded=False`` when no collision happened up to the search bound.
    """

    a: np.ndarray
    b: np.ndarray
    link: str
    dt: float
    steps: np.ndarray
    max_steps: int
    min_headway_safe: np.ndarray  # min headway over the run at the safe delay
    min_headway_above: np.ndarray  # ... at one step more (NaN when unbounded)

    @property
    def seconds(self) -> np.ndarray:
        return np.where(self.steps >= 0, self.steps * self.dt, np.nan)

    @property
    def bounded(self) -> np.ndarray:
        return self.steps < self.max_steps

    def as_dict(self) -> dict:
        return {
            "link": self.link,
            "dt": self.dt,
            "max_steps": self.max_steps,
            "a": self.a.tolist(),
            "b": self.b.tolist(),
            "steps": self.steps.tolist(),
            "seconds": [None if math.isnan(x) else x for x in self.seconds.tolist()],
            "bounded": self.bounded.tolist(),
            "min_headway_safe": self.min_headway_safe.tolist(),
            "min_headway_above": [None if math.isnan(x) else x for x in self.min_headway_above.tolist()],
        }


def with_delay(s: Scenario, link: str, delay: float, model: str | None = None) -> Scenario:
    """A copy of the resolved scenario with ``network.<link>.delay`` (and optionally model.type) set."""
    key = LINK_KEYS[link]
    network = replace(s.network, **{key: replace(getattr(s.network, key), delay=float(delay))})
    return replace(s, network=network, model=s.model if model is None else replace(s.model, type=model))


def min_headways(s: Scenario, a, b, link: str, steps: int, model: str | None = None) -> np.ndarray:
    """Smallest headway over the whole run for each (a, b), with the link delayed by ``steps``."""
    r = engine.simulate(with_delay(s, link, steps * s.simulation.dt, model), a=a, b=b)
    ring = s.road.length if s.road.ring else None
    return np.nanmin(headways(r.position, ring), axis=(0, 2))


def safe_delay(
    s: Scenario, a, b=None, link: str = "leader", max_steps: int = 300, model: str | None = None
) -> SafeDelay:
    """Bisection on the delay in steps for every (a, b): no collision at ``steps``, one at ``steps + 1``.

    ``model`` replaces the scenario's model.type (the initial condition and road stay the scenario's).
    """
    a = np.atleast_1d(np.asarray(a, dtype=float))
    b = np.atleast_1d(np.asarray(s.model.params.get("b", 0.0) if b is None else b, dtype=float))
    a, b = (x.copy() for x in np.broadcast_arrays(a, b))
    length = s.vehicles.length
    dt = s.simulation.dt
    h0 = min_headways(s, a, b, link, 0, model)
    hmax = min_headways(s, a, b, link, max_steps, model)
    # lo: largest delay known safe (-1: collides without delay); hi: smallest known to collide
    lo = np.where(h0 < length, -1, np.where(hmax >= length, max_steps, 0))
    hi = np.where(hmax >= length, max_steps + 1, max_steps)
    h_lo = np.where(hmax >= length, hmax, h0)
    h_hi = np.where(hmax < length, hmax, np.nan)
    active = (lo >= 0) & (hi - lo > 1)
    while active.any():
        mid = (lo + hi) // 2
        for d in np.unique(mid[active]):
            idx = np.nonzero(active & (mid == d))[0]
            h = min_headways(s, a[idx], b[idx], link, int(d), model)
            safe = h >= length
            lo[idx[safe]] = d
            h_lo[idx[safe]] = h[safe]
            hi[idx[~safe]] = d
            h_hi[idx[~safe]] = h[~safe]
        active = (lo >= 0) & (hi - lo > 1)
    return SafeDelay(a, b, link, dt, lo, max_steps, h_lo, h_hi)


def scan_collisions(s: Scenario, a, b, link: str, steps) -> np.ndarray:
    """Boolean (len(steps), len(a)): a collision at each delay of a grid (for checking monotonicity)."""
    a = np.atleast_1d(np.asarray(a, dtype=float))
    b = np.broadcast_to(np.asarray(b, dtype=float), a.shape)
    return np.array([min_headways(s, a, b, link, int(d)) < s.vehicles.length for d in steps])
