"""Linear stability of the platoon models: equilibria, Jacobians, eigenvalues, one-step maps.

Pure numpy/scipy, ROS-free. Every control law of ``model.control`` is a sum of *terms*
s [V(g) - v_r] where the perceived gap g = (x_k(t - tau_k) + offset - x_r) / m is measured
from a sender k's delivered position (delayed by its link's delay, ``model.channel``).
From the term list of a model follow the (delayed, relative) equilibrium, the linearisation

    y_r'' = sum_t s_t V'(g_t) / m_t (y_k(t - tau_k) - y_r(t)) - c_r y_r',   c_r = sum_t s_t,

the continuous-time spectrum and the exact one-step map of the paper's integrator
(forward Euler velocity, Heun position: ``model.integrator``). Vehicles are indexed
0..N-1 here (vehicle i of the paper is index i - 1; the leader is N - 1).

On the ring the linearisation always has the zero mode of translation invariance
(every vehicle shifted alike: eigenvalue 0, or 1 for the one-step map); it is deflated
exactly, never guessed by magnitude. On the open road the leader is a prescribed input,
so the state is the N - 1 followers and there is no zero mode.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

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
        return (position[self.sender] - velocity * tau + self.offset - position[self.receiver]) / self.divisor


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


def linearise(terms: Terms, slope, delay: dict[str, float] | None = None, equilibrium=None) -> Linearisation:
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


def _residual(terms: Terms, V, position, velocity, delay):
    g = terms.gaps(position, velocity, delay)
    f = np.zeros(terms.count)
    np.add.at(f, terms.receiver, terms.sensitivity * (V(g) - velocity))
    return f, g


def _jacobian(terms: Terms, V, position, velocity, delay, g):
    """d residual / d (positions, velocity) at gaps g."""
    n = terms.count
    gain = terms.sensitivity * V.derivative(g) / terms.divisor
    tau = np.array([delay.get(lk, 0.0) for lk in terms.link])
    J = np.zeros((n, n + 1))
    np.add.at(J, (terms.receiver, terms.sender), gain)
    np.add.at(J, (terms.receiver, terms.receiver), -gain)
    np.add.at(J[:, n], terms.receiver, -gain * tau - terms.sensitivity)
    return J


def _newton(terms, V, position, velocity, delay, free, fixed_velocity, tol=1e-12, max_iter=60):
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
    V,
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
        h = ring_length / n
        x = h * np.arange(1, n + 1, dtype=float)
        v = float(V(h))
        free = np.arange(n - 1)  # the leader's position fixes the translation
    else:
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
    hw[-1] = x[0] + ring_length - x[-1] if terms.ring else np.nan
    return Equilibrium(x, v, hw, g, np.asarray(V.derivative(g), dtype=float))


def linearise_about(terms: Terms, V, delay=None, **kwargs) -> Linearisation:
    eq = equilibrium(terms, V, delay, **kwargs)
    return linearise(terms, eq.slope, delay, eq)


# --------------------------------------------------------------------------- continuous time, no delay


def state_matrix(lin: Linearisation) -> np.ndarray:
    """The 2n x 2n matrix of z = (y, y') with every delay at zero (dynamic vehicles only)."""
    m = lin.n_state
    K = lin.total_stiffness()[:m, :m]
    A = np.zeros((2 * m, 2 * m))
    A[:m, m:] = np.eye(m)
    A[m:, :m] = K
    A[m:, m:] = -np.diag(lin.damping[:m])
    return A


def deflate(matrix: np.ndarray, vector: np.ndarray) -> np.ndarray:
    """The matrix restricted to the complement of a known right eigenvector (exact, by a similarity).

    With T = I whose column p is replaced by the eigenvector, T^-1 A T has column p equal to
    mu e_p, so deleting row and column p leaves every other eigenvalue.
    """
    p = int(np.argmax(np.abs(vector)))
    T = np.eye(matrix.shape[0])
    T[:, p] = vector
    B = np.linalg.solve(T, matrix @ T)
    keep = np.arange(matrix.shape[0]) != p
    return B[np.ix_(keep, keep)]


def translation_mode(n_vehicles: int, extra_blocks: int = 0) -> np.ndarray:
    """The ring's translation mode in (y, y', history...) coordinates: every position 1, velocities 0."""
    v = np.zeros(2 * n_vehicles + extra_blocks)
    v[:n_vehicles] = 1.0
    if extra_blocks:
        v[2 * n_vehicles :] = 1.0
    return v


def eigenvalues(lin: Linearisation) -> np.ndarray:
    """Continuous-time eigenvalues without delay; on the ring the translation zero mode is removed."""
    A = state_matrix(lin)
    if lin.terms.ring:
        A = deflate(A, translation_mode(lin.terms.count))
    return np.linalg.eigvals(A)


def ring_jacobians(model: str, a, b, N: int, V_prime) -> np.ndarray:
    """Jacobians of the linearised 2N-dim ring system, batched over broadcast (a, b, V').

    Uniform equilibrium: every perceived gap is h = L/N, so one V'(h) serves every term.
    Returns shape (*batch, 2N, 2N).
    """
    a, b, vp = np.broadcast_arrays(np.asarray(a, float), np.asarray(b, float), np.asarray(V_prime, float))
    shape = a.shape
    a, b, vp = a.ravel(), b.ravel(), vp.ravel()
    out = np.zeros((a.size, 2 * N, 2 * N))
    # the terms' structure does not depend on the values, only on which parameter scales each term
    unit_a = linearise(platoon_terms(model, 1.0, 0.0, N, True, 1.0), 1.0)
    unit_b = linearise(platoon_terms(model, 0.0, 1.0, N, True, 1.0), 1.0)
    Ka, Kb = unit_a.total_stiffness(), unit_b.total_stiffness()
    ca, cb = unit_a.damping, unit_b.damping
    out[:, :N, N:] = np.eye(N)
    out[:, N:, :N] = vp[:, None, None] * (a[:, None, None] * Ka + b[:, None, None] * Kb)
    out[:, N:, N:] = -(a[:, None, None] * np.diag(ca) + b[:, None, None] * np.diag(cb))
    return out.reshape(*shape, 2 * N, 2 * N)


def _deflate_batch(A: np.ndarray, vector: np.ndarray) -> np.ndarray:
    p = int(np.argmax(np.abs(vector)))
    n = A.shape[-1]
    T = np.eye(n)
    T[:, p] = vector
    B = np.linalg.solve(T, A @ T)
    keep = np.arange(n) != p
    return B[..., keep, :][..., :, keep]


def ring_spectrum(model: str, a, b, N: int, V_prime) -> np.ndarray:
    """Eigenvalues of the ring Jacobians without the zero mode, shape (*batch, 2N - 1)."""
    A = ring_jacobians(model, a, b, N, V_prime)
    return np.linalg.eigvals(_deflate_batch(A, translation_mode(N)))


def ring_max_real_part(model: str, a, b, N: int, V_prime):
    """Largest real part of the linearised 2N-dim ring system's eigenvalues, zero mode excluded.

    The ring closure is the world's: the leader follows vehicle 1 by OVM with sensitivity a
    (ovm, povm) or a + b (tovm); fovm applies its law everywhere with wrap. Scalars give a float,
    arrays (broadcast together) an array.
    """
    out = ring_spectrum(model, a, b, N, V_prime).real.max(axis=-1)
    return float(out) if np.ndim(out) == 0 else out


# --------------------------------------------------------------------------- discrete time


def delay_steps(lin: Linearisation, dt: float) -> dict[str, int]:
    """Each delayed link's delay in whole steps, d = round(tau / dt), as the channel uses it."""
    return {lk: int(round(t / dt)) for lk, t in lin.delay.items() if int(round(t / dt)) > 0}


def one_step_map(lin: Linearisation, dt: float) -> tuple[np.ndarray, int]:
    """The exact one-step map of the engine's integrator, augmented with the channel's delay lines.

    State (y_j, w_j, y_S[j-1], ..., y_S[j-D]) for the delayed senders S (D the largest delay in
    steps). a_j = K0 y_j + sum_link K[link] y[j - d_link] - C w_j;  w_{j+1} = w_j + dt a_j;
    y_{j+1} = y_j + dt (w_j + w_{j+1}) / 2. Returns (matrix, number of history rows).
    Only dynamic vehicles appear (open road: followers; the leader's input is dropped).
    """
    m = lin.n_state
    steps = delay_steps(lin, dt)
    K0 = lin.K0[:m, :m].copy()
    delayed = {}
    for lk, M in lin.K.items():
        if steps.get(lk, 0) == 0:
            K0 += M[:m, :m]
        else:
            delayed[lk] = M[:m, :m]
    senders = sorted({int(k) for M in delayed.values() for k in np.nonzero(np.any(M != 0, axis=0))[0]})
    D = max(steps.values(), default=0) if delayed else 0
    ns = len(senders)
    size = 2 * m + ns * D
    # acceleration row block: acc = G @ state
    G = np.zeros((m, size))
    G[:, :m] = K0
    G[:, m : 2 * m] = -np.diag(lin.damping[:m])
    for lk, M in delayed.items():
        d = steps[lk]
        base = 2 * m + (d - 1) * ns
        for col, k in enumerate(senders):
            G[:, base + col] += M[:, k]
    P = np.zeros((size, size))
    P[:m, :m] = np.eye(m)
    P[:m, m : 2 * m] = dt * np.eye(m)
    P[:m] += 0.5 * dt * dt * G
    P[m : 2 * m, m : 2 * m] = np.eye(m)
    P[m : 2 * m] += dt * G
    if D:
        P[2 * m + np.arange(ns), senders] = 1.0  # newest history block <- y_S[j]
        for blk in range(1, D):
            rows = 2 * m + blk * ns + np.arange(ns)
            P[rows, rows - ns] = 1.0
    return P, ns * D


def discrete_eigenvalues(lin: Linearisation, dt: float) -> np.ndarray:
    """Eigenvalues of the one-step map; on the ring the translation mode (eigenvalue 1) is removed."""
    P, hist = one_step_map(lin, dt)
    if lin.terms.ring:
        P = deflate(P, translation_mode(lin.n_state, hist))
    return np.linalg.eigvals(P)


def spectral_radius(lin: Linearisation, dt: float) -> float:
    """rho of the one-step map without the zero mode: perturbations scale by rho per step."""
    return float(np.max(np.abs(discrete_eigenvalues(lin, dt))))


def ring_spectral_radius(model: str, a, b, N: int, V_prime, dt: float):
    """Batched rho of the undelayed ring one-step map (zero mode excluded)."""
    A = ring_jacobians(model, a, b, N, V_prime)
    K = A[..., N:, :N]
    C = -A[..., N:, N:]
    eye = np.eye(N)
    top = np.concatenate([eye + 0.5 * dt * dt * K, dt * eye - 0.5 * dt * dt * C], axis=-1)
    bot = np.concatenate([dt * K, eye - dt * C], axis=-1)
    P = np.concatenate([top, bot], axis=-2)
    out = np.abs(np.linalg.eigvals(_deflate_batch(P, translation_mode(N)))).max(axis=-1)
    return float(out) if np.ndim(out) == 0 else out


# --------------------------------------------------------------------------- the paper's criteria


@dataclass(frozen=True)
class Criterion:
    """A closed-form criterion: its formula, the two sides, and the verdict it gives."""

    theorem: str
    formula: str
    lhs: float
    rhs: float
    stable: bool
    asymptotic: bool  # true when the theorem is stated for N -> infinity

    def as_dict(self) -> dict:
        return {
            "theorem": self.theorem,
            "formula": self.formula,
            "lhs": self.lhs,
            "rhs": self.rhs,
            "stable": self.stable,
            "asymptotic": self.asymptotic,
        }


def ring_criterion(model: str, a: float, b: float, V_prime: float) -> Criterion:
    """The closed-form ring criterion of the matching theorem (Theorem 3.1, 3.2, 3.3; F-OVM long-wave)."""
    two_vp = 2.0 * V_prime
    if model == "ovm":
        return Criterion("Theorem 3.1", "a > 2 V'(h)", a, two_vp, a > two_vp, True)
    if model == "povm":
        return Criterion("Theorem 3.2", "always stable (V'(h) > 0)", V_prime, 0.0, V_prime > 0, False)
    if model == "tovm":
        lhs = (a + b) ** 2 / a if a > 0 else math.inf
        return Criterion("Theorem 3.3", "(a + b)^2 / a > 2 V'(h)", lhs, two_vp, lhs > two_vp, True)
    # F-OVM: the long-wave expansion of lambda^2 + (a+b) lambda = V'[a(e^{ik}-1) + b/2 (e^{2ik}-1)]
    # gives lambda = i V' k + k^2 V'(V' - a/2 - b)/(a+b) + ..., stable iff a + 2b > 2V'.
    return Criterion(
        "long-wave (F-OVM; not in the paper)", "a + 2 b > 2 V'(h)", a + 2.0 * b, two_vp, a + 2.0 * b > two_vp, True
    )
