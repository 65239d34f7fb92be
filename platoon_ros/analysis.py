"""Series and metrics of a run, from arrays alone (pure numpy, no ROS, no files).

A run's states are arrays of shape (states, N) for vehicles 1..N (vehicle N leads). :func:`series`
turns them and the run's resolved scenario into a :class:`Series` (headways and the equilibrium the
deviations are measured from); :func:`analyze` computes every metric into a dict whose keys are
stable and documented (docs/reference/metrics.md). Each metric is also a function of plain arrays,
checked on hand-built series with known answers. :func:`run_metrics` computes them for many runs at
once ((T, R, C) arrays: ``platoon sweep``); ``analyze`` is it with one run: the same bits either way.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from platoon_ros.analysis_runs import (
    _collision_lists,
    _collision_starts,
    _converge_times,
    _first_at,
    _growth_rates,
    _last_outside,
    _max_abs_runs,
    _per_run,
    _select,
    _time_std,
)
from platoon_ros.analysis_table import SUMMARY_COLUMNS, comparison_table  # noqa: F401 (re-exported)
from platoon_ros.model.optimal_velocity import make_optimal_velocity
from platoon_ros.model.platoon import headways
from platoon_ros.model.spec import Scenario

DEFAULT_TRANSIENT = 10.0  # s: windowed metrics ignore t < this
DEFAULT_EPSILON = 0.1  # m: convergence band around the equilibrium headway
NEUTRAL_RATE = 1e-3  # 1/s: |growth rate| up to this is neither stable nor unstable
CONVERGE_HOLD = 5.0  # s: converged only if inside the band for at least this long at the end


@dataclass(frozen=True)
class Series:
    """A run's time series. ``headway[:, k]`` is vehicle k+1's; columns in ``considered`` are analysed.

    On the ring every vehicle is considered; on the open road the leader has no headway
    (NaN) and only the followers 1..N-1 are.
    """

    name: str
    model: str
    a: float
    b: float
    road: str
    time: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    headway: np.ndarray
    vehicle_length: float
    equilibrium_headway: float
    equilibrium_velocity: float
    considered: np.ndarray  # 0-based column indices of the vehicles whose headways are analysed
    ring_length: float | None = None  # None on the open road

    @property
    def count(self) -> int:
        return self.position.shape[1]

    @property
    def dt(self) -> float:
        return float(self.time[1] - self.time[0]) if self.time.size > 1 else 0.0


def series(scenario: Scenario, time, position, velocity, acceleration) -> Series:
    """A Series of one run from its resolved scenario and (states, N) arrays."""
    ring = scenario.road.ring
    length = scenario.road.length if ring else None
    position = np.asarray(position, dtype=float)
    n = position.shape[1]
    h_eq = float(scenario.initial.headway)
    if ring:
        v_eq = float(make_optimal_velocity(scenario.optimal_velocity, scenario.vehicles.length)(h_eq))
    else:
        v_eq = float(scenario.leader.v0 or 0.0)
    params = scenario.model.params
    return Series(
        name=scenario.name,
        model=scenario.model.type,
        a=float(params.get("a", math.nan)),  # laws without a sensitivity (idm, acc, ...): NaN
        b=float(params.get("b", 0.0)),
        road=scenario.road.type,
        time=np.asarray(time, dtype=float),
        position=position,
        velocity=np.asarray(velocity, dtype=float),
        acceleration=np.asarray(acceleration, dtype=float),
        headway=headways(position, length),
        vehicle_length=float(scenario.vehicles.length),
        equilibrium_headway=h_eq,
        equilibrium_velocity=v_eq,
        considered=np.arange(n if ring else n - 1),
        ring_length=length,
    )


# --- metrics of plain arrays -------------------------------------------------------------
# Each works on one run's (T, C) arrays through the helpers below, which take R runs as (T, R, C),
# as ``run_metrics`` does: one definition, so a run in a batch has the bits of the run alone.


def window(time: np.ndarray, transient: float) -> np.ndarray:
    """Boolean mask of the samples at t >= transient (all samples when none would be left)."""
    mask = np.asarray(time) >= transient - 1e-9
    return mask if mask.any() else np.ones_like(mask, dtype=bool)


def oscillation_std(values: np.ndarray, time: np.ndarray, transient: float = 0.0) -> np.ndarray:
    """Population standard deviation of each column over t >= transient."""
    return _time_std(np.ascontiguousarray(values, dtype=float)[_select(window(time, transient))])


def peak_to_peak(values: np.ndarray, time: np.ndarray, transient: float = 0.0) -> np.ndarray:
    """max - min of each column over t >= transient."""
    w = np.asarray(values, dtype=float)[_select(window(time, transient))]
    return w.max(axis=0) - w.min(axis=0)


def minimum(values: np.ndarray, time: np.ndarray) -> tuple[float, int, float]:
    """(smallest value, its 0-based column, its time) over the whole series."""
    v = np.asarray(values, dtype=float)[:, None, :]
    low, step, col = _first_at(v, _per_run(np.fmin, v))
    return float(low[0]), int(col[0]), float(time[step[0]])


def collisions(headway: np.ndarray, time: np.ndarray, vehicle_length: float) -> list[dict]:
    """Each episode of a headway below ``vehicle_length``: where it starts (one per episode).

    Entries are ``{"vehicle", "step", "time_s", "headway_m"}`` with vehicle 1-based, sorted
    by step then vehicle. NaN headways (the open-road leader) never collide.
    """
    h = np.asarray(headway, dtype=float)[:, None, :]
    return _collision_lists(h, _collision_starts(h, vehicle_length), time)[0]


def time_to_converge(deviation: np.ndarray, time: np.ndarray, epsilon: float, hold: float = 0.0) -> float | None:
    """The first time after which every |deviation| stays <= epsilon to the end of the series.

    None if the series ends outside the band, or has been inside it for less than ``hold``
    seconds at the end (a wave passing through the band at the last sample is not convergence).
    """
    dev = np.asarray(deviation, dtype=float)[:, None, :]
    return _converge_times(_last_outside(dev, 0.0, dev[:0], dev.shape[0], epsilon), time, hold)[0]


def max_abs(values: np.ndarray) -> tuple[float, int]:
    """(max |value|, its 0-based column)."""
    v = np.asarray(values, dtype=float)[:, None, :]
    top, _step, col = _first_at(np.abs(v), _max_abs_runs(v))
    return float(top[0]), int(col[0])


def jerk(acceleration: np.ndarray, dt: float) -> np.ndarray:
    """Finite-difference jerk (a_{j+1} - a_j) / dt, one row fewer than ``acceleration``."""
    return np.diff(np.asarray(acceleration, dtype=float), axis=0) / dt


def growth_rate(deviation: np.ndarray, time: np.ndarray, transient: float = 0.0) -> float:
    """Perturbation growth rate sigma (1/s): half the least-squares slope of ln E(t) on t >= transient.

    E(t) = sum over columns of deviation^2 (the deviation energy), so a perturbation that
    behaves like exp(sigma t) gives sigma: > 0 grows, < 0 decays. NaN when E vanishes
    somewhere in the window or fewer than two samples are left.
    """
    sel = _select(window(time, transient))
    dev = np.ascontiguousarray(deviation, dtype=float)[:, None, :]
    return float(_growth_rates(dev[sel], np.asarray(time)[sel])[0])


def stability(rate: float | None) -> bool | None:
    """True if the growth rate is below -NEUTRAL_RATE, False above +NEUTRAL_RATE, None (neutral) between."""
    if rate is None or math.isnan(rate) or abs(rate) <= NEUTRAL_RATE:
        return None
    return rate < 0


def run_metrics(
    time: np.ndarray,
    headway: np.ndarray,
    acceleration: np.ndarray,
    equilibrium_headway: float | np.ndarray,
    vehicle_length: float,
    ring: bool,
    transient: float = DEFAULT_TRANSIENT,
    epsilon: float = DEFAULT_EPSILON,
    locate: bool = True,
) -> dict[str, Any]:
    """The array metrics of R runs on one time base, computed across runs: ``headway`` (T, R, C)
    of the analysed columns, ``acceleration`` (T, R, N), ``equilibrium_headway`` a float or one per
    run. Per-run arrays and lists; ``analyze`` is this with R = 1, and every run's values are the
    bits it has alone. ``locate``: also where the minimum and maxima are and each collision."""
    time = np.asarray(time, dtype=float)
    h = np.ascontiguousarray(headway, dtype=float)  # C order: the sums' order depends on the layout
    a = np.asarray(acceleration, dtype=float)
    runs, cols = h.shape[1], h.shape[2]
    h_eq = np.asarray(equilibrium_headway, dtype=float)
    eq = h_eq[None, :, None] if h_eq.ndim else h_eq
    sel = _select(window(time, transient))
    windowed = bool((time >= transient - 1e-9).any())
    w = h[sel]
    std = _time_std(w)  # (R, C)
    p2p = w.max(axis=0) - w.min(axis=0)
    min_h = _per_run(np.fmin, h)
    # only a run whose minimum is below the length (or all NaN) can collide: the others skip the scan
    hit = np.flatnonzero(~(min_h >= vehicle_length))
    h_hit = h if hit.size == runs else h[:, hit]
    starts = _collision_starts(h_hit, vehicle_length)
    count = np.zeros(runs, dtype=np.int64)
    count[hit] = starts.sum(axis=0, dtype=np.int64).sum(axis=1)
    # the deviations of the window (t >= transient, to the end: the growth rate's) computed once,
    # also the last rows the convergence scan reads; a window that is not the series' tail: none
    tail = sel.start if isinstance(sel, slice) and sel.stop == h.shape[0] else h.shape[0]
    dev_tail = h[tail:] - eq
    if windowed:
        rate = _growth_rates(dev_tail if tail < h.shape[0] else h[sel] - eq, time[sel])
    else:
        rate = np.full(runs, math.nan)
    out: dict[str, Any] = {
        "windowed": windowed,
        "std": std,
        "peak_to_peak": p2p,
        "headway_std": std.mean(axis=1),
        "peak_to_peak_max": p2p.max(axis=1),
        "min_headway": min_h,
        "collision_count": count,
        "converge_time": _converge_times(_last_outside(h, h_eq, dev_tail, tail, epsilon), time, CONVERGE_HOLD),
        "max_abs_acceleration": _max_abs_runs(a),
        "growth_rate": rate,
    }
    steps = time.size
    dt = float(time[1] - time[0]) if steps > 1 else 1.0
    if locate or not dt > 0:
        jerks = np.diff(a, axis=0) / dt
        out["max_abs_jerk"] = _max_abs_runs(jerks) if steps > 1 else np.zeros(runs)
    else:  # max |d / dt| = max |d| / dt exactly: rounding a quotient by dt > 0 is monotonic
        out["max_abs_jerk"] = _max_abs_runs(np.diff(a, axis=0)) / dt if steps > 1 else np.zeros(runs)
    amp: list[float | None] = [None] * runs
    if windowed and not ring and cols >= 2:
        amp = [float(std[r, 0] / std[r, -1]) if std[r, -1] > 0 else None for r in range(runs)]
    out["amplification"] = amp
    if locate:
        _, out["min_step"], out["min_column"] = _first_at(h, out["min_headway"])
        lists: list[list[dict]] = [[] for _ in range(runs)]
        for r, episodes in zip(hit.tolist(), _collision_lists(h_hit, starts, time)):
            lists[r] = episodes
        out["collisions"] = lists
        _, _, out["max_abs_acceleration_column"] = _first_at(np.abs(a), out["max_abs_acceleration"])
        if steps > 1:
            _, _, out["max_abs_jerk_column"] = _first_at(np.abs(jerks), out["max_abs_jerk"])
        else:
            out["max_abs_jerk_column"] = np.zeros(runs, dtype=int)
    return out


def table_columns(m: Mapping[str, Any]) -> dict[str, list]:
    """The scalar metrics of ``run_metrics`` as ``analyze``'s JSON values, one list per key (None
    where analyze gives null): the sweep table's columns, and ``analyze``'s own values."""
    windowed = m["windowed"]
    rate = [None if math.isnan(r) else r for r in m["growth_rate"].tolist()]
    return {
        "headway_std_m": m["headway_std"].tolist() if windowed else [None] * len(rate),
        "headway_peak_to_peak_m": m["peak_to_peak_max"].tolist() if windowed else [None] * len(rate),
        "min_headway_m": m["min_headway"].tolist(),
        "collision_count": m["collision_count"].tolist(),
        "converge_time_s": list(m["converge_time"]),
        "max_abs_acceleration_mps2": m["max_abs_acceleration"].tolist(),
        "max_abs_jerk_mps3": m["max_abs_jerk"].tolist(),
        "growth_rate_per_s": rate,
        "stable": [stability(r) for r in rate],
        "amplification": list(m["amplification"]),
    }


# --- everything at once ------------------------------------------------------------------


def analyze(s: Series, transient: float = DEFAULT_TRANSIENT, epsilon: float = DEFAULT_EPSILON) -> dict:
    """Every metric of a run as a dict of plain JSON values (keys: README "Analysis metrics"):
    ``run_metrics`` of a batch of one."""
    cols, one = s.considered, (slice(None), None)  # (T, 1, C): a batch of one run
    args = (s.headway[:, cols][one], s.acceleration[one], s.equilibrium_headway, s.vehicle_length)
    m = run_metrics(s.time, *args, s.road == "ring", transient, epsilon)
    row = {k: v[0] for k, v in table_columns(m).items()}
    # a run that ends before the transient has no windowed metrics: undefined (None, "-"), never 0
    windowed = m["windowed"]

    def per_vehicle(values: np.ndarray) -> list:
        out: list = [None] * s.count
        if windowed:
            for k, v in zip(cols, values):
                out[int(k)] = float(v)
        return out

    return {
        "name": s.name,
        "model": s.model,
        "a": s.a,
        "b": s.b,
        "road": s.road,
        "vehicles": s.count,
        "duration_s": float(s.time[-1] - s.time[0]),
        "states": int(s.time.size),
        "transient_s": float(transient),
        "epsilon_m": float(epsilon),
        "equilibrium_headway_m": s.equilibrium_headway,
        "equilibrium_velocity_mps": s.equilibrium_velocity,
        "headway_std_m": row["headway_std_m"],
        "headway_std_by_vehicle_m": per_vehicle(m["std"][0]),
        "headway_peak_to_peak_m": row["headway_peak_to_peak_m"],
        "headway_peak_to_peak_by_vehicle_m": per_vehicle(m["peak_to_peak"][0]),
        "min_headway_m": row["min_headway_m"],
        "min_headway_vehicle": int(cols[m["min_column"][0]]) + 1,
        "min_headway_time_s": float(s.time[m["min_step"][0]]),
        "collision_count": row["collision_count"],
        "collisions": [{**c, "vehicle": int(cols[c["vehicle"] - 1]) + 1} for c in m["collisions"][0]],
        "converge_time_s": row["converge_time_s"],
        "max_abs_acceleration_mps2": row["max_abs_acceleration_mps2"],
        "max_abs_acceleration_vehicle": int(m["max_abs_acceleration_column"][0]) + 1,
        "max_abs_jerk_mps3": row["max_abs_jerk_mps3"],
        "max_abs_jerk_vehicle": int(m["max_abs_jerk_column"][0]) + 1,
        "growth_rate_per_s": row["growth_rate_per_s"],
        "stable": row["stable"],
        "amplification": row["amplification"],
    }
