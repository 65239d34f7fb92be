"""The linear systems of a (mixed) platoon: continuous time with exact delays, and the engine's
exact one-step map; their spectra and the open road's frequency responses.

Continuous time, per dynamic vehicle i (the open-road leader is an input):

    y_i' = w_i,   w_i' = alpha_i,   tau_i alpha_i' = u_i - alpha_i   (alpha_i = u_i when tau_i = 0)
    m_c' = (g_c - m_c) / dt          (a law's memory update m_j = g(m_{j-1}, ...) read as a rate)
    u_i  = the law's linearised command: own y, w, alpha, u, memory, and every sender's delivered
           y_k, w_k, alpha_k, u_k at t - tau_k (tau_k: the link sender k broadcasts on)

a descriptor delay equation E z' = A0 z + sum_tau A_tau z(t - tau) (u algebraic). Its roots:
without delays the eigenvalues (u eliminated); with delays each delayed signal goes through a
[6/6] Pade filter, the eigenvalues of that system are candidates and each is refined by Newton
on det Delta(s) = 0, Delta(s) = s E - A0 - sum_tau A_tau exp(-s tau) (exact).

Discrete time is the engine's step (``model.kernel``): u_j and m_j from x_j, v_j, alpha_{j-1},
u_{j-1}, m_{j-1} and every sender's message of step j - d_k (carrying x, v, alpha and u of the
step before that); alpha_j = alpha_{j-1} + (u_j - alpha_{j-1}) (1 - exp(-dt / tau));
v_{j+1} = v_j + dt alpha_j; x_{j+1} = x_j + dt v_j + dt^2 alpha_j / 2. The state is each
vehicle's (x, v, alpha, u, m) plus the delay lines of the delayed fields that are read.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from math import factorial
from typing import Any

import numpy as np
from scipy import signal

from platoon_ros.model.linear_modes import quotient
from platoon_ros.model.linear_platoon import FIELDS, OWN, MixedJacobian, MixedPlatoon
from platoon_ros.model.linear_solve import deflate_eigenvector, newton_det

PADE_ORDER = 6


@dataclass
class Continuous:
    """E z' = A[0] z + sum_tau A[tau] z(t - tau) + sum_tau B[tau] l(t - tau); l = the open-road
    leader's (y, w, alpha, u). ``algebraic``: rows with E = 0 (the commands u)."""

    E: np.ndarray
    A: dict[float, np.ndarray]
    B: dict[float, np.ndarray]
    y: np.ndarray  # the columns of y_0..y_{m-1}
    algebraic: np.ndarray
    mode: np.ndarray  # the translation mode (y = 1)


def _layout(pl: MixedPlatoon) -> tuple[int, dict[str, np.ndarray], np.ndarray]:
    m, M = pl.dynamic.size, len(pl.memory)
    lagged = pl.lags[:m] > 0
    idx = {"y": np.arange(m), "w": m + np.arange(m)}
    alpha = np.full(m, -1)
    alpha[lagged] = 2 * m + np.arange(int(lagged.sum()))
    start = 2 * m + int(lagged.sum())
    idx["m"] = start + np.arange(M)
    idx["u"] = start + M + np.arange(m)
    idx["alpha"] = np.where(lagged, alpha, idx["u"])  # the applied acceleration's column
    return start + M + m, idx, lagged


def continuous(pl: MixedPlatoon, J: MixedJacobian, tau: np.ndarray) -> Continuous:
    size, idx, lagged = _layout(pl)
    m, n = pl.dynamic.size, pl.n
    E = np.zeros((size, size))
    A: dict[float, np.ndarray] = {0.0: np.zeros((size, size))}
    B: dict[float, np.ndarray] = {}
    A0 = A[0.0]
    i = np.arange(m)
    E[idx["y"], idx["y"]] = E[idx["w"], idx["w"]] = 1.0
    A0[idx["y"], idx["w"]] = 1.0
    A0[idx["w"], idx["alpha"]] = 1.0
    lag = pl.lags[:m]
    for j in np.nonzero(lagged)[0]:
        E[idx["alpha"][j], idx["alpha"][j]] = 1.0
        A0[idx["alpha"][j], idx["u"][j]] += 1.0 / lag[j]
        A0[idx["alpha"][j], idx["alpha"][j]] -= 1.0 / lag[j]
    own_col = {"position": idx["y"], "velocity": idx["w"], "acceleration": idx["alpha"], "command": idx["u"]}
    rows = np.concatenate([idx["u"], idx["m"]])  # outputs u_i, then memory (rates / dt below)
    outs = np.concatenate([i, n + np.arange(len(pl.memory))])
    owner = np.concatenate([i, np.array([v for v, _ in pl.memory], dtype=int)])
    scale = np.concatenate([np.ones(m), np.full(len(pl.memory), 1.0 / pl.dt)])
    for f in OWN:
        np.add.at(A0, (rows, own_col[f][owner]), J.own[f][outs] * scale)
    A0[rows[:, None], idx["m"][None, :]] += J.memory[outs] * scale[:, None]
    A0[rows, rows] -= scale  # - u_i, - m_c / dt
    E[idx["m"], idx["m"]] = 1.0
    for f in FIELDS:
        G = J.delivered[f][outs] * scale[:, None]  # (rows, N senders)
        for k in range(n):
            if not G[:, k].any():
                continue
            t = float(tau[k])
            if k < m:
                A.setdefault(t, np.zeros((size, size)))[rows, own_col[f][k]] += G[:, k]
            else:  # the open-road leader: an input
                B.setdefault(t, np.zeros((size, 4)))[rows, FIELDS.index(f)] += G[:, k]
    mode = np.zeros(size)
    mode[idx["y"]] = 1.0
    return Continuous(E, A, B, idx["y"], np.diag(E) == 0, mode)


def _pade(t: float, p: int = PADE_ORDER) -> tuple[np.ndarray, ...]:
    """State space of the [p/p] Pade approximant of exp(-s t)."""
    c = np.array(
        [
            factorial(2 * p - k) * factorial(p) / (factorial(2 * p) * factorial(k) * factorial(p - k))
            for k in range(p + 1)
        ]
    )
    c = c * t ** np.arange(p + 1)
    num = (c * (-1.0) ** np.arange(p + 1))[::-1]
    den = c[::-1]
    out: tuple[np.ndarray, ...] = signal.tf2ss(num, den)
    return out


def _reduce(E: np.ndarray, A: np.ndarray, alg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """x_d' = (A_dd - A_da A_aa^-1 A_ad) x_d (E = I on the differential rows); returns it and the kept columns."""
    d = ~alg
    if not alg.any():
        return A / np.diag(E)[:, None], np.nonzero(d)[0]
    S = A[np.ix_(d, d)] - A[np.ix_(d, alg)] @ np.linalg.solve(A[np.ix_(alg, alg)], A[np.ix_(alg, d)])
    return S / np.diag(E)[d][:, None], np.nonzero(d)[0]


def augmented(sys: Continuous) -> tuple[np.ndarray, np.ndarray]:
    """The delay-free system (Pade filters for the delays), u eliminated; returns (A, translation mode)."""
    E, A0 = sys.E, sys.A[0.0].copy()
    blocks: list[tuple[Any, Any, Any, Any, Any, float]] = []
    for t, At in sys.A.items():
        if t == 0.0:
            continue
        Ap, Bp, Cp, Dp = _pade(t)
        for col in np.nonzero(np.any(At != 0, axis=0))[0]:
            blocks.append((At[:, col], col, Ap, Bp[:, 0], Cp[0], float(Dp[0, 0])))
    size = E.shape[0]
    extra = sum(b[2].shape[0] for b in blocks)
    Eg = np.zeros((size + extra, size + extra))
    Ag = np.zeros_like(Eg)
    Eg[:size, :size], Ag[:size, :size] = E, A0
    mode = np.concatenate([sys.mode, np.zeros(extra)])
    at = size
    for coupling, col, Ap, Bp, Cp, d0 in blocks:
        p = Ap.shape[0]
        s = slice(at, at + p)
        Eg[s, s] = np.eye(p)
        Ag[s, s] = Ap
        Ag[s, col] = Bp
        Ag[:size, col] += coupling * d0
        Ag[:size, s] += np.outer(coupling, Cp)
        mode[s] = -np.linalg.solve(Ap, Bp * sys.mode[col])
        at += p
    alg = np.concatenate([sys.algebraic, np.zeros(extra, dtype=bool)])
    R, keep = _reduce(Eg, Ag, alg)
    return R, mode[keep]


def characteristic(sys: Continuous, s: complex) -> tuple[np.ndarray, np.ndarray]:
    """Delta(s) = s E - A0 - sum A_tau e^{-s tau} and its derivative."""
    D = s * sys.E - sys.A[0.0]
    dD = sys.E.astype(complex)
    for t, At in sys.A.items():
        if t:
            e = np.exp(-s * t)
            D = D - At * e
            dD = dD + t * At * e
    return D.astype(complex), dD


def newton_root(sys: Continuous, s0: complex, tol: float = 1e-12, iters: int = 40) -> tuple[complex, bool]:
    return newton_det(lambda s: characteristic(sys, s), s0, tol, iters)


@dataclass(frozen=True)
class Roots:
    roots: np.ndarray  # rightmost first
    max_real: float
    method: str
    refined: int = 0
    candidates: np.ndarray = field(default_factory=lambda: np.zeros(0))


LOOP = (
    "not defined: with every delay at zero the commands form an algebraic loop of gain 1 (u = G u + ..., "
    "I - G singular), so continuous time does not determine them; the engine reads each broadcast "
    "command one step late, and its one-step map is the reference"
)


def algebraic_loop(sys: Continuous) -> bool:
    """True when the commands' algebraic equations are singular with every delay at zero."""
    alg = sys.algebraic
    if not alg.any():
        return False
    total = np.sum(list(sys.A.values()), axis=0)
    Aaa = total[np.ix_(alg, alg)]
    return bool(np.linalg.cond(Aaa) > 1e10)


def continuous_directions(pl: MixedPlatoon, family: np.ndarray) -> np.ndarray:
    """Family directions (x_0..x_{m-1}, v, memory) as states of :func:`continuous` (u and alpha 0)."""
    size, idx, _ = _layout(pl)
    m, M = pl.dynamic.size, len(pl.memory)
    out = np.zeros((size, family.shape[1]))
    out[idx["y"]] = family[:m]
    out[idx["w"]] = family[m]
    out[idx["m"]] = family[m + 1 : m + 1 + M]
    return out


def continuous_roots(
    sys: Continuous, deflate_mode: bool, count: int = 10, family: np.ndarray | None = None
) -> tuple[Roots, bool]:
    """The rightmost roots (zero mode deflated on the ring when it is one, and without delays the
    ``family`` of equilibria, states of ``sys``, when it spans an invariant subspace with it);
    (roots, deflated). No roots (max_real NaN) when the commands form an algebraic loop."""
    if algebraic_loop(sys):
        return Roots(np.zeros(0, dtype=complex), float("nan"), LOOP), False
    delayed = any(t > 0 for t in sys.A)
    if delayed:
        R, mode = augmented(sys)
    else:
        R, keep = _reduce(sys.E, sys.A[0.0], sys.algebraic)
        mode = sys.mode[keep]
    deflated = False
    if deflate_mode:
        Q = None
        if family is not None and family.shape[1] and not delayed:
            Q = quotient(R, np.column_stack([mode, family[keep]]))
        Q = deflate(R, mode, 0.0) if Q is None else Q
        deflated = Q is not None
        R = R if Q is None else Q
    ev = np.linalg.eigvals(R)
    ev = ev[np.argsort(-ev.real)]
    if not delayed:
        return Roots(ev, float(ev.real.max()), "eigenvalues (no delay)"), deflated
    found: list[complex] = []
    ok = 0
    for cand in ev[: 2 * count]:
        if cand.imag < -1e-9:
            continue
        r, conv = newton_root(sys, cand)
        good = conv and np.isfinite(r) and abs(r - cand) <= 0.1 * max(1.0, abs(cand))
        if good and deflated and abs(r) < 1e-7:
            continue  # Newton went to the translation mode
        ok += int(good)
        r = r if good else cand  # an unrefined candidate stays (Pade's value)
        for z in (r, r.conjugate()) if abs(r.imag) > 1e-9 else (complex(r.real, 0.0),):
            if all(abs(z - q) > 1e-7 * max(1.0, abs(z)) for q in found):
                found.append(z)
    roots = np.array(sorted(found, key=lambda z: -z.real))
    method = f"Pade [{PADE_ORDER}/{PADE_ORDER}] candidates refined by Newton on det Delta(s) = 0"
    return Roots(roots[:count], float(roots.real.max()), method, ok, ev[:count]), deflated


def deflate(A: np.ndarray, mode: np.ndarray, value: float) -> np.ndarray | None:
    """A without the eigenpair (value, mode), by the similarity that puts ``mode`` in a basis
    column; None when ``mode`` is not an eigenvector to rounding (a law that is not translation invariant)."""
    scale = max(1.0, float(np.abs(A).max()))
    if np.max(np.abs(A @ mode - value * mode)) > 1e-7 * scale:
        return None
    return deflate_eigenvector(A, mode)


# --------------------------------------------------------------------------- discrete time


@dataclass(frozen=True)
class Discrete:
    """S_{j+1} = P S_j + Q l_j, l_j the open-road leader's message as delivered (x, v, alpha, u)."""

    P: np.ndarray
    Q: np.ndarray
    x: np.ndarray  # the columns of x_0..x_{m-1}
    mode: np.ndarray
    lines: dict[tuple[str, int], tuple[int, int]] = field(default_factory=dict)  # (field, sender) -> (row, depth)


def one_step(pl: MixedPlatoon, J: MixedJacobian, d: np.ndarray) -> Discrete:
    m, n, M, dt = pl.dynamic.size, pl.n, len(pl.memory), pl.dt
    core = {f: k * m + np.arange(m) for k, f in enumerate(OWN)}  # x, v, alpha_{j-1}, u_{j-1}
    mem = 4 * m + np.arange(M)
    size = 4 * m + M
    outs = np.concatenate([np.arange(m), n + np.arange(M)])
    owner = np.concatenate([np.arange(m), np.array([v for v, _ in pl.memory], dtype=int)])
    lines: dict[tuple[str, int], int] = {}  # (field, sender) -> first row of its line (newest first)
    for f in FIELDS:
        for k in range(m):
            if d[k] > 0 and J.delivered[f][outs, k].any():
                lines[(f, k)] = size
                size += int(d[k])
    U = np.zeros((m + M, size))
    Uq = np.zeros((m + M, 4))
    for f in OWN:
        np.add.at(U, (np.arange(m + M), core[f][owner]), J.own[f][outs])
    U[:, mem] += J.memory[outs]
    for f in FIELDS:
        G = J.delivered[f][outs]
        for k in range(n):
            if not G[:, k].any():
                continue
            if k >= m:
                Uq[:, FIELDS.index(f)] += G[:, k]
            elif d[k] == 0:
                U[:, core[f][k]] += G[:, k]
            else:
                U[:, lines[(f, k)] + int(d[k]) - 1] += G[:, k]
    c = pl.lag_factor()[:m]
    alpha = np.zeros((m, size))
    alpha[np.arange(m), core["acceleration"]] = 1.0 - c
    alpha += c[:, None] * U[:m]
    alpha_q = c[:, None] * Uq[:m]
    P = np.zeros((size, size))
    Q = np.zeros((size, 4))
    i = np.arange(m)
    P[core["position"], core["position"]] = 1.0
    P[core["position"], core["velocity"]] = dt
    P[core["position"]] += 0.5 * dt * dt * alpha
    P[core["velocity"], core["velocity"]] = 1.0
    P[core["velocity"]] += dt * alpha
    P[core["acceleration"]] = alpha
    P[core["command"]] = U[:m]
    P[mem] = U[m:]
    Q[core["position"]] = 0.5 * dt * dt * alpha_q
    Q[core["velocity"]] = dt * alpha_q
    Q[core["acceleration"]] = alpha_q
    Q[core["command"]] = Uq[:m]
    Q[mem] = Uq[m:]
    mode = np.zeros(size)
    mode[core["position"]] = 1.0
    for (f, k), first in lines.items():
        P[first, core[f][k]] = 1.0
        for ell in range(1, int(d[k])):
            P[first + ell, first + ell - 1] = 1.0
        if f == "position":
            mode[first : first + int(d[k])] = 1.0
    del i
    depths = {key: (first, int(d[key[1]])) for key, first in lines.items()}
    return Discrete(P, Q, core["position"], mode, depths)


# --------------------------------------------------------------------------- frequency responses


def response_continuous(sys: Continuous, omega: np.ndarray) -> np.ndarray:
    """Positions (W, N) per unit leader velocity at s = i omega; the last column is the leader's 1/s."""
    out = []
    for w in np.atleast_1d(omega):
        s = 1j * w
        D, _ = characteristic(sys, s)
        ell = np.array([1.0 / s, 1.0, s, s])
        rhs = np.zeros(sys.E.shape[0], dtype=complex)
        for t, Bt in sys.B.items():
            rhs += Bt @ ell * np.exp(-s * t)
        Z = np.linalg.solve(D, rhs)
        out.append(np.append(Z[sys.y], 1.0 / s))
    return np.array(out)


def response_discrete(sys: Discrete, omega: np.ndarray, dt: float, leader_steps: int) -> np.ndarray:
    """Positions (W, N) per unit leader velocity at z = exp(i omega dt); the last column is the
    leader's Heun position dt (z + 1) / (2 (z - 1))."""
    out = []
    eye = np.eye(sys.P.shape[0])
    for w in np.atleast_1d(omega):
        z = np.exp(1j * w * dt)
        X = 0.5 * dt * (z + 1.0) / (z - 1.0)
        acc = (z - 1.0) / dt
        ell = z ** (-float(leader_steps)) * np.array([X, 1.0, acc / z, acc / z])
        S = np.linalg.solve(z * eye - sys.P, sys.Q @ ell)
        out.append(np.append(S[sys.x], X))
    return np.array(out)
