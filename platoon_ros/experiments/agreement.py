"""``platoon stability`` against simulation on every law:

- the ring: the growth rate of the headways fitted to a simulated ring against the part of
  ``model.linear.analyse_scenario``'s one-step map the headways observe, with the family of
  equilibria (eigenvalue 1, a perturbation lands on another equilibrium) and the rest reported
  apart; FollowerStopper twice: among IDM drivers (its gap free beyond dx_3, no kink: the sign is
  tested) and alone at h = 22 m (every spacing an equilibrium: the family);
- the open road, in the linear range: the leader oscillates by :data:`AMPLITUDE` m/s at the
  frequency of the linear peak of |h_1 / h_{N-1}| (no longer than :data:`LONGEST` s) and at the
  paper's period; the measured amplification must land on the side of 1 the linear analysis puts it.

Scenarios: ``config/experiments/open_<law>.yaml`` with ``experiments.laws`` overrides.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from platoon_ros import analysis
from platoon_ros.experiments import laws as lw
from platoon_ros.experiments.agreement_report import outcome
from platoon_ros.experiments.common import LinearResult, Outcome, linear_analysis, predecessor_gamma, run_and_read
from platoon_ros.model.spec import Scenario

NAME = "stability"
QUICK_LAWS = ("ovm", "povm", "idm")
PERTURB = [
    "initial.perturbation.position=[0.0, 0.1]",
    "initial.perturbation.velocity=[0.0, 0.1]",
    "simulation.duration=120.0",
]
FS_AMONG_IDM = "vehicles.overrides=[{ids: [1], model: {type: follower_stopper, v_des: 12.0}}]"
# ring key -> (label, law file, extra overrides)
RINGS = {law: (lw.LABELS[law], law, [*lw.RING, *PERTURB]) for law in lw.LAWS if law != "follower_stopper"} | {
    "follower_stopper": ("FollowerStopper among 9 IDM (v_des = 12 m/s)", "idm", [*lw.RING, *PERTURB, FS_AMONG_IDM]),
    "follower_stopper_free": ("FollowerStopper, h = 22 m (beyond dx_3)", "follower_stopper", [*lw.RING, *PERTURB]),
}
FLOOR = 1e-8  # m: the ring's rms headway deviation below this is round-off, not motion: the fit stops there
TOLERANCE = 1e-3  # an amplification within this of 1 is on neither side
AMPLITUDE, CYCLES, PAPER_PERIOD = lw.AMPLITUDE, lw.CYCLES, lw.PAPER_PERIOD


def ring_name(key: str) -> str:
    return f"ring_{key}"


def open_name(law: str, which: str) -> str:
    return f"open_{law}_{which}"


def scenarios(quick: bool) -> tuple[dict[str, Scenario], dict[str, dict[str, dict[str, float]]]]:
    """Every run, and each law's forcings (which need the open road's linear analysis first)."""
    laws = [law for law in lw.LAWS if not quick or law in QUICK_LAWS]
    out: dict[str, Scenario] = {}
    forcings = {}
    for key, (_, base, extra) in RINGS.items():
        if not quick or key in QUICK_LAWS:
            out[ring_name(key)] = lw.scenario(key, ring_name(key), extra=extra, base=base)
    for law in laws:
        forcings[law] = lw.forcing(linear_analysis(lw.scenario(law, f"open_{law}")))
        for which, f in forcings[law].items():
            name = open_name(law, which)
            out[name] = lw.scenario(law, name, extra=lw.leader(AMPLITUDE, f["period"], f["duration"]))
    return out, forcings


def ring_growth(s: analysis.Series, reference: np.ndarray) -> tuple[float, float | None]:
    """(growth rate, settled at): half the slope of ln E(t) of the headways' deviation from
    ``reference`` over t >= the transient, up to where its rms reaches :data:`FLOOR`; a deviation
    below FLOOR before the transient settled (rate -inf, the time it did)."""
    dev = s.headway[:, s.considered] - reference[s.considered]
    rms = np.sqrt(np.mean(dev**2, axis=1))
    below = np.flatnonzero(rms < FLOOR)
    later = below[s.time[below] >= analysis.DEFAULT_TRANSIENT]
    if below.size and s.time[below[0]] < analysis.DEFAULT_TRANSIENT and np.all(rms[below[0] :] < FLOOR):
        return -math.inf, float(s.time[below[0]])
    end = later[0] if later.size else s.time.size
    return analysis.growth_rate(dev[:end], s.time[:end], analysis.DEFAULT_TRANSIENT), None


def the_run(s: analysis.Series, reference: np.ndarray, speed: float | None) -> dict[str, float]:
    """What the run does beyond its headways' growth: how far its final headways and mean speed are
    from the analysed equilibrium (``reference`` headways, ``speed``), how much the headways still
    change over the last 10 s, and the mean acceleration there (a common speed that keeps drifting)."""
    late = s.time >= s.time[-1] - 10.0 - 1e-9
    h = s.headway[:, s.considered]
    return {
        "final_speed_change": float(np.mean(s.velocity[-1]) - (s.equilibrium_velocity if speed is None else speed)),
        "final_shift_m": float(np.max(np.abs(h[-1] - reference[s.considered]))),
        "late_change_m": float(np.max(np.abs(h[-1] - h[late][0]))),
        "late_mean_acceleration": float(np.mean(s.acceleration[late])),
        "late_acceleration_spread": float(np.ptp(np.mean(s.acceleration[late], axis=1))),
    }


def fitted_gain(s: analysis.Series, omega: float, start: float) -> float | None:
    """|h_1| / |h_{N-1}| of sinusoids a cos + b sin + c fitted at ``omega`` over t >= start."""
    m = s.time >= start - 1e-9
    t = s.time[m]
    basis = np.column_stack([np.cos(omega * t), np.sin(omega * t), np.ones_like(t)])
    amp = []
    for col in (s.considered[0], s.considered[-1]):
        coef = np.linalg.lstsq(basis, s.headway[m, col], rcond=None)[0]
        amp.append(math.hypot(coef[0], coef[1]))
    return None if amp[1] == 0 else amp[0] / amp[1]


def side(x: float | None) -> str | None:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return None
    return "above 1" if x > 1.0 + TOLERANCE else "below 1" if x < 1.0 - TOLERANCE else "at 1"


def _ring_row(key: str, sc: Scenario, s: analysis.Series) -> tuple[dict[str, Any], LinearResult]:
    lin = linear_analysis(sc, string=False)
    a = lin.analysis
    reference = s.equilibrium_headway * np.ones(s.count) if a is None else np.asarray(a.equilibrium.headway)
    rate, settled = ring_growth(s, reference)
    sim = {True: "stable", False: "unstable", None: "neutral"}[analysis.stability(rate) if settled is None else True]
    lin_v = None if a is None else a.headway_verdict
    tested = a is not None and "neutral" not in (sim, lin_v) and lin_v in ("stable", "unstable")
    both_neutral = a is not None and sim == lin_v == "neutral"
    row = {
        "ring": key,
        "label": RINGS[key][0],
        "simulated_growth_per_s": rate,
        "settled_at_s": settled,
        "simulation_verdict": sim,
        "linear_headway_growth_per_s": None if a is None else a.headway_growth,
        "linear_headway_verdict": lin_v,
        "family_dimension": None if a is None else a.family_dimension,
        "linear_rest_growth_per_s": None if a is None else a.discrete_growth,
        "linear_rest_verdict": None if a is None else a.discrete_verdict,
        "linear_continuous_verdict": None if a is None else a.verdict,
        "linear_continuous_max_real_per_s": None if a is None or math.isnan(a.max_real) else a.max_real,
        "linear_continuous_method": None if a is None else a.roots.method,
        "equilibrium_velocity": None if a is None else a.equilibrium.velocity,
        "kinks": [] if a is None else [i + 1 for i in a.jacobian.kinks],
        "sides": None if a is None else a.sides,
        "agrees": (sim == lin_v) if tested or both_neutral else None,
        "run": the_run(s, reference, None if a is None else a.equilibrium.velocity),
        "linear_note": lin.note,
    }
    return row, lin


def _open_row(law: str, lin: LinearResult, f: dict, series: dict[str, analysis.Series]) -> dict[str, Any]:
    a = lin.analysis
    peak = a.string["discrete"].head_to_tail
    row: dict[str, Any] = {"law": law, "linear_peak": peak.value, "linear_peak_omega": peak.omega}
    row["linear_string_stable"] = peak.stable
    for which, g in f.items():
        omega = 2.0 * math.pi / g["period"]
        s = series[open_name(law, which)]
        with np.errstate(divide="ignore", invalid="ignore"):
            at = float(a.gamma([omega], True)["head_to_tail"][0])
        amp = analysis.analyze(s, transient=g["settle"])["amplification"]
        fit = fitted_gain(s, omega, g["settle"])
        # string stable (peak <= 1) forbids amplification at every frequency; string unstable must
        # amplify at its peak's frequency
        string_ok = None if amp is None else (amp <= 1.0 + TOLERANCE if peak.stable else side(amp) == side(at))
        row[which] = {
            **g,
            "omega": omega,
            "linear": at,
            "measured_amplification": amp,
            "fitted_gain": fit,
            "side_agrees": None if side(amp) is None else side(amp) == side(at),
            "string_agrees": string_ok,
        }
    return row


def run(out: Path, backend: str, quick: bool, progress: Any = print) -> Outcome:
    sc, forcings = scenarios(quick)
    series = run_and_read(sc, out / "bags" / NAME, backend, progress)
    rings, opens, gammas, spectra = [], [], {}, {}
    for key, (label, _, _) in RINGS.items():
        if ring_name(key) not in sc:
            continue
        row, lin = _ring_row(key, sc[ring_name(key)], series[ring_name(key)])
        rings.append(row)
        if lin.available:
            spectra[label] = (lin.analysis.roots.roots, lin.analysis.discrete_eigenvalues)
    for law, f in forcings.items():
        lin = linear_analysis(lw.scenario(law, f"open_{law}"))
        opens.append(_open_row(law, lin, f, series))
        gammas[lw.LABELS[law]] = predecessor_gamma(lin)
    return outcome(NAME, rings, opens, _figures(out, gammas, spectra), PERTURB, FS_AMONG_IDM)


def _figures(out: Path, gammas: dict, spectra: dict) -> dict[str, list[Path]]:
    from platoon_ros.plots import research

    fig_dir = out / "figures" / NAME
    figs = {}
    if gammas:
        figs["gamma"] = research.gamma_curves(
            gammas,
            fig_dir / "gamma_predecessor",
            r"every law, open road: predecessor to follower $|\Gamma(i\omega)|$ (discrete time)",
            marker=2.0 * math.pi / PAPER_PERIOD,
        )
    if spectra:
        figs["spectra"] = research.eigenvalue_spectra(
            spectra, fig_dir / "ring_eigenvalues", 0.1, "every ring (N = 10, 220 m): eigenvalues, family out"
        )
    return figs
