"""The numerics the linear analyses share: for the equilibria (``linear_equilibrium``,
``linear_platoon``, ``linear_ring``) the argument checks, the scalar root scan and the continuation
in the delay; for the spectra (``stability``, ``delay``, ``linear_systems``, ``linear``) Newton on
det Delta(s) = 0 and the deflation of a known eigenvector."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np
from scipy import optimize

from platoon_ros.errors import InputError

S = TypeVar("S")  # what a continuation carries from one delay to the next


class EquilibriumError(InputError):
    """No equilibrium was found for the given law, V and road (one line)."""


def is_number(x: Any) -> bool:
    return not isinstance(x, bool) and isinstance(x, (int, float)) and math.isfinite(x)


def check_road(ring_length: float | None, dt: float, vehicle_length: float) -> None:
    """The road, time step and vehicle length of a linearised platoon, each checked (one line each)."""
    if ring_length is not None and not (is_number(ring_length) and ring_length > 0):
        raise InputError(f"ring_length = {ring_length!r}: must be a finite number > 0 (or None: open road)")
    if not (is_number(dt) and dt > 0):
        raise InputError(f"dt = {dt!r}: must be a finite number > 0")
    if not (is_number(vehicle_length) and vehicle_length >= 0):
        raise InputError(f"vehicle_length = {vehicle_length!r}: must be a finite number >= 0")


def bracket_root(f_batch: Callable[[np.ndarray], np.ndarray], centre: float, scale: float, label: str) -> float:
    """The root of a scalar function nearest ``centre``: one vectorised scan of centre +- scale 2^k,
    then Brent. ``f_batch`` maps an array of arguments to an array of values."""
    offsets = scale * 2.0 ** np.arange(-30, 31)
    grid = np.concatenate([centre - offsets[::-1], [centre], centre + offsets])
    vals = f_batch(grid)
    if not np.all(np.isfinite(vals)):
        vals = np.where(np.isfinite(vals), vals, np.nan)
    exact = np.nonzero(vals == 0.0)[0]
    change = np.nonzero(np.sign(vals[:-1]) * np.sign(vals[1:]) < 0)[0]
    if exact.size and (
        not change.size or np.min(np.abs(grid[exact] - centre)) <= np.min(np.abs(grid[change] - centre))
    ):
        return float(grid[exact[np.argmin(np.abs(grid[exact] - centre))]])
    if not change.size:
        raise EquilibriumError(f"no {label} makes the commanded acceleration 0 (searched {grid[0]:g}..{grid[-1]:g})")
    j = change[np.argmin(np.abs(0.5 * (grid[change] + grid[change + 1]) - centre))]
    return float(
        optimize.brentq(
            lambda s: float(f_batch(np.array([s]))[0]),
            grid[j],
            grid[j + 1],
            xtol=1e-14,
            rtol=4 * np.finfo(float).eps,
            maxiter=200,
        )
    )


def continue_in_delay(solve: Callable[[S, float], tuple[S, bool]], start: S, tau: np.ndarray, max_step: float) -> S:
    """From no delay to ``tau``: ``solve(state, f)`` is Newton at delays f * tau; the step in f is at most
    ``max_step``, doubled after a success and halved after a failure (given up below 1e-4)."""
    state, ok = solve(start, 0.0)
    frac, step = 0.0, max_step
    while ok and frac < 1.0 and np.any(tau > 0):
        target = min(1.0, frac + step)
        trial, good = solve(state, target)
        if good:
            state, frac, step = trial, target, min(2.0 * step, max_step)
        else:
            step *= 0.5
            ok = step > 1e-4
    if not ok:
        raise EquilibriumError(
            f"Newton found no relative equilibrium on the ring (delays {tau[-1]:g} s leader, {tau[0]:g} s predecessor)"
        )
    return state


def newton_det(
    characteristic: Callable[[complex], tuple[np.ndarray, np.ndarray]], s0: complex, tol: float, iters: int
) -> tuple[complex, bool]:
    """Newton on det Delta(s) = 0 from s0, ``characteristic(s)`` giving (Delta, dDelta/ds): the step
    1 / tr(Delta^-1 dDelta); returns (root, converged)."""
    s = complex(s0)
    for _ in range(iters):
        D, dD = characteristic(s)
        try:
            step = 1.0 / np.trace(np.linalg.solve(D, dD))
        except np.linalg.LinAlgError:
            return s, True  # Delta exactly singular: s is a root
        s -= step
        if abs(step) < tol * max(1.0, abs(s)):
            return s, True
    return s, False


def deflate_eigenvector(matrix: np.ndarray, vector: np.ndarray) -> np.ndarray:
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
