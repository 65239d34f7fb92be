"""Communication delay: rightmost roots of the delayed linearisation and critical delays.

The linearisation about the delayed relative equilibrium (``stability.linearise_about``) is
the delay equation  y'' = K0 y + sum_link K_link y(t - tau_link) - C y'.  Its characteristic
matrix is  Delta(lambda) = lambda^2 I + lambda C - K0 - sum_link K_link exp(-lambda tau_link).

Rightmost roots are computed by the Chebyshev spectral discretisation of the infinitesimal
generator of the solution semigroup (Breda, Maset & Vermiglio 2005): the state z = (y, y') on
[-tau_max, 0] is represented by its values at M + 1 Chebyshev points; the generator becomes a
matrix whose eigenvalues converge spectrally to the roots. Each candidate is then refined by
Newton's method on det Delta(lambda) = 0, lambda <- lambda - 1 / tr(Delta^-1 Delta').

Discrete time is exact: ``stability.one_step_map`` augments the integrator's one-step map
with the channel's delay line (d = round(tau / dt) steps).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import optimize

from platoon_ros.model import stability as st
from platoon_ros.model.linear_solve import deflate_eigenvector, newton_det


def chebyshev(M: int) -> tuple[np.ndarray, np.ndarray]:
    """Chebyshev points x_j = cos(j pi / M) on [1, -1] and the differentiation matrix (Trefethen)."""
    x = np.cos(np.pi * np.arange(M + 1) / M)
    c = np.ones(M + 1)
    c[0] = c[-1] = 2.0
    c *= (-1.0) ** np.arange(M + 1)
    X = x[:, None] - x[None, :]
    D = np.outer(c, 1.0 / c) / (X + np.eye(M + 1))
    D -= np.diag(D.sum(axis=1))
    return x, D


def _lagrange_row(nodes: np.ndarray, point: float) -> np.ndarray:
    """Values at ``point`` of the Lagrange basis on ``nodes`` (barycentric, exact at a node)."""
    hit = np.isclose(nodes, point, rtol=0.0, atol=1e-14 * max(1.0, abs(point)))
    if hit.any():
        row = np.zeros(nodes.size)
        row[np.argmax(hit)] = 1.0
        return row
    w = np.array([1.0 / np.prod(nodes[j] - np.delete(nodes, j)) for j in range(nodes.size)])
    t = w / (point - nodes)
    return np.asarray(t / t.sum())


def _dynamic_blocks(lin: st.Linearisation) -> tuple[int, np.ndarray, dict[str, np.ndarray], np.ndarray]:
    m = lin.n_state
    K0 = lin.K0[:m, :m]
    Ks = {lk: M[:m, :m] for lk, M in lin.K.items()}
    return m, K0, Ks, lin.damping[:m]


def delayed_senders(lin: st.Linearisation) -> list[int]:
    """Indices of the dynamic vehicles whose delayed positions enter some vehicle's law."""
    m, _, Ks, _ = _dynamic_blocks(lin)
    return sorted({int(k) for K in Ks.values() for k in np.nonzero(np.any(K != 0, axis=0))[0]})


def generator_matrix(lin: st.Linearisation, M: int = 16) -> np.ndarray:
    """The discretised infinitesimal generator, of size 2m + |S| M.

    Only the histories that the delayed terms read are discretised: the state is z = (y, y')
    at theta = 0 and the delayed senders' positions u = y_S(t + theta) at the Chebyshev
    points theta_1..theta_M of [-tau_max, 0) (u(0) = y_S(t) is part of z). Then
    du/dtheta = (2 / tau_max) D u and z' = A0 z + sum_link B_link u(-tau_link), with u at
    -tau_link by Lagrange interpolation on all M + 1 points.
    """
    m, K0, Ks, c = _dynamic_blocks(lin)
    S = delayed_senders(lin)
    ns = len(S)
    n = 2 * m
    tau_max = max(lin.delay[lk] for lk in Ks)
    x, D = chebyshev(M)
    theta = 0.5 * tau_max * (x - 1.0)  # 0 .. -tau_max
    D = (2.0 / tau_max) * D
    size = n + ns * M
    G = np.zeros((size, size))
    G[:m, m:n] = np.eye(m)
    G[m:n, :m] = K0
    G[m:n, m:n] = -np.diag(c)
    select = np.zeros((ns, n))
    select[np.arange(ns), S] = 1.0  # u(0) = y_S
    for lk, K in Ks.items():
        row = _lagrange_row(theta, -lin.delay[lk])
        B = K[:, S]  # (m, ns)
        G[m:n, :n] += row[0] * (B @ select)
        for j in range(1, M + 1):
            G[m:n, n + (j - 1) * ns : n + j * ns] += row[j] * B
    for j in range(1, M + 1):
        rows = slice(n + (j - 1) * ns, n + j * ns)
        G[rows, :n] += D[j, 0] * select
        for col in range(1, M + 1):
            G[rows, n + (col - 1) * ns : n + col * ns] += D[j, col] * np.eye(ns)
    return G


def characteristic(lin: st.Linearisation, lam: complex) -> tuple[np.ndarray, np.ndarray]:
    """Delta(lambda) and Delta'(lambda) for the dynamic vehicles."""
    m, K0, Ks, c = _dynamic_blocks(lin)
    eye = np.eye(m)
    Delta = lam * lam * eye + lam * np.diag(c) - K0
    dDelta = 2.0 * lam * eye + np.diag(c)
    for lk, K in Ks.items():
        e = np.exp(-lam * lin.delay[lk])
        Delta = Delta - K * e
        dDelta = dDelta + lin.delay[lk] * K * e
    return Delta.astype(complex), dDelta.astype(complex)


def newton_root(lin: st.Linearisation, lam0: complex, tol: float = 1e-12, max_iter: int = 30) -> tuple[complex, bool]:
    """Newton on det Delta = 0 from lam0; returns (root, converged)."""
    return newton_det(lambda lam: characteristic(lin, lam), lam0, tol, max_iter)


@dataclass(frozen=True)
class Roots:
    """Rightmost characteristic roots, refined, the zero mode left out on the ring."""

    roots: np.ndarray  # sorted by decreasing real part
    max_real_part: float
    chebyshev_nodes: int
    refined: int  # how many candidates Newton refined (converged)


def rightmost_roots(lin: st.Linearisation, M: int = 16, count: int = 8) -> Roots:
    """The ``count`` rightmost roots of det Delta(lambda) = 0 (no delay: the exact eigenvalues)."""
    if not lin.K:
        ev = st.eigenvalues(lin)
        ev = ev[np.argsort(-ev.real)]
        return Roots(ev[:count], float(ev.real.max()), 0, 0)
    G = generator_matrix(lin, M)
    if lin.terms.ring:
        G = deflate_eigenvector(G, st.translation_mode(lin.n_state, G.shape[0] - 2 * lin.n_state))
    ev = np.linalg.eigvals(G)
    # candidates: the rightmost ones; skip spurious roots far out (they converge slowly)
    ev = ev[np.argsort(-ev.real)][: 3 * count]
    refined: list[complex] = []
    n_ok = 0
    for lam0 in ev:
        lam, ok = newton_root(lin, lam0)
        if ok and abs(lam - lam0) < 0.1 * max(1.0, abs(lam0)):
            n_ok += 1
            if lin.terms.ring and abs(lam) < 1e-9:
                lam = lam0  # Newton slid onto the deflated zero mode: keep the discretised value
            refined.append(lam)
        else:
            refined.append(lam0)
    found = np.array(refined)
    # merge duplicates that Newton sent to the same root
    uniq: list[complex] = []
    for lam in found[np.argsort(-found.real)]:
        if all(abs(lam - u) > 1e-8 * max(1.0, abs(u)) for u in uniq):
            uniq.append(lam)
    roots = np.array(uniq[:count])
    return Roots(roots, float(roots.real.max()), M, n_ok)


# --------------------------------------------------------------------------- critical delays


@dataclass(frozen=True)
class CriticalDelay:
    """Smallest delay on ``link`` ("leader", "predecessor" or "leader+predecessor": every link)
    at which the rightmost root (or rho) crosses into instability.

    ``value`` is math.inf when none was found up to ``searched_to`` (s).
    """

    link: str
    value: float
    searched_to: float
    steps: int | None = None  # discrete time: the delay in steps (value = steps dt)

    @property
    def finite(self) -> bool:
        return math.isfinite(self.value)


def _links(link: str | tuple[str, ...]) -> tuple[str, ...]:
    return (link,) if isinstance(link, str) else tuple(link)


def _lin_at(
    terms: st.Terms, V: Any, link: str | tuple[str, ...], tau: float, eq_kwargs: dict[str, Any]
) -> st.Linearisation:
    """Linearisation about the relative equilibrium with delay tau on ``link`` (a name or a tuple)."""
    return st.linearise_about(terms, V, {lk: tau for lk in _links(link)}, **eq_kwargs)


def growth_rate(
    terms: st.Terms, V: Any, link: str | tuple[str, ...], tau: float, eq_kwargs: dict[str, Any], M: int = 16
) -> float:
    """Largest real part (zero mode excluded) with delay tau on ``link``, about its delayed equilibrium."""
    return rightmost_roots(_lin_at(terms, V, link, tau, eq_kwargs), M, count=4).max_real_part


def critical_delay(
    terms: st.Terms,
    V: Any,
    link: str | tuple[str, ...],
    eq_kwargs: dict[str, Any],
    tau_max: float = 5.0,
    scan: int = 26,
    M: int = 16,
) -> CriticalDelay:
    """tau* for a delay on ``link``: the first sign change of the growth rate on a scan, then Brent.

    If the undelayed platoon is already unstable, tau* = 0.
    """
    sigma0 = growth_rate(terms, V, link, 0.0, eq_kwargs)
    if sigma0 >= 0.0:
        return CriticalDelay("+".join(_links(link)), 0.0, 0.0)
    grid = np.linspace(0.0, tau_max, scan)
    prev_tau = 0.0
    for tau in grid[1:]:
        try:
            sig = growth_rate(terms, V, link, tau, eq_kwargs, M)
        except st.EquilibriumError:
            return CriticalDelay("+".join(_links(link)), math.inf, prev_tau)
        if sig >= 0.0:
            root = optimize.brentq(lambda t: growth_rate(terms, V, link, t, eq_kwargs, M), prev_tau, tau, xtol=1e-6)
            return CriticalDelay("+".join(_links(link)), float(root), float(tau))
        prev_tau = tau
    return CriticalDelay("+".join(_links(link)), math.inf, tau_max)


def discrete_critical_delay(
    terms: st.Terms,
    V: Any,
    link: str | tuple[str, ...],
    eq_kwargs: dict[str, Any],
    dt: float,
    max_steps: int = 50,
    stride: int = 1,
) -> CriticalDelay:
    """The smallest delay in whole steps d at which rho of the augmented one-step map reaches 1.

    Scans d = 0, stride, 2 stride, ... and then every step of the first bracket; with stride 1
    (the default) no d is skipped.
    """
    name = "+".join(_links(link))

    def unstable(d: int) -> bool:
        return st.spectral_radius(_lin_at(terms, V, link, d * dt, eq_kwargs), dt) >= 1.0

    prev = -1
    for d in list(range(0, max_steps + 1, stride)) + ([max_steps] if max_steps % stride else []):
        try:
            bad = unstable(d)
        except st.EquilibriumError:
            return CriticalDelay(name, math.inf, max(prev, 0) * dt, None)
        if bad:
            for k in range(prev + 1, d):
                if unstable(k):
                    return CriticalDelay(name, k * dt, k * dt, k)
            return CriticalDelay(name, d * dt, d * dt, d)
        prev = d
    return CriticalDelay(name, math.inf, max_steps * dt, None)


def critical_delay_map(
    model: str,
    a_values: Any,
    b_values: Any,
    N: int,
    V: Any,
    ring_length: float,
    link: str | tuple[str, ...],
    tau_max: float = 5.0,
) -> np.ndarray:
    """tau*(a, b) on the ring over a grid, shape (len(b_values), len(a_values)); inf where none up to tau_max."""
    out = np.empty((len(b_values), len(a_values)))
    for i, b in enumerate(b_values):
        for j, a in enumerate(a_values):
            terms = st.platoon_terms(model, float(a), float(b), N, True, ring_length)
            out[i, j] = critical_delay(terms, V, link, {"ring_length": ring_length}, tau_max=tau_max).value
    return out
