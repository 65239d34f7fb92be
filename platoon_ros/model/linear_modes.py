"""Neutral directions of a ring: the family of equilibria, the quotient by it, and what the headways see.

A ring's one-step map always keeps eigenvalue 1 for the translation (every vehicle moved alike). Some
laws have more: a constant-spacing law (the PATH CACC) is in equilibrium at every speed, a law that
commands v_des whatever its gap beyond dx_3 (FollowerStopper) at every spacing. Such directions are
tangent to a set of equilibria: a perturbation along them neither grows nor decays, it lands on
another equilibrium. :func:`equilibrium_family` finds them on the controllers themselves (the null
space of the equilibrium residual, each direction checked on the nonlinear residual: it must vanish
to second order along it), :func:`quotient` removes them (with the translation) from a map when they
span an invariant subspace, and :func:`headway_part` is the part of the map the headways observe
(what a simulated growth rate of the headways measures).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # annotations only: linear_platoon does not import this module
    from platoon_ros.model.linear_platoon import MixedEquilibrium, MixedPlatoon

STEP = 1e-6  # central-difference step of the residual's Jacobian
CHECK = (1e-3, 1e-4)  # two steps along a direction: the residual must fall quadratically (or be round-off)


@dataclass(frozen=True)
class Family:
    """The equilibria next to the one analysed, in the coordinates (x_0..x_{N-1}, v, memory).

    ``directions`` (p, k): an orthonormal basis of the tangent directions other than the translation,
    each checked on the nonlinear residual; ``rejected``: null directions of the linearised residual
    that the nonlinear residual does not keep (not a family: left in the spectrum)."""

    directions: np.ndarray
    rejected: int = 0

    @property
    def dimension(self) -> int:
        return int(self.directions.shape[1])


def _residual_jacobian(pl: MixedPlatoon, eq: MixedEquilibrium, tau: np.ndarray) -> np.ndarray:
    n, M = pl.n, len(pl.memory)
    z0 = np.concatenate([eq.position, [eq.velocity], eq.memory])
    p = z0.size
    Z = np.repeat(z0[None, :], 2 * p, axis=0)
    Z[np.arange(p), np.arange(p)] += STEP
    Z[p + np.arange(p), np.arange(p)] -= STEP
    R = _residual(pl, Z, n, M, tau)
    return np.asarray((R[:p] - R[p:]) / (2.0 * STEP)).T


def _residual(pl: MixedPlatoon, Z: np.ndarray, n: int, M: int, tau: np.ndarray) -> np.ndarray:
    return np.asarray(pl.residual(Z[:, :n], Z[:, n : n + 1], Z[:, n + 1 : n + 1 + M], tau))


def equilibrium_family(pl: MixedPlatoon, eq: MixedEquilibrium, tau: np.ndarray) -> Family:
    """The ring's equilibria next to ``eq``: the null space of the residual (every command 0, memory
    fixed, everyone at one speed) without the translation, each direction kept only if the nonlinear
    residual vanishes along it to second order (a straight line of equilibria gives round-off)."""
    n, M = pl.n, len(pl.memory)
    J = _residual_jacobian(pl, eq, tau)
    p = J.shape[1]
    _, sv, Vt = np.linalg.svd(J, full_matrices=True)
    scale = max(1.0, float(sv.max()) if sv.size else 1.0)
    rank = int(np.sum(sv > 1e-7 * scale))
    null = Vt[rank:].T  # (p, p - rank)
    translation = np.zeros(p)
    translation[:n] = 1.0 / np.sqrt(n)
    null = null - np.outer(translation, translation @ null)  # the translation is reported apart
    if null.size:
        u, s, _ = np.linalg.svd(null, full_matrices=False)
        null = u[:, s > 1e-6]
    z0 = np.concatenate([eq.position, [eq.velocity], eq.memory])
    kept, rejected = [], 0
    for t in null.T:
        r = [np.abs(_residual(pl, np.stack([z0 + e * t, z0 - e * t]), n, M, tau)).max() for e in CHECK]
        if r[1] <= 1e-10 or r[1] <= r[0] / 30.0:  # round-off, or O(eps^2): tangent to a set of equilibria
            kept.append(t)
        else:
            rejected += 1
    return Family(np.array(kept).T if kept else np.zeros((p, 0)), rejected)


def discrete_directions(
    family: Family, m: int, M: int, size: int, lines: dict[tuple[str, int], tuple[int, int]], dt: float
) -> np.ndarray:
    """The family's directions as states of the one-step map (x, v, alpha, u, memory, delay lines):
    x = dx, v = dv, alpha = u = 0, memory dm; a position line of depth d holds dx_k - l dt dv
    (l = 1..d), a velocity line dv, the others 0. ``lines``: (field, sender) -> (first row, depth)."""
    out = np.zeros((size, family.dimension))
    for c, t in enumerate(family.directions.T):
        dx, dv, dm = t[:m], t[m], t[m + 1 : m + 1 + M]
        out[:m, c] = dx
        out[m : 2 * m, c] = dv
        out[4 * m : 4 * m + M, c] = dm
        for (f, k), (first, depth) in lines.items():
            ell = np.arange(1, depth + 1)
            if f == "position":
                out[first : first + depth, c] = dx[k] - ell * dt * dv
            elif f == "velocity":
                out[first : first + depth, c] = dv
    return out


def quotient(A: np.ndarray, T: np.ndarray, tol: float = 1e-7) -> np.ndarray | None:
    """A on the quotient by span(T), by an orthogonal change of basis; None when span(T) is not
    invariant under A (to ``tol`` relative to |A|)."""
    if T.shape[1] == 0:
        return A
    q, s, _ = np.linalg.svd(T, full_matrices=True)
    r = int(np.sum(s > 1e-9 * max(1.0, float(s.max()))))
    B = q.T @ A @ q
    scale = max(1.0, float(np.abs(A).max()))
    if np.abs(B[r:, :r]).max(initial=0.0) > tol * scale:
        return None
    return np.asarray(B[r:, r:])


def unobservable(P: np.ndarray, C: np.ndarray, tol: float = 1e-8) -> np.ndarray:
    """An orthonormal basis of the largest P-invariant subspace in the kernel of C (what the outputs
    C S never show): V_0 = ker C, V_{k+1} = {z in V_k : P z in V_k}, until it stops shrinking."""

    def null(A: np.ndarray) -> np.ndarray:
        if A.shape[1] == 0:
            return np.zeros((A.shape[1], 0))
        _, s, Vt = np.linalg.svd(A, full_matrices=True)
        rank = int(np.sum(s > tol * max(1.0, float(s.max(initial=0.0)))))
        return np.asarray(Vt[rank:].T)

    V = null(C)
    while V.shape[1]:
        PV = P @ V
        W = null(PV - V @ (V.T @ PV))
        if W.shape[1] == V.shape[1]:
            break
        V = V @ W
        V, _ = np.linalg.qr(V)
    return V


def headway_output(n: int, size: int) -> np.ndarray:
    """C with C S = the ring's headway deviations x_{i+1} - x_i (positions in the first n columns)."""
    C = np.zeros((n, size))
    i = np.arange(n)
    C[i, i] = -1.0
    C[i, (i + 1) % n] += 1.0
    return C


def spectral_radius(A: np.ndarray | None) -> tuple[np.ndarray, float]:
    """(eigenvalues, spectral radius); an empty map has radius 0."""
    if A is None or A.size == 0:
        return np.zeros(0, dtype=complex), 0.0
    ev = np.linalg.eigvals(A)
    return ev, float(np.abs(ev).max())


__all__ = [
    "Family",
    "equilibrium_family",
    "discrete_directions",
    "quotient",
    "unobservable",
    "headway_output",
    "spectral_radius",
]


@dataclass(frozen=True)
class RingModes:
    """The one-step map of a ring split three ways: the translation and the family of equilibria
    (``family``, eigenvalue 1, reported apart), the rest (``eigenvalues``, ``spectral_radius``: the
    verdict), and the part the headways observe (``headway_radius``: what a simulated growth rate
    of the headways measures). ``deflated``: the translation and the family were removed exactly."""

    family: Family
    eigenvalues: np.ndarray
    spectral_radius: float
    headway_eigenvalues: np.ndarray
    headway_radius: float
    deflated: bool


def ring_modes(P: np.ndarray, translation: np.ndarray, family_states: np.ndarray, family: Family, n: int) -> RingModes:
    """Split the ring's one-step map ``P``; ``translation`` and ``family_states`` are states of P."""
    T = np.column_stack([translation, family_states])
    rest = quotient(P, T)
    fam = family
    if rest is None:  # the family is not invariant under the linear map: keep it in the spectrum
        fam = Family(np.zeros((family.directions.shape[0], 0)), family.rejected + family.dimension)
        rest = quotient(P, translation[:, None])
    deflated = rest is not None
    ev, rho = spectral_radius(P if rest is None else rest)
    U = unobservable(P, headway_output(n, P.shape[0]))
    seen = quotient(P, U) if U.shape[1] else P
    hev, hrho = spectral_radius(P if seen is None else seen)
    return RingModes(fam, ev, rho, hev, hrho, deflated)


__all__ += ["RingModes", "ring_modes"]
