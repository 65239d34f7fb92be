"""String stability of any controller on the open road: frequency responses of ``model.linear``'s
numerical linearisation, continuous time and the engine's exact discrete time.

The leader (index N - 1) is the input: its velocity oscillates with unit complex amplitude at
omega. Follower i's linearised command is

    u_i = X_i y_i + W_i y_i' + sum_k E_k (Gp[i, k] y_k + Gv[i, k] y_k' + Ga[i, k] a_k),

E_k the delay of sender k's link: exp(-s tau_k) in continuous time (s = i omega); z^-d_k in
discrete time (z = exp(i omega dt), and the acceleration a message carries is one step older:
z^-(d_k + 1)). Continuous time: s^2 (1 + lag s) Y = U. Discrete time: the engine's integrator,
Y = P A with P = dt^2 (z + 1) / (2 (z - 1)^2), W = q Y, q = 2 (z - 1) / (dt (z + 1)); the
leader's position follows its velocity by the same Heun rule, Y_N = dt (z + 1) / (2 (z - 1)).

Ratios (``model.string_stability``'s definitions): predecessor to follower |Y_i / Y_{i+1}|, leader
to follower |Y_i / Y_N|, and head to tail |H_1 / H_{N-1}| with headways H_i = Y_{i+1} - Y_i.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from platoon_ros.errors import InputError
from platoon_ros.model.linear_equilibrium import LinearModel

TOLERANCE = 1e-9  # a peak of 1 + 1e-9 still counts as <= 1 (rounding)


def position_response(lm: LinearModel, omega: Any, discrete: bool) -> np.ndarray:
    """Complex position amplitudes of every vehicle per unit leader velocity, (len(omega), N); the
    leader's column is its own (Heun) position."""
    pl, J = lm.assembly, lm.jacobian
    if pl.ring:
        raise InputError("frequency responses are for the open road (the leader is the input)")
    if discrete and lm.lag_tau > 0:
        raise NotImplementedError("the engine has no actuator lag yet: its discrete response is not defined")
    n, m, dt = pl.n, pl.n - 1, pl.dt
    w = np.atleast_1d(np.asarray(omega, dtype=float))
    z: Any
    if discrete:
        z = np.exp(1j * w * dt)
        shift = z[:, None] ** (-lm.delay_steps[None, :].astype(float))  # (W, N)
        lhs_own = 2.0 * (z - 1.0) ** 2 / (dt * dt * (z + 1.0))  # 1 / P
        vel = 2.0 * (z - 1.0) / (dt * (z + 1.0))  # q
        acc_msg = lhs_own / z  # a one step older
        leader = 0.5 * dt * (z + 1.0) / (z - 1.0)
    else:
        s: Any = 1j * w
        shift = np.exp(-s[:, None] * lm.tau[None, :])
        lhs_own = s * s * (1.0 + lm.lag_tau * s)
        vel, acc_msg, leader = s, s * s, 1.0 / s
    coupling = (
        J.delivered["position"][None]
        + vel[:, None, None] * J.delivered["velocity"][None]
        + acc_msg[:, None, None] * J.delivered["acceleration"][None]
    ) * shift[:, None, :]  # (W, N, N)
    M = -coupling[:, :m, :m]
    idx = np.arange(m)
    M[:, idx, idx] += lhs_own[:, None] - J.own_position[None, :m] - vel[:, None] * J.own_velocity[None, :m]
    rhs = coupling[:, :m, n - 1] * leader[:, None]
    Y = np.linalg.solve(M, rhs[..., None])[..., 0]
    return np.concatenate([Y, leader[:, None]], axis=1)


def ratios(Y: np.ndarray) -> dict[str, np.ndarray]:
    """|Gamma| against omega: 'predecessor' (W, N-1), 'leader' (W, N-1), 'head_to_tail' (W,)."""
    H = Y[:, 1:] - Y[:, :-1]
    with np.errstate(divide="ignore", invalid="ignore"):  # a follower that tracks exactly: |x / 0| = inf
        return {
            "predecessor": np.abs(Y[:, :-1] / Y[:, 1:]),
            "leader": np.abs(Y[:, :-1] / Y[:, -1:]),
            "head_to_tail": np.abs(H[:, 0] / H[:, -1]),
        }


@dataclass(frozen=True)
class Peak:
    value: float  # max over omega (and followers) of |Gamma|
    omega: float  # where (rad/s)
    follower: int  # which follower (vehicle number 1..N-1; 0 for head to tail)

    @property
    def stable(self) -> bool:
        return self.value <= 1.0 + TOLERANCE

    def as_dict(self) -> dict[str, Any]:
        return {"max": self.value, "omega": self.omega, "follower": self.follower, "string_stable": self.stable}


@dataclass(frozen=True)
class StringStability:
    """Peaks of |Gamma| for one time base ('continuous' or 'discrete')."""

    time: str
    head_to_tail: Peak
    predecessor: Peak
    leader: Peak
    leader_per_follower: np.ndarray  # max over omega of |Y_i / Y_N|, followers 1..N-1

    @property
    def stable(self) -> bool:
        """The README's verdict: head-to-tail max |h_1 / h_{N-1}| <= 1."""
        return self.head_to_tail.stable

    def as_dict(self) -> dict[str, Any]:
        return {
            "time": self.time,
            "string_stable": self.stable,
            "head_to_tail": self.head_to_tail.as_dict(),
            "predecessor": self.predecessor.as_dict(),
            "leader": self.leader.as_dict(),
            "leader_per_follower": self.leader_per_follower.tolist(),
        }


def default_omega(dt: float, discrete: bool, count: int = 600) -> np.ndarray:
    """Log-spaced from 1e-3 rad/s to 20 rad/s (below Nyquist pi/dt in discrete time)."""
    top = min(20.0, 0.999 * np.pi / dt) if discrete else 20.0
    return np.geomspace(1e-3, top, count)


def _peak(response: Callable[[np.ndarray], np.ndarray], omega: np.ndarray, key: str, values: np.ndarray) -> Peak:
    """The grid maximum, refined by zooming (3 times, 64 points) between its grid neighbours."""
    col = values if values.ndim == 2 else values[:, None]
    j, c = (int(i) for i in np.unravel_index(int(np.nanargmax(col)), col.shape))
    best, where = float(col[j, c]), float(omega[j])
    lo, hi = float(omega[max(j - 1, 0)]), float(omega[min(j + 1, omega.size - 1)])
    for _ in range(3):
        if not hi > lo:
            break
        grid = np.linspace(lo, hi, 64)
        r = ratios(response(grid))[key]
        r = r if r.ndim == 2 else r[:, None]
        k = int(np.nanargmax(r[:, c]))
        if r[k, c] > best:
            best, where = float(r[k, c]), float(grid[k])
        lo, hi = float(grid[max(k - 1, 0)]), float(grid[min(k + 1, grid.size - 1)])
    return Peak(best, where, 0 if values.ndim == 1 else int(c) + 1)


def peaks(response: Callable[[np.ndarray], np.ndarray], omega: np.ndarray, time: str) -> StringStability:
    """The peaks of every ratio of ``response`` (positions (W, N) at omega) over the grid ``omega``."""
    r = ratios(response(omega))
    return StringStability(
        time,
        _peak(response, omega, "head_to_tail", r["head_to_tail"]),
        _peak(response, omega, "predecessor", r["predecessor"]),
        _peak(response, omega, "leader", r["leader"]),
        np.nanmax(r["leader"], axis=0),
    )


def string_stability(lm: LinearModel, discrete: bool, omega: Any = None) -> StringStability:
    omega = default_omega(lm.assembly.dt, discrete) if omega is None else np.asarray(omega, dtype=float)
    return peaks(lambda w: position_response(lm, w, discrete), omega, "discrete" if discrete else "continuous")


__all__ = ["position_response", "ratios", "peaks", "string_stability", "StringStability", "Peak"]
