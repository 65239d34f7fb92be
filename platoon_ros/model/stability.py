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
from typing import Any

import numpy as np

from platoon_ros.model.integrator import linear_step
from platoon_ros.model.linear_solve import deflate_eigenvector
from platoon_ros.model.stability_terms import LINKS as LINKS  # re-exported: stability's first half
from platoon_ros.model.stability_terms import MODELS as MODELS
from platoon_ros.model.stability_terms import Equilibrium as Equilibrium
from platoon_ros.model.stability_terms import EquilibriumError as EquilibriumError
from platoon_ros.model.stability_terms import Linearisation as Linearisation
from platoon_ros.model.stability_terms import Terms as Terms
from platoon_ros.model.stability_terms import equilibrium as equilibrium
from platoon_ros.model.stability_terms import linearise as linearise
from platoon_ros.model.stability_terms import linearise_about as linearise_about
from platoon_ros.model.stability_terms import platoon_terms as platoon_terms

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
        A = deflate_eigenvector(A, translation_mode(lin.terms.count))
    return np.linalg.eigvals(A)


def ring_jacobians(model: str, a: Any, b: Any, N: int, V_prime: Any) -> np.ndarray:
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


def ring_spectrum(model: str, a: Any, b: Any, N: int, V_prime: Any) -> np.ndarray:
    """Eigenvalues of the ring Jacobians without the zero mode, shape (*batch, 2N - 1)."""
    A = ring_jacobians(model, a, b, N, V_prime)
    return np.linalg.eigvals(_deflate_batch(A, translation_mode(N)))


def ring_max_real_part(model: str, a: Any, b: Any, N: int, V_prime: Any) -> Any:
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
    linear_step(P, G, m, dt)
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
        P = deflate_eigenvector(P, translation_mode(lin.n_state, hist))
    return np.linalg.eigvals(P)


def spectral_radius(lin: Linearisation, dt: float) -> float:
    """rho of the one-step map without the zero mode: perturbations scale by rho per step."""
    return float(np.max(np.abs(discrete_eigenvalues(lin, dt))))


def ring_spectral_radius(model: str, a: Any, b: Any, N: int, V_prime: Any, dt: float) -> Any:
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

    def as_dict(self) -> dict[str, Any]:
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
