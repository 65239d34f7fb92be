"""The ring's equilibrium of a (mixed) platoon: every vehicle at one speed v*, the headways summing
to L (``model.linear_platoon`` holds the platoon, the open road's equilibrium and the Jacobian).

Each law's gap at a speed is found on the law itself. A law may accept a whole interval of gaps at
one speed (FollowerStopper beyond dx_3 commands v_des whatever its gap: at v = v_des every gap above
dx_3 is an equilibrium): when no common speed closes the ring with every law's single gap, the
speed is that law's free speed and its gap takes what the other laws leave of L
(:func:`free_interval`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from platoon_ros.model.controllers.base import Controller
from platoon_ros.model.linear_platoon import MixedEquilibrium, MixedPlatoon, _equilibrium, _newton
from platoon_ros.model.linear_solve import EquilibriumError, bracket_root, continue_in_delay

ZERO = 1e-12  # m/s^2: a command this small is 0 (a law that ignores its gap gives exact zeros)


def _spaced(pl: MixedPlatoon, law: Controller, k: dict[str, float]) -> Any:
    """f(h (B,), v (B,)): ``law``'s command with every vehicle h apart at speed v (the last follower,
    which sees uniform spacing ahead on every source)."""
    one = MixedPlatoon([(law, k)] * pl.n, pl.V, None, pl.dt, vehicle_length=pl.vehicle_length)

    def f(h: np.ndarray, v: np.ndarray) -> np.ndarray:
        h, v = np.broadcast_arrays(np.asarray(h, dtype=float), np.asarray(v, dtype=float))
        x = h[:, None] * np.arange(1, pl.n + 1)[None, :]
        mem = np.zeros((h.size, len(one.memory)))
        return np.asarray(one.residual(x, v[:, None], mem, np.zeros(pl.n))[:, 0])

    return f


def _uniform_gap(pl: MixedPlatoon, law: Controller, k: dict[str, float], v: float, centre: float) -> float:
    """The spacing h at which ``law`` commands 0 with every vehicle h apart at speed v (a guess)."""
    f = _spaced(pl, law, k)
    return bracket_root(lambda h: f(h, np.full(h.size, v)), centre, 1e-3, f"gap of {law.name} at {v:g} m/s")


def free_interval(
    pl: MixedPlatoon, law: Controller, k: dict[str, float], v: float, centre: float
) -> tuple[float, float] | None:
    """The headways [lo, hi] (hi may be inf) at which ``law`` commands 0 at speed v, when that set
    is an interval around ``centre`` rather than a point; None otherwise."""
    f = _spaced(pl, law, k)
    grid = centre * 2.0 ** np.linspace(-4.0, 6.0, 401)
    zero = np.abs(f(grid, np.full(grid.size, v))) <= ZERO
    j = int(np.argmin(np.abs(grid - centre)))
    if not (zero[j] and (zero[max(j - 1, 0)] or zero[min(j + 1, grid.size - 1)])):
        return None
    lo_i, hi_i = j, j
    while lo_i > 0 and zero[lo_i - 1]:
        lo_i -= 1
    while hi_i < grid.size - 1 and zero[hi_i + 1]:
        hi_i += 1

    def edge(inside: float, outside: float) -> float:  # bisection on "commands 0"
        for _ in range(60):
            mid = 0.5 * (inside + outside)
            if abs(float(f(np.array([mid]), np.array([v]))[0])) <= ZERO:
                inside = mid
            else:
                outside = mid
        return inside

    lo = float(grid[0]) if lo_i == 0 else edge(float(grid[lo_i]), float(grid[lo_i - 1]))
    hi = math.inf if hi_i == grid.size - 1 else edge(float(grid[hi_i]), float(grid[hi_i + 1]))
    return lo, hi


def _at_gap(f: Any, gap: float) -> Any:
    """v (B,) -> f(gap, v): the command against the speed at one spacing."""
    return lambda w: f(np.full(w.size, gap), w)


def _free_ring(pl: MixedPlatoon, L: float, guess: float) -> tuple[np.ndarray, float]:
    """A ring closed by a law whose gap is free at its free speed: at that speed every other law's
    gap is its own, and the free vehicles share what is left of L (each within its interval)."""
    n = pl.n
    keys = [(type(m.law), tuple(sorted(m.k.items()))) for m in pl.members]
    for key in dict.fromkeys(keys):
        law, k = next((m.law, m.k) for m, c in zip(pl.members, keys) if c == key)
        f = _spaced(pl, law, k)
        for probe in (L / n, 0.5 * L):
            try:
                v = bracket_root(_at_gap(f, probe), guess, 1e-3, "free speed")
            except EquilibriumError:
                continue
            span = free_interval(pl, law, k, v, probe)
            if span is None:
                continue
            free = np.array([c == key for c in keys])
            gaps = np.empty(n)
            try:
                for i in np.nonzero(~free)[0]:
                    gaps[i] = _uniform_gap(pl, pl.members[i].law, pl.members[i].k, v, L / n)
            except EquilibriumError:
                continue
            share = (L - gaps[~free].sum()) / free.sum()
            if span[0] < share < span[1]:
                gaps[free] = share
                x = np.concatenate([[0.0], np.cumsum(gaps[:-1])])  # x_{i+1} - x_i = gaps[i]
                return x + L - x[-1], v
    raise EquilibriumError("no common speed at which every vehicle's law commands 0 with the ring's headways")


def ring_equilibrium(pl: MixedPlatoon, tau: np.ndarray) -> MixedEquilibrium:
    """Everyone at v*, headways h_i with sum L; a guess from each law's uniform gap at v, then Newton
    on (x_1..x_{N-1}, v, memory) with x_N = L fixed, continued in the delay from 0."""
    n, L = pl.n, float(pl.L or 0.0)
    lead = pl.members[0]
    guess = float(np.asarray(pl.V(np.array([L / n])), dtype=float)[0])
    v0 = _ring_speed(pl, lead.law, lead.k, L / n, guess if math.isfinite(guess) else 0.0)
    if pl.homogeneous:
        x = L / n * np.arange(1, n + 1, dtype=float)
        v = v0
    else:

        def gaps_at(v: float) -> np.ndarray:
            cache: dict[tuple[Any, ...], float] = {}
            out = np.empty(n)
            for i, m in enumerate(pl.members):
                key = (type(m.law), tuple(sorted(m.k.items())))
                if key not in cache:
                    cache[key] = _uniform_gap(pl, m.law, m.k, v, L / n)
                out[i] = cache[key]
            return out

        def total(v: float) -> float:
            try:
                return float(gaps_at(v).sum() - L)
            except EquilibriumError:
                return math.nan

        try:
            v = _scalar_root(total, v0)
            gaps = gaps_at(v)
            gaps *= L / gaps.sum()
            x = np.concatenate([[0.0], np.cumsum(gaps[:-1])])  # x_{i+1} - x_i = gaps[i]
            x += L - x[-1]
        except EquilibriumError:  # a law whose gap is an interval at its free speed closes the ring
            x, v = _free_ring(pl, L, v0)
    M = len(pl.memory)

    def solve(z: np.ndarray, f: float) -> tuple[np.ndarray, bool]:  # z: x_1..x_{N-1}, v, memory
        t = f * tau

        def g(Z: np.ndarray) -> np.ndarray:
            X = np.concatenate([Z[:, : n - 1], np.full((Z.shape[0], 1), x[-1])], axis=1)
            return pl.residual(X, Z[:, n - 1 : n], Z[:, n:], t)

        return _newton(g, z)

    z = continue_in_delay(solve, np.concatenate([x[:-1], [v], np.zeros(M)]), tau, 1.0)
    x = np.append(z[: n - 1], x[-1])
    return _equilibrium(pl, x, float(z[n - 1]), z[n:], tau)


def _ring_speed(pl: MixedPlatoon, law: Controller, k: dict[str, float], h: float, centre: float) -> float:
    one = MixedPlatoon([(law, k)] * pl.n, pl.V, None, pl.dt, vehicle_length=pl.vehicle_length)
    x = h * np.arange(1, pl.n + 1, dtype=float)

    def f(v: np.ndarray) -> np.ndarray:
        X = np.repeat(x[None, :], v.size, axis=0)
        return one.residual(X, v[:, None], np.zeros((v.size, len(one.memory))), np.zeros(pl.n))[:, 0]

    return bracket_root(f, centre, 1e-3, f"speed on the uniform ring (h = {h:g} m)")


def _scalar_root(f: Any, centre: float) -> float:
    """A root of a scalar f near ``centre``: expanding steps until the sign changes, then Brent."""
    from scipy import optimize

    f0 = f(centre)
    if f0 == 0.0:
        return centre
    for k in range(-12, 12):
        for side in (1.0, -1.0):
            other = centre + side * 2.0**k
            fo = f(other)
            if math.isfinite(f0) and math.isfinite(fo) and f0 * fo < 0:
                lo, hi = sorted((centre, other))
                return float(optimize.brentq(f, lo, hi, xtol=1e-13, maxiter=200))
    raise EquilibriumError("no common speed at which every vehicle's law commands 0 with the ring's headways")


__all__ = ["ring_equilibrium", "free_interval"]
