"""The table's metrics of many runs at once: ``analysis.analyze``'s numbers, bit for bit, from
(steps + 1, runs, N) histories with numpy calls across runs instead of one series per run.

Every metric is the same operations as ``analysis`` (elementwise, sums in the same order, or
order-free minima, maxima and counts), so the values are identical; ``test/test_sweep_spec.py`` compares them with
``analysis.analyze`` of each run, bit for bit. Only the least-squares growth rate stays one
``numpy.polyfit`` per run (a multi-column fit solves in another order).
"""

from __future__ import annotations

import math

import numpy as np

from platoon_ros import analysis
from platoon_ros.model.optimal_velocity import make_optimal_velocity
from platoon_ros.model.spec import Scenario


def metric_key(s: Scenario) -> tuple:
    """Runs with equal keys share everything the metrics read from the scenario besides the arrays."""
    return (
        s.road.type,
        s.road.length,
        float(s.initial.headway),
        float(s.vehicles.length),
        s.optimal_velocity.type,
        repr(sorted(s.optimal_velocity.params.items())),
        repr(s.leader.v0),
    )


def analyze_many(
    s: Scenario,
    time: np.ndarray,
    position: np.ndarray,
    acceleration: np.ndarray,
    transient: float = analysis.DEFAULT_TRANSIENT,
    epsilon: float = analysis.DEFAULT_EPSILON,
) -> list[dict]:
    """Per run (axis 1 of the (T, R, N) arrays): the metrics ``analysis.analyze`` gives that run,
    for every key the sweep table holds. ``s`` is any of the runs' scenarios (equal ``metric_key``)."""
    ring = s.road.ring
    length = s.road.length if ring else None
    n = position.shape[2]
    h_eq = float(s.initial.headway)
    vehicle_length = float(s.vehicles.length)
    if ring:
        make_optimal_velocity(s.optimal_velocity, s.vehicles.length)  # the same checks as series()
    cols = np.arange(n if ring else n - 1)
    # (T, R, C), C-contiguous: a sum over time or over vehicles then adds in the order it does on
    # one run's (T, C) series (a strided layout, as a column slice leaves, sums in another order).
    # min, max, comparisons and counts do not depend on the order.
    h = _headways(np.asarray(position, dtype=float), length)
    if not ring:
        h = np.ascontiguousarray(h[:, :, cols])
    runs = h.shape[1]
    dev = h - h_eq
    m = analysis.window(time, transient)
    w = h[m]
    std = w.std(axis=0)  # (R, C)
    p2p = w.max(axis=0) - w.min(axis=0)
    h_min = np.nanmin(h, axis=(0, 2))
    below = h < vehicle_length
    starts = below.copy()
    starts[1:] &= ~below[:-1]
    hits = starts.sum(axis=(0, 2))
    outside = np.any(np.abs(dev) > epsilon, axis=2).T  # (R, T)
    a = np.asarray(acceleration, dtype=float)
    acc_max = _max_abs(a)
    if time.size > 1:
        dt = float(time[1] - time[0])
        jerk_max = _max_abs(np.diff(a, axis=0) / dt)
    else:
        jerk_max = np.zeros(runs)
    energy = np.sum(dev[m] ** 2, axis=2).T  # (R, W)
    t = np.asarray(time, dtype=float)[m]
    headway_std = std.mean(axis=1)
    out = []
    for r in range(runs):
        rate = math.nan
        if t.size >= 2 and np.all(energy[r] > 0):
            rate = float(np.polyfit(t, np.log(energy[r]), 1)[0] / 2.0)
        amplification = None
        if not ring and len(cols) >= 2 and std[r, -1] > 0:
            amplification = float(std[r, 0] / std[r, -1])
        out.append(
            {
                "headway_std_m": float(headway_std[r]),
                "headway_peak_to_peak_m": float(p2p[r].max()),
                "min_headway_m": float(h_min[r]),
                "collision_count": int(hits[r]),
                "converge_time_s": _converge(outside[r], time),
                "max_abs_acceleration_mps2": float(acc_max[r]),
                "max_abs_jerk_mps3": float(jerk_max[r]),
                "growth_rate_per_s": None if math.isnan(rate) else rate,
                "stable": analysis.stability(rate),
                "amplification": amplification,
            }
        )
    return out


def _headways(position: np.ndarray, ring_length: float | None) -> np.ndarray:
    """``platoon.headways(position, ring_length)``, the same values: one contiguous shifted
    subtraction over the flat array (whose wrapped-around last column is then overwritten)."""
    x = np.ascontiguousarray(position)
    h = np.empty_like(x)
    xf, hf = x.reshape(-1), h.reshape(-1)
    np.subtract(xf[1:], xf[:-1], out=hf[:-1])
    h[..., -1] = x[..., 0] + ring_length - x[..., -1] if ring_length is not None else np.nan
    return h


def _max_abs(values: np.ndarray) -> np.ndarray:
    """max |v| over axes 0 and 2, NaN ignored (as ``nanargmax``): max(max v, -min v), exactly."""
    return np.fmax(np.fmax.reduce(values, axis=(0, 2)), -np.fmin.reduce(values, axis=(0, 2)))


def _converge(outside: np.ndarray, time: np.ndarray) -> float | None:
    """``analysis.time_to_converge`` from its ``outside`` mask (hold: ``analysis.CONVERGE_HOLD``)."""
    if not outside.any():
        return float(time[0])
    last = int(np.nonzero(outside)[0][-1])
    if last + 1 >= len(time) or time[-1] - time[last + 1] < analysis.CONVERGE_HOLD - 1e-9:
        return None
    return float(time[last + 1])
