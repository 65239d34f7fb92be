"""The paper's laws as terms, their linearisation and their (delayed, relative) equilibria: the first
half of ``model.stability`` (see that module for the method; it re-exports every name here).

Every control law of ``model.control`` is a sum of *terms* s [V(g) - v_r] where the perceived gap
g = (x_k(t - tau_k) + offset - x_r) / m is measured from a sender k's delivered position (delayed by
its link's delay). Vehicles are indexed 0..N-1 (the leader is N - 1).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from platoon_ros.errors import InputError, PlatoonError

LINKS = ("leader", "predecessor")
# The paper's laws, whose terms are written out here (model.linear analyses any controller).
MODELS = ("ovm", "povm", "tovm", "fovm")


@dataclass(frozen=True)
class Terms:
    """The control terms of a platoon: term t is s[t] [V((x_k(t - tau) + offset - x_r) / m) - v_r].

    ``link[t]`` names the channel link the sender's broadcast travels on: "leader" for the
    leader's broadcasts, "predecessor" for everyone else's (README "The channel model").
    """

    count: int
    ring: bool
    receiver: np.ndarray
    sender: np.ndarray
    sensitivity: np.ndarray
    divisor: np.ndarray
    offset: np.ndarray
    link: tuple[str, ...]

    @property
    def damping(self) -> np.ndarray:
        """c_r = sum of the sensitivities of vehicle r's terms (the coefficient of -v_r)."""
        c = np.zeros(self.count)
        np.add.at(c, self.receiver, self.sensitivity)
        return c

    def gaps(self, position: np.ndarray, velocity: float, delay: dict[str, float]) -> np.ndarray:
        """Perceived gaps g_t at a relative equilibrium moving at ``velocity`` (delayed senders v tau behind)."""
        tau = np.array([delay.get(lk, 0.0) for lk in self.link])
        gap = (position[self.sender] - velocity * tau + self.offset - position[self.receiver]) / self.divisor
        return np.asarray(gap, dtype=float)


def platoon_terms(model: str, a: float, b: float, count: int, ring: bool, ring_length: float = 0.0) -> Terms:
    """The terms of ``model`` exactly as ``model.control`` and the engine apply them.

    Followers 1..N-1 use the model's law; the ring leader follows vehicle 1 by OVM with
    sensitivity a (ovm, povm) or a + b (tovm), fovm wraps; the open-road leader is an input.
    """
    if model not in MODELS:
        raise InputError(f"unknown model {model!r}")
    n = count
    L = ring_length if ring else 0.0
    rows: list[tuple[int, int, float, float, float]] = []
    for r in range(n - 1):  # follower r = vehicle r + 1
        i = r + 1
        if model in ("ovm", "tovm", "fovm"):
            rows.append((r, r + 1, a, 1.0, 0.0))
        if model == "povm":
            rows.append((r, n - 1, a, float(n - i), 0.0))
        if model == "tovm":
            rows.append((r, n - 1, b, float(n - i), 0.0))
        if model == "fovm":
            if i + 2 <= n:
                rows.append((r, r + 2, b, 2.0, 0.0))
            elif ring:
                rows.append((r, 0, b, 2.0, L))
            else:  # open road: vehicle N-1 uses (2 x_pred - x - x) / 2 = x_pred - x
                rows.append((r, n - 1, b, 1.0, 0.0))
    if ring:
        r = n - 1
        if model in ("ovm", "povm"):
            rows.append((r, 0, a, 1.0, L))
        elif model == "tovm":
            rows.append((r, 0, a + b, 1.0, L))
        else:
            rows.append((r, 0, a, 1.0, L))
            rows.append((r, 1, b, 2.0, L))
    arr = np.array(rows, dtype=float)
    sender = arr[:, 1].astype(int)
    return Terms(
        count=n,
        ring=ring,
        receiver=arr[:, 0].astype(int),
        sender=sender,
        sensitivity=arr[:, 2],
        divisor=arr[:, 3],
        offset=arr[:, 4],
        link=tuple("leader" if k == n - 1 else "predecessor" for k in sender),
    )


@dataclass
class Linearisation:
    """y'' = K0 y + sum_link K[link] y(t - delay[link]) - diag(c) y' about an equilibrium.

    Matrices are N x N over all vehicles; on the open road only the follower rows are
    dynamic (the leader's row is zero and its column is the input).
    """

    terms: Terms
    K0: np.ndarray
    K: dict[str, np.ndarray]
    damping: np.ndarray
    delay: dict[str, float]
    slope: np.ndarray  # V'(g_t) per term
    equilibrium: Equilibrium | None = None

    @property
    def n_state(self) -> int:
        """Number of vehicles whose state is dynamic (N on the ring, N - 1 on the open road)."""
        return self.terms.count if self.terms.ring else self.terms.count - 1

    def total_stiffness(self) -> np.ndarray:
        """K0 + sum K[link]: the stiffness with every delay set to zero."""
        out = self.K0.copy()
        for m in self.K.values():
            out = out + m
        return out


def linearise(
    terms: Terms, slope: Any, delay: dict[str, float] | None = None, equilibrium: Equilibrium | None = None
) -> Linearisation:
    """The linearisation for per-term slopes V'(g_t) (a scalar applies to every term)."""
    delay = {lk: float(v) for lk, v in (delay or {}).items() if v > 0.0}
    n = terms.count
    slope = np.broadcast_to(np.asarray(slope, dtype=float), terms.sensitivity.shape).copy()
    gain = terms.sensitivity * slope / terms.divisor
    K0 = np.zeros((n, n))
    K = {lk: np.zeros((n, n)) for lk in delay}
    for t in range(len(gain)):
        r, k, lk = terms.receiver[t], terms.sender[t], terms.link[t]
        K0[r, r] -= gain[t]
        (K[lk] if lk in K else K0)[r, k] += gain[t]
    return Linearisation(terms, K0, K, terms.damping, delay, slope, equilibrium)


# --------------------------------------------------------------------------- equilibria


@dataclass(frozen=True)
class Equilibrium:
    """A relative equilibrium: every vehicle at ``velocity``, positions at t = 0 (leader at 0 on the open road)."""

    position: np.ndarray
    velocity: float
    headway: np.ndarray  # x_{i+1} - x_i (ring leader: x_1 + L - x_N; open-road leader: NaN)
    gap: np.ndarray  # perceived gap per term
    slope: np.ndarray  # V'(gap) per term


def _residual(
    terms: Terms, V: Any, position: np.ndarray, velocity: float, delay: dict[str, float]
) -> tuple[np.ndarray, np.ndarray]:
    g = terms.gaps(position, velocity, delay)
    f = np.zeros(terms.count)
    np.add.at(f, terms.receiver, terms.sensitivity * (V(g) - velocity))
    return f, g


def _jacobian(
    terms: Terms, V: Any, position: np.ndarray, velocity: float, delay: dict[str, float], g: np.ndarray
) -> np.ndarray:
    """d residual / d (positions, velocity) at gaps g."""
    n = terms.count
    gain = terms.sensitivity * V.derivative(g) / terms.divisor
    tau = np.array([delay.get(lk, 0.0) for lk in terms.link])
    J = np.zeros((n, n + 1))
    np.add.at(J, (terms.receiver, terms.sender), gain)
    np.add.at(J, (terms.receiver, terms.receiver), -gain)
    np.add.at(J[:, n], terms.receiver, -gain * tau - terms.sensitivity)
    return J


def _newton(
    terms: Terms,
    V: Any,
    position: np.ndarray,
    velocity: float,
    delay: dict[str, float],
    free: np.ndarray,
    fixed_velocity: bool,
    tol: float = 1e-12,
    max_iter: int = 60,
) -> tuple[np.ndarray, float, bool]:
    """Newton on the residual over the unknown positions (and velocity on the ring)."""
    n = terms.count
    x = position.copy()
    v = float(velocity)
    for _ in range(max_iter):
        f, g = _residual(terms, V, x, v, delay)
        rows = np.arange(n - 1) if not terms.ring else np.arange(n)
        if np.max(np.abs(f[rows])) < tol:
            return x, v, True
        J = _jacobian(terms, V, x, v, delay, g)
        cols = list(free) + ([] if fixed_velocity else [n])
        step = np.linalg.lstsq(J[np.ix_(rows, cols)], -f[rows], rcond=None)[0]
        x[free] += step[: len(free)]
        if not fixed_velocity:
            v += step[-1]
    f, _ = _residual(terms, V, x, v, delay)
    return x, v, bool(np.max(np.abs(f[rows])) < 1e-9)


class EquilibriumError(PlatoonError):
    """No relative equilibrium was found (one-line message)."""


def equilibrium(
    terms: Terms,
    V: Any,
    delay: dict[str, float] | None = None,
    *,
    ring_length: float | None = None,
    leader_velocity: float | None = None,
    continuation_steps: int = 8,
) -> Equilibrium:
    """The relative equilibrium under the given link delays, by Newton continued in the delay from 0.

    Ring: N vehicles on length L, common velocity unknown (at zero delay: h = L/N, v = V(h)).
    Open road: the leader cruises at ``leader_velocity``; every follower's gap solves its law.
    """
    delay = {lk: float(v) for lk, v in (delay or {}).items() if v > 0.0}
    n = terms.count
    if terms.ring:
        if ring_length is None:
            raise InputError("ring: ring_length (L) is required")
        h = ring_length / n
        x = h * np.arange(1, n + 1, dtype=float)
        v = float(V(h))
        free = np.arange(n - 1)  # the leader's position fixes the translation
    else:
        if leader_velocity is None:
            raise InputError("open road: leader_velocity (the leader's cruising speed v0) is required")
        v = float(leader_velocity)
        x = np.zeros(n)
        # start from the undelayed gap of a pure-OVM follower, refined below
        grid = np.linspace(0.5, 500.0, 20000)
        values = V(grid)
        if not values.min() <= v <= values.max():
            raise EquilibriumError(
                f"no follower gap has V(g) = leader velocity {v:g} m/s "
                f"(V ranges over {values.min():g}..{values.max():g} m/s)"
            )
        h0 = float(grid[np.argmin(np.abs(values - v))])
        x = -h0 * (n - 1 - np.arange(n, dtype=float))
        free = np.arange(n - 1)
    x, v, ok = _newton(terms, V, x, v, {}, free, fixed_velocity=not terms.ring)
    # continuation in the delay from 0; a failed Newton step is retried with half the step
    frac, step = 0.0, 1.0 / continuation_steps
    while ok and delay and frac < 1.0:
        target = min(1.0, frac + step)
        xt, vt, good = _newton(
            terms, V, x, v, {lk: target * val for lk, val in delay.items()}, free, fixed_velocity=not terms.ring
        )
        if good:
            x, v, frac = xt, vt, target
            step = min(2.0 * step, 1.0 / continuation_steps)
        else:
            step *= 0.5
            ok = step > 1e-4
    if not ok:
        what = ", ".join(f"{lk} delay {t:g} s" for lk, t in delay.items()) or "no delay"
        raise EquilibriumError(f"Newton found no relative equilibrium ({what})")
    g = terms.gaps(x, v, delay)
    hw = np.empty(n)
    hw[:-1] = np.diff(x)
    hw[-1] = x[0] + (ring_length or 0.0) - x[-1] if terms.ring else np.nan
    return Equilibrium(x, v, hw, g, np.asarray(V.derivative(g), dtype=float))


def linearise_about(terms: Terms, V: Any, delay: dict[str, float] | None = None, **kwargs: Any) -> Linearisation:
    eq = equilibrium(terms, V, delay, **kwargs)
    return linearise(terms, eq.slope, delay, eq)
