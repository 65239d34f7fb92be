"""Series and metrics of a run, from arrays alone (pure numpy, no ROS, no files).

A run's states are arrays of shape (states, N) for vehicles 1..N (vehicle N leads).
:func:`series` turns them and the run's resolved scenario into a :class:`Series`
(headways and the equilibrium the deviations are measured from); :func:`analyze`
computes every metric into a dict whose keys are stable and documented in the README
("Analysis metrics"). Each metric is also a function of plain arrays, so it can be
checked on hand-built series with known answers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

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


def window(time: np.ndarray, transient: float) -> np.ndarray:
    """Boolean mask of the samples at t >= transient (all samples when none would be left)."""
    mask = np.asarray(time) >= transient - 1e-9
    return mask if mask.any() else np.ones_like(mask, dtype=bool)


def oscillation_std(values: np.ndarray, time: np.ndarray, transient: float = 0.0) -> np.ndarray:
    """Population standard deviation of each column over t >= transient."""
    return np.asarray(values, dtype=float)[window(time, transient)].std(axis=0)


def peak_to_peak(values: np.ndarray, time: np.ndarray, transient: float = 0.0) -> np.ndarray:
    """max - min of each column over t >= transient."""
    w = np.asarray(values, dtype=float)[window(time, transient)]
    return w.max(axis=0) - w.min(axis=0)


def minimum(values: np.ndarray, time: np.ndarray) -> tuple[float, int, float]:
    """(smallest value, its 0-based column, its time) over the whole series."""
    v = np.asarray(values, dtype=float)
    j, k = np.unravel_index(int(np.nanargmin(v)), v.shape)
    return float(v[j, k]), int(k), float(time[j])


def collisions(headway: np.ndarray, time: np.ndarray, vehicle_length: float) -> list[dict]:
    """Each episode of a headway below ``vehicle_length``: where it starts (one per episode).

    Entries are ``{"vehicle", "step", "time_s", "headway_m"}`` with vehicle 1-based, sorted
    by step then vehicle. NaN headways (the open-road leader) never collide.
    """
    below = np.asarray(headway) < vehicle_length
    starts = below.copy()
    starts[1:] &= ~below[:-1]
    out = [
        {"vehicle": int(k) + 1, "step": int(j), "time_s": float(time[j]), "headway_m": float(headway[j, k])}
        for j, k in zip(*np.nonzero(starts))
    ]
    return sorted(out, key=lambda c: (c["step"], c["vehicle"]))


def time_to_converge(deviation: np.ndarray, time: np.ndarray, epsilon: float, hold: float = 0.0) -> float | None:
    """The first time after which every |deviation| stays <= epsilon to the end of the series.

    None if the series ends outside the band, or has been inside it for less than ``hold``
    seconds at the end (a wave passing through the band at the last sample is not convergence).
    """
    outside = np.any(np.abs(np.asarray(deviation)) > epsilon, axis=1)
    if not outside.any():
        return float(time[0])
    last = int(np.nonzero(outside)[0][-1])
    if last + 1 >= len(time) or time[-1] - time[last + 1] < hold - 1e-9:
        return None
    return float(time[last + 1])


def max_abs(values: np.ndarray) -> tuple[float, int]:
    """(max |value|, its 0-based column)."""
    v = np.abs(np.asarray(values, dtype=float))
    j, k = np.unravel_index(int(np.nanargmax(v)), v.shape)
    return float(v[j, k]), int(k)


def jerk(acceleration: np.ndarray, dt: float) -> np.ndarray:
    """Finite-difference jerk (a_{j+1} - a_j) / dt, one row fewer than ``acceleration``."""
    return np.diff(np.asarray(acceleration, dtype=float), axis=0) / dt


def growth_rate(deviation: np.ndarray, time: np.ndarray, transient: float = 0.0) -> float:
    """Perturbation growth rate sigma (1/s): half the least-squares slope of ln E(t) on t >= transient.

    E(t) = sum over columns of deviation^2 (the deviation energy), so a perturbation that
    behaves like exp(sigma t) gives sigma: > 0 grows, < 0 decays. NaN when E vanishes
    somewhere in the window or fewer than two samples are left.
    """
    m = window(time, transient)
    energy = np.sum(np.asarray(deviation, dtype=float)[m] ** 2, axis=1)
    t = np.asarray(time, dtype=float)[m]
    if t.size < 2 or not np.all(energy > 0):
        return math.nan
    return float(np.polyfit(t, np.log(energy), 1)[0] / 2.0)


def stability(rate: float | None) -> bool | None:
    """True if the growth rate is below -NEUTRAL_RATE, False above +NEUTRAL_RATE, None (neutral) between."""
    if rate is None or math.isnan(rate) or abs(rate) <= NEUTRAL_RATE:
        return None
    return rate < 0


# --- everything at once ------------------------------------------------------------------


def analyze(s: Series, transient: float = DEFAULT_TRANSIENT, epsilon: float = DEFAULT_EPSILON) -> dict:
    """Every metric of a run as a dict of plain JSON values (keys: README "Analysis metrics")."""
    cols = s.considered
    h = s.headway[:, cols]
    dev = h - s.equilibrium_headway
    std = oscillation_std(h, s.time, transient)
    p2p = peak_to_peak(h, s.time, transient)
    h_min, k_min, t_min = minimum(h, s.time)
    hits = collisions(h, s.time, s.vehicle_length)
    acc_max, acc_k = max_abs(s.acceleration)
    if s.time.size > 1:
        jerk_max, jerk_k = max_abs(jerk(s.acceleration, s.dt))
    else:
        jerk_max, jerk_k = 0.0, 0
    rate = growth_rate(dev, s.time, transient)
    amplification = None
    # a run that ends before the transient has no windowed metrics: undefined (None, "-"), never 0
    windowed = bool((np.asarray(s.time) >= transient - 1e-9).any())
    if not windowed:
        rate = math.nan
    # the open road, or a SUMO route
    if windowed and s.road != "ring" and len(cols) >= 2 and std[-1] > 0:
        # first follower is vehicle N-1 (last considered column), last follower is vehicle 1
        amplification = float(std[0] / std[-1])

    def per_vehicle(values: np.ndarray) -> list:
        out: list = [None] * s.count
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
        "headway_std_m": float(std.mean()) if windowed else None,
        "headway_std_by_vehicle_m": per_vehicle(std) if windowed else [None] * s.count,
        "headway_peak_to_peak_m": float(p2p.max()) if windowed else None,
        "headway_peak_to_peak_by_vehicle_m": per_vehicle(p2p) if windowed else [None] * s.count,
        "min_headway_m": h_min,
        "min_headway_vehicle": int(cols[k_min]) + 1,
        "min_headway_time_s": t_min,
        "collision_count": len(hits),
        "collisions": [{**c, "vehicle": int(cols[c["vehicle"] - 1]) + 1} for c in hits],
        "converge_time_s": time_to_converge(dev, s.time, epsilon, CONVERGE_HOLD),
        "max_abs_acceleration_mps2": acc_max,
        "max_abs_acceleration_vehicle": acc_k + 1,
        "max_abs_jerk_mps3": jerk_max,
        "max_abs_jerk_vehicle": jerk_k + 1,
        "growth_rate_per_s": None if math.isnan(rate) else rate,
        "stable": stability(rate),
        "amplification": amplification,
    }


SUMMARY_COLUMNS = [
    ("headway_std_m", "headway std [m]"),
    ("headway_peak_to_peak_m", "peak-to-peak [m]"),
    ("min_headway_m", "min headway [m]"),
    ("collision_count", "collisions"),
    ("converge_time_s", "converge [s]"),
    ("max_abs_acceleration_mps2", "max |acc| [m/s^2]"),
    ("max_abs_jerk_mps3", "max |jerk| [m/s^3]"),
    ("growth_rate_per_s", "growth rate [1/s]"),
    ("amplification", "amplification"),
]


def comparison_table(results: list[dict], labels: list[str] | None = None) -> str:
    """Metrics of several runs side by side, one column per run, as fixed-width text."""
    labels = labels or [r["name"] for r in results]
    head = ["metric"] + list(labels)
    rows = [
        ["model"]
        + [f"{r['model']} a={r['a']:g}" + (f" b={r['b']:g}" if r["model"] in ("tovm", "fovm") else "") for r in results]
    ]
    for key, title in SUMMARY_COLUMNS:
        rows.append([title] + [_fmt(r.get(key)) for r in results])
    widths = [max(len(str(row[i])) for row in [head] + rows) for i in range(len(head))]
    lines = [
        "  ".join(str(c).ljust(w) if i == 0 else str(c).rjust(w) for i, (c, w) in enumerate(zip(row, widths)))
        for row in [head] + rows
    ]
    return "\n".join(lines)


def _fmt(value) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    return f"{value:.4g}"
