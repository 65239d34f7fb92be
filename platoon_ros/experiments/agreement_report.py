"""The report section of ``agreement`` (``platoon stability`` against simulation): its tables, checks
and the plain list of where a result disagrees."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from platoon_ros import analysis
from platoon_ros.experiments import laws as lw
from platoon_ros.experiments.common import Check, Outcome, fmt


def _run_text(r: dict[str, Any]) -> str:
    """What the run does beyond the headways' growth, in words."""
    run = r["run"]
    parts = []
    if (r["family_dimension"] or 0) > 0:
        parts.append(
            f"ends on another member of the family (headways {run['final_shift_m']:.3g} m, mean speed "
            f"{run['final_speed_change']:+.3g} m/s from the analysed equilibrium; headways still changing by "
            f"{run['late_change_m']:.1g} m over the last 10 s)"
        )
    a, spread = run["late_mean_acceleration"], run["late_acceleration_spread"]
    if abs(a) > 1e-4 and spread < 0.01 * abs(a):  # constant, not a decaying transient
        parts.append(
            f"common acceleration {run['late_mean_acceleration']:.4f} m/s^2 over the last 10 s (spread "
            f"{run['late_acceleration_spread']:.1g}): the common speed keeps drifting"
        )
    if r["settled_at_s"] is not None:
        parts.append(f"headways settled (rms below 1e-08 m) at t = {r['settled_at_s']:.1f} s")
    return "; ".join(parts) or "-"


def outcome(
    name: str,
    rings: list[dict[str, Any]],
    opens: list[dict[str, Any]],
    figures: dict[str, list[Path]],
    perturb: list[str],
    fs_among_idm: str,
) -> Outcome:
    md = [
        "What `platoon stability` (`model.linear.analyse_scenario`) predicts, set against the runs.",
        "",
        "**Ring** (each law's `config/experiments/open_<law>.yaml` on a 220 m ring, N = 10, h = 22 m; "
        f"`{'`, `'.join(perturb)}`). The simulated growth rate is half the slope of the log energy of the "
        "headways' deviation from the analysed equilibrium over t >= 10 s, stopped where its rms reaches "
        f"1e-08 m (round-off), neutral within {analysis.NEUTRAL_RATE:g} 1/s. Its linear counterpart is the "
        "part of the engine's one-step map the headways observe (the translation, a common speed or a "
        "common acceleration are invisible in them). The family of equilibria (directions along which the "
        "nonlinear law stays in equilibrium, eigenvalue 1 each) is reported apart; 'the rest' is the "
        "verdict on the map without the translation and the family. FollowerStopper twice: vehicle 1 among "
        f"nine IDM drivers (`{fs_among_idm}`: its gap is free beyond dx_3 and the ring runs at v_des, no "
        "kink, so the sign is tested) and every vehicle at h = 22 m (beyond dx_3: every spacing an equilibrium).",
        "",
        "| ring | v* [m/s] | family | simulated growth [1/s] | simulation | linear, headways [1/s] | linear "
        "| agree | linear, the rest | continuous time | the run |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rings:
        md.append(
            f"| {r['label']} | {fmt(r['equilibrium_velocity'])} | {fmt(r['family_dimension'])} "
            f"| {fmt(r['simulated_growth_per_s'], 4)} | {r['simulation_verdict']} "
            f"| {fmt(r['linear_headway_growth_per_s'], 4)} | {r['linear_headway_verdict'] or '-'} "
            f"| {fmt(r['agrees'])} | {r['linear_rest_verdict'] or '-'} ({fmt(r['linear_rest_growth_per_s'], 4)}) "
            f"| {r['linear_continuous_verdict'] or '-'} | {_run_text(r)} |"
        )
    md += [
        "",
        "**Open road, in the linear range**: the leader at 15 + 0.1 sin(2 pi t / p) m/s, p the period of the "
        "linear peak of |h_1 / h_N-1| (at most 60 s) and the paper's 10 s; each run settles for 25 over the "
        "slowest decay rate of its one-step map (20..300 s: identical followers decay as t^8 exp(-r t)), then "
        "runs 3 whole periods. Measured amplification "
        "as `platoon analyze` defines it (std of h_1 over std of h_N-1) over that window; the fitted gain "
        "(amplitudes of sinusoids fitted at the forcing frequency) beside it. A string-stable law (linear peak "
        "<= 1) must not amplify at either period; a string-unstable one must amplify at its peak's period.",
        "",
        "| law | linear peak | string stable (linear) | peak: p [s] | linear | measured | fitted | agree "
        "| p = 10 s: linear | measured | fitted | agree |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in opens:
        pk, pa = r["peak"], r["paper"]
        md.append(
            f"| {lw.LABELS[r['law']]} | {r['linear_peak']:.4f} | {fmt(r['linear_string_stable'])} "
            f"| {pk['period']:g} | {fmt(pk['linear'], 4)} | {fmt(pk['measured_amplification'], 4)} "
            f"| {fmt(pk['fitted_gain'], 4)} | {fmt(pk['string_agrees'] and pk['side_agrees'])} "
            f"| {fmt(pa['linear'], 4)} | {fmt(pa['measured_amplification'], 4)} | {fmt(pa['fitted_gain'], 4)} "
            f"| {fmt(pa['string_agrees'] and pa['side_agrees'])} |"
        )
    md.append("")
    sign_bad = [r["label"] for r in rings if r["agrees"] is False]
    untested = [r for r in rings if r["agrees"] is None]
    open_bad = [
        f"{lw.LABELS[r['law']]} at p = {r[w]['period']:g} s (measured {fmt(r[w]['measured_amplification'], 4)}, "
        f"linear {fmt(r[w]['linear'], 4)})"
        for r in opens
        for w in ("peak", "paper")
        if not (r[w]["string_agrees"] and r[w]["side_agrees"])
    ]
    disagreements = []
    if sign_bad:
        disagreements.append(
            "The simulated ring's headways and the linear headway part disagree for: " + ", ".join(sign_bad) + "."
        )
    for r in untested:
        disagreements.append(
            f"{r['label']}: the sign is not tested (simulation {r['simulation_verdict']}, linear "
            f"{r['linear_headway_verdict'] or 'none: ' + r['linear_note']})."
        )
    for r in rings:
        if r["linear_rest_verdict"] != r["linear_headway_verdict"] and r["linear_rest_verdict"] is not None:
            why = (
                "the headways see the family (a moved vehicle stays moved) and the rest (the velocities) decays"
                if r["linear_headway_verdict"] == "neutral" and r["family_dimension"]
                else "a mode the headways do not see keeps eigenvalue 1, which the simulated growth rate of the "
                "headways cannot show"
            )
            disagreements.append(
                f"{r['label']}: the headways are {r['linear_headway_verdict']} and the rest of the map (without the "
                f"family) is {r['linear_rest_verdict']}: {why}. The run: {_run_text(r)}."
            )
        if r["linear_continuous_verdict"] == "not defined":
            disagreements.append(f"{r['label']}: continuous time is {r['linear_continuous_method']}.")
        if r["kinks"]:
            disagreements.append(
                f"{r['label']}: vehicles {', '.join(map(str, r['kinks']))} sit on a kink of the law; one-sided "
                f"linearisations: {r['sides']}."
            )
    if open_bad:
        disagreements.append(
            "On the open road the measured amplification is not on the linear side of 1 for: "
            + "; ".join(open_bad)
            + "."
        )
    checks = [
        Check(
            "the ring's simulated headway growth has the linear sign for every ring where it is tested", not sign_bad
        ),
        Check(
            "on the open road in the linear range every law's measured amplification is on the side of 1 "
            "the linear analysis predicts (string verdict at the peak's period, and at p = 10 s)",
            not open_bad,
        ),
    ]
    numbers = {"rings": rings, "open_road": opens, "perturbation": perturb, "fs_among_idm": fs_among_idm}
    return Outcome(name, "platoon stability against simulation, every law", numbers, figures, md, checks, disagreements)
