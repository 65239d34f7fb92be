"""String stability on the open road: frequency responses from the leader to every follower.

The leader (index N-1) is an input. For a leader velocity oscillation v_N = v0 + A sin(omega t)
the linearised followers answer, after the transient, with headway oscillations of amplitude
A |H_i(omega)|, where H_i is the transfer function from the leader's velocity to follower i's
headway h_i = x_{i+1} - x_i. The head-to-tail amplification is |h_1 / h_{N-1}|: the last
follower's spacing oscillation over the first follower's (string stable when <= 1).

Two versions: continuous time (s = i omega, delays as exp(-s tau)) and the exact discrete
time of the engine (z = exp(i omega dt), forward Euler velocity + Heun position for every
vehicle including the prescribed leader, delays as z^-d with d = round(tau / dt)).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from platoon_ros.errors import InputError
from platoon_ros.model import stability as st


def _split(
    lin: st.Linearisation,
) -> tuple[int, np.ndarray, np.ndarray, dict[str, tuple[np.ndarray, np.ndarray]]]:
    """Follower-block and leader-column parts of K0 and of each delayed K."""
    m = lin.n_state
    n = lin.terms.count
    if lin.terms.ring:
        raise InputError("frequency responses are for the open road (the leader is the input)")
    K0 = lin.K0[:m, :m]
    B0 = lin.K0[:m, n - 1]
    Ks = {lk: (M[:m, :m], M[:m, n - 1]) for lk, M in lin.K.items()}
    return m, K0, B0, Ks


def position_response(lin: st.Linearisation, omega: Any, dt: float | None = None) -> np.ndarray:
    """Complex amplitudes of the followers' positions per unit leader *velocity* amplitude.

    Shape (len(omega), N - 1). ``dt=None``: continuous time; otherwise the engine's discrete time.
    """
    m, K0, B0, Ks = _split(lin)
    omega = np.atleast_1d(np.asarray(omega, dtype=float))
    c = np.diag(lin.damping[:m])
    out = np.empty((omega.size, m), dtype=complex)
    steps = st.delay_steps(lin, dt) if dt is not None else {}
    for idx, w in enumerate(omega):
        if dt is None:
            s = 1j * w
            shift = {lk: np.exp(-s * lin.delay[lk]) for lk in Ks}
            lhs = s * s * np.eye(m) + s * c  # (s^2 + s C) Y
            leader = 1.0 / s  # Y_N = V_N / s
        else:
            z = np.exp(1j * w * dt)
            shift = {lk: z ** (-steps.get(lk, 0)) for lk in Ks}
            # y_{j+1} = y_j + dt (w_j + w_{j+1}) / 2, w_{j+1} = w_j + dt a_j  =>  Y = P A, W = q Y
            P = dt * dt * (z + 1.0) / (2.0 * (z - 1.0) ** 2)
            q = 2.0 * (z - 1.0) / (dt * (z + 1.0))
            lhs = np.eye(m) / P + q * c
            leader = 0.5 * dt * (z + 1.0) / (z - 1.0)  # the leader's Heun position from its velocity
        K = K0.astype(complex).copy()
        B = B0.astype(complex).copy()
        for lk, (Kf, Bf) in Ks.items():
            K += Kf * shift[lk]
            B += Bf * shift[lk]
        out[idx] = np.linalg.solve(lhs - K, B * leader)
    return out


def headway_response(lin: st.Linearisation, omega: Any, dt: float | None = None) -> np.ndarray:
    """H_i: complex headway amplitude of follower i per unit leader velocity amplitude, (len(omega), N-1)."""
    Y = position_response(lin, omega, dt)
    omega = np.atleast_1d(np.asarray(omega, dtype=float))
    if dt is None:
        leader = 1.0 / (1j * omega)
    else:
        z = np.exp(1j * omega * dt)
        leader = 0.5 * dt * (z + 1.0) / (z - 1.0)
    ahead = np.concatenate([Y[:, 1:], leader[:, None]], axis=1)
    return np.asarray(ahead - Y)


def gap_response(lin: st.Linearisation, omega: Any, dt: float | None = None) -> np.ndarray:
    """Complex amplitude of every term's perceived gap per unit leader velocity amplitude, (len(omega), terms)."""
    Y = position_response(lin, omega, dt)
    omega = np.atleast_1d(np.asarray(omega, dtype=float))
    t = lin.terms
    steps = st.delay_steps(lin, dt) if dt is not None else {}
    out = np.empty((omega.size, t.sensitivity.size), dtype=complex)
    for idx, w in enumerate(omega):
        if dt is None:
            leader = 1.0 / (1j * w)
            shift = {lk: np.exp(-1j * w * tau) for lk, tau in lin.delay.items()}
        else:
            z = np.exp(1j * w * dt)
            leader = 0.5 * dt * (z + 1.0) / (z - 1.0)
            shift = {lk: z ** (-steps.get(lk, 0)) for lk in lin.delay}
        y = np.append(Y[idx], leader)
        sh = np.array([shift.get(lk, 1.0) for lk in t.link])
        out[idx] = (y[t.sender] * sh - y[t.receiver]) / t.divisor
    return out


def head_to_tail(lin: st.Linearisation, omega: Any, dt: float | None = None) -> np.ndarray:
    """|h_1 / h_{N-1}| against omega: the last follower's spacing amplitude over the first follower's."""
    H = headway_response(lin, omega, dt)
    return np.asarray(np.abs(H[:, 0] / H[:, -1]))


def predicted_amplitudes(lin: st.Linearisation, amplitude: float, period: float, dt: float | None = None) -> np.ndarray:
    """Steady-state headway amplitude (m) of each follower 1..N-1 for the leader's A sin(2 pi t / p)."""
    return np.asarray(amplitude * np.abs(headway_response(lin, 2.0 * np.pi / period, dt)[0]))


def linear_range(
    lin: st.Linearisation, V: Any, amplitude: float, period: float, dt: float | None = None
) -> tuple[float, float, bool]:
    """Predicted extreme perceived gaps (min, max over terms) and whether V' stays what the linearisation used.

    Returns (lowest gap, highest gap, within) where ``within`` is true when, at every term,
    V' at g* +- |g~| (sampled on the interval) equals V'(g*) to 1e-9 (exactly linear V) —
    the triangular V_I is linear between l/rho_max and l/rho_c.
    """
    if lin.equilibrium is None:
        raise InputError("linear_range: the linearisation has no equilibrium (linearise_about gives one)")
    g = lin.equilibrium.gap
    amp = amplitude * np.abs(gap_response(lin, 2.0 * np.pi / period, dt)[0])
    lo, hi = g - amp, g + amp
    within = True
    for gl, gh, s0 in zip(lo, hi, lin.slope):
        samples = np.asarray(V.derivative(np.linspace(gl, gh, 201)))
        if np.max(np.abs(samples - s0)) > 1e-9:
            within = False
    return float(lo.min()), float(hi.max()), within


def measured_amplitudes(time: Any, headway: Any, period: float, window: float | None = None) -> np.ndarray:
    """Amplitude of each column of ``headway`` at the leader's frequency, by least squares.

    Fits c + p cos(omega t) + q sin(omega t) over the last ``window`` seconds (default: the
    longer of 20 s and one period, which keeps clear of the start's transient in a 60 s run)
    and returns hypot(p, q).
    """
    time = np.asarray(time, dtype=float)
    headway = np.asarray(headway, dtype=float)
    window = max(20.0, period) if window is None else window
    keep = time >= time[-1] - window
    w = 2.0 * np.pi / period
    t = time[keep]
    X = np.column_stack([np.ones(t.size), np.cos(w * t), np.sin(w * t)])
    coef = np.linalg.lstsq(X, headway[keep], rcond=None)[0]
    return np.asarray(np.hypot(coef[1], coef[2]))
