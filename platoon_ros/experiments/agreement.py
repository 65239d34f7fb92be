"""``platoon stability`` against simulation on every law: for each of the nine registered laws,

- the sign of the growth rate: ``model.linear.analyse_scenario``'s one-step map (the engine's
  discrete time) on a ring against the growth rate fitted to a simulated ring run, and
- the string-stability verdict (the peak over frequency of |h_1 / h_{N-1}|) and |h_1 / h_{N-1}| at
  the forcing frequency against the amplification measured on the paper's sinusoidal open road.

Scenarios: ``config/experiments/open_<law>.yaml`` as they are (the open road) and turned into a ring
of the same N and headway (L = 220 m, N = 10, h = 22 m) by :data:`RING` overrides.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from platoon_ros import analysis
from platoon_ros.experiments.common import (
    Check,
    Outcome,
    fmt,
    head_to_tail_at,
    linear_analysis,
    load,
    predecessor_gamma,
    run_and_read,
    string_peak,
)
from platoon_ros.experiments.table1x import LABELS, PERIOD, QUICK_LAWS
from platoon_ros.model.spec import Scenario

NAME = "stability"
LAWS = ("ovm", "povm", "tovm", "fovm", "idm", "acc", "cacc_ploeg", "cacc_path", "follower_stopper")  # all nine
RING = [
    "road={type: ring, length: 220.0}",
    "leader={type: ring_follow}",
    "initial.perturbation.position=[0.0, 0.1]",
    "simulation.duration=120.0",
]
FLOOR = 1e-8  # m: the ring's rms headway deviation below this is round-off, not motion: the fit stops there
TOLERANCE = 1e-3  # an amplification within this of 1 is on neither side


def ring_name(law: str) -> str:
    return f"ring_{law}"


def open_name(law: str) -> str:
    return f"open_{law}"


def scenarios(quick: bool) -> dict[str, Scenario]:
    laws = [law for law in LAWS if not quick or law in QUICK_LAWS]
    out = {}
    for law in laws:
        out[ring_name(law)] = load(f"open_{law}", RING, rename=ring_name(law))
        out[open_name(law)] = load(f"open_{law}", rename=open_name(law))
    return out


def ring_growth(s: analysis.Series) -> float:
    """Half the slope of ln E(t) over t >= the transient, up to where the rms deviation reaches
    :data:`FLOOR` (a strongly damped ring reaches round-off within the run)."""
    dev = s.headway[:, s.considered] - s.equilibrium_headway
    rms = np.sqrt(np.mean(dev**2, axis=1))
    below = np.flatnonzero((rms < FLOOR) & (s.time >= analysis.DEFAULT_TRANSIENT))
    end = below[0] if below.size else s.time.size
    return analysis.growth_rate(dev[:end], s.time[:end], analysis.DEFAULT_TRANSIENT)


def _side(x: float | None) -> str | None:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return None
    return "above 1" if x > 1.0 + TOLERANCE else "below 1" if x < 1.0 - TOLERANCE else "at 1"


def run(out: Path, backend: str, quick: bool, progress: Any = print) -> Outcome:
    sc = scenarios(quick)
    series = run_and_read(sc, out / "bags" / NAME, backend, progress)
    laws = [law for law in LAWS if ring_name(law) in sc]
    omega = 2.0 * math.pi / PERIOD
    rows = []
    gammas, spectra = {}, {}
    for law in laws:
        ring_lin = linear_analysis(sc[ring_name(law)], string=False)
        open_lin = linear_analysis(sc[open_name(law)])
        if ring_lin.available:
            spectra[LABELS[law]] = (ring_lin.analysis.roots.roots, ring_lin.analysis.discrete_eigenvalues)
        if open_lin.available:
            gammas[LABELS[law]] = predecessor_gamma(open_lin)
        rate = ring_growth(series[ring_name(law)])
        sim = {True: "stable", False: "unstable", None: "neutral"}[analysis.stability(rate)]
        amp = analysis.analyze(series[open_name(law)])["amplification"]
        peak, at = string_peak(open_lin), head_to_tail_at(open_lin, omega)
        ra = ring_lin.analysis
        rows.append(
            {
                "law": law,
                "ring_growth_rate_per_s": rate,
                "ring_simulation_verdict": sim,
                "ring_linear_discrete_growth_per_s": None if ra is None else ra.discrete_growth,
                "ring_linear_verdict": None if ra is None else ra.discrete_verdict,
                "ring_linear_max_real_per_s": None if ra is None else ra.max_real,
                "ring_linear_kinks": [] if ra is None else [i + 1 for i in ra.jacobian.kinks],
                "ring_linear_continuous_verdict": None if ra is None else ra.verdict,
                "ring_linear_roots_method": None if ra is None else ra.roots.method,
                # eigenvalues 1 left after the translation mode is removed: a family of equilibria
                "ring_linear_unit_modes": 0 if ra is None else int(np.sum(np.abs(ra.discrete_eigenvalues - 1) < 1e-6)),
                "sign_agrees": None
                if ra is None or "neutral" in (sim, ra.discrete_verdict)
                else sim == ra.discrete_verdict,
                "measured_amplification": amp,
                "linear_head_to_tail_at_omega": at,
                "linear_head_to_tail_peak": peak,
                "linear_string_stable": None if peak is None else peak <= 1.0 + 1e-9,
                # string stable (peak <= 1) forbids amplification at any frequency, so at the forcing one
                "string_agrees": None if peak is None or amp is None else (peak > 1.0 + 1e-9 or amp <= 1.0 + TOLERANCE),
                "side_agrees": None if _side(at) is None or _side(amp) is None else _side(at) == _side(amp),
                "linear_note": ring_lin.note or open_lin.note,
            }
        )
    return _outcome(rows, _figures(out, gammas, spectra))


def _figures(out: Path, gammas: dict, spectra: dict) -> dict[str, list[Path]]:
    from platoon_ros.plots import research

    fig_dir = out / "figures" / NAME
    figs = {}
    if gammas:
        figs["gamma"] = research.gamma_curves(
            gammas,
            fig_dir / "gamma_predecessor",
            r"every law, open road: predecessor to follower $|\Gamma(i\omega)|$ (discrete time)",
            marker=2.0 * math.pi / PERIOD,
        )
    if spectra:
        figs["spectra"] = research.eigenvalue_spectra(
            spectra, fig_dir / "ring_eigenvalues", 0.1, "every law on the 220 m ring (N = 10): eigenvalues"
        )
    return figs


def _outcome(rows: list[dict], figures: dict[str, list[Path]]) -> Outcome:
    md = [
        "What `platoon stability` (`model.linear.analyse_scenario`) predicts, set against the runs. Ring: "
        "each law's `config/experiments/open_<law>.yaml` on a 220 m ring (N = 10, h = 22 m, vehicle 1 moved "
        "0.1 m), 120 s; the simulated growth rate is half the slope of the log deviation energy over t >= 10 s, "
        f"stopped where the rms headway deviation reaches {FLOOR:g} m (round-off), neutral within "
        f"{analysis.NEUTRAL_RATE:g} 1/s; the linear verdict is the engine's one-step map. Open road: the "
        "unimpaired Table 1 extended run (leader 15 + 5 sin(2 pi t / 10) m/s); the string verdict is the "
        "discrete-time peak over frequency of |h_1 / h_N-1|, and a string-stable law must not amplify at the "
        f"forcing frequency (measured amplification <= 1 + {TOLERANCE:g}).",
        "",
        "| law | ring: simulated growth [1/s] | simulation | linear ln(rho)/dt [1/s] | linear | agree "
        "| open: measured amplification | linear at omega = 2 pi / 10 | linear peak | string stable (linear) "
        "| agree |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        md.append(
            f"| {LABELS[r['law']]} | {fmt(r['ring_growth_rate_per_s'], 4)} | {r['ring_simulation_verdict']} "
            f"| {fmt(r['ring_linear_discrete_growth_per_s'], 4)} | {r['ring_linear_verdict'] or '-'} "
            f"| {fmt(r['sign_agrees'])} | {fmt(r['measured_amplification'])} "
            f"| {fmt(r['linear_head_to_tail_at_omega'])} | {fmt(r['linear_head_to_tail_peak'])} "
            f"| {fmt(r['linear_string_stable'])} | {fmt(r['string_agrees'])} |"
        )
    md.append("")
    sign_bad = [LABELS[r["law"]] for r in rows if r["sign_agrees"] is False]
    string_bad = [LABELS[r["law"]] for r in rows if r["string_agrees"] is False]
    side_bad = [r for r in rows if r["side_agrees"] is False]
    missing = [f"{LABELS[r['law']]} ({r['linear_note']})" for r in rows if r["ring_linear_verdict"] is None]
    neutral = [LABELS[r["law"]] for r in rows if r["ring_simulation_verdict"] == "neutral"]
    kinked = [r for r in rows if r["ring_linear_kinks"]]
    disagreements = []
    if sign_bad:
        disagreements.append(
            "The simulated ring's growth rate has the opposite sign of the linear one for: " + ", ".join(sign_bad) + "."
        )
    if string_bad:
        disagreements.append(
            "The linear analysis calls these laws string stable, yet the open road amplifies the leader's "
            "oscillation: " + ", ".join(string_bad) + "."
        )
    for r in side_bad:
        disagreements.append(
            f"{LABELS[r['law']]}: measured amplification {r['measured_amplification']:.3f} and linear "
            f"|h_1 / h_N-1| {r['linear_head_to_tail_at_omega']:.3f} at the forcing frequency fall on different "
            "sides of 1 (the 5 m/s forcing is not small: the motion leaves the linear range)."
        )
    for r in rows:
        if r["ring_linear_verdict"] == "neutral" and r["ring_simulation_verdict"] != "neutral":
            why = (
                f" The one-step map keeps {r['ring_linear_unit_modes']} eigenvalue(s) 1 besides the ring's "
                "translation: a family of equilibria (a constant-spacing law has one at every speed), along which "
                "a perturbation neither grows nor decays, while the headways (what the simulated rate measures) settle."
                if r["ring_linear_unit_modes"]
                else ""
            )
            disagreements.append(
                f"{LABELS[r['law']]}: the linear ring is neutral (ln(rho)/dt = "
                f"{r['ring_linear_discrete_growth_per_s']:.2g} 1/s) but the simulated ring is "
                f"{r['ring_simulation_verdict']} ({r['ring_growth_rate_per_s']:.4f} 1/s).{why}"
            )
        if r["ring_linear_continuous_verdict"] not in (None, r["ring_linear_verdict"]):
            disagreements.append(
                f"{LABELS[r['law']]}: on the ring the continuous-time roots say {r['ring_linear_continuous_verdict']} "
                f"(max Re {r['ring_linear_max_real_per_s']:.4g} 1/s; {r['ring_linear_roots_method']}) where the "
                f"engine's one-step map says {r['ring_linear_verdict']}; the simulation integrates the map."
            )
    if neutral:
        linear_there = [str(r["ring_linear_verdict"]) for r in rows if r["ring_simulation_verdict"] == "neutral"]
        disagreements.append(
            "The simulated ring gives no verdict (growth within the neutral band) for: "
            + ", ".join(neutral)
            + f", so the sign is not tested there (linear: {', '.join(linear_there)})."
        )
    if "FollowerStopper" in neutral:
        disagreements.append(
            "FollowerStopper at h = 22 m is beyond dx_3, where it commands v_des whatever its gap: every spacing "
            "is an equilibrium, so a moved vehicle stays moved, in the run and in the linear map alike."
        )
    for r in kinked:
        disagreements.append(
            f"{LABELS[r['law']]} is not differentiable at its ring equilibrium (vehicles "
            f"{', '.join(map(str, r['ring_linear_kinks']))} sit on a kink of the law): the linear numbers are for the "
            "average of its one-sided slopes, so they predict the motion only as far as the two slopes agree."
        )
    if missing:
        disagreements.append("No linear analysis for: " + "; ".join(missing) + ".")
    checks = [
        Check(
            "the ring's simulated growth rate has the linear sign for every law where neither is neutral", not sign_bad
        ),
        Check("no law the linear analysis calls string stable amplifies the leader's oscillation", not string_bad),
    ]
    numbers = {"ring_overrides": RING, "floor_m": FLOOR, "tolerance": TOLERANCE, "rows": rows}
    return Outcome(NAME, "platoon stability against simulation, every law", numbers, figures, md, checks, disagreements)
