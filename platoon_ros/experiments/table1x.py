"""Table 1 extended to every controller: headway std and amplification on the paper's sinusoidal open
road (p = 10 s) for eight laws, each with no impairment, a leader link delay of 0.2 s and 0.5 s,
10 % loss on both links, and an engine lag tau = 0.5 s.

Scenarios: ``config/experiments/open_<law>.yaml``; the impairment is added with ``--set``-style
overrides (:data:`IMPAIRMENTS`), so every run's bag holds its full resolved scenario.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from platoon_ros import analysis, paper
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
from platoon_ros.model.spec import Scenario

NAME = "table1x"
LAWS = ("ovm", "povm", "tovm", "idm", "acc", "cacc_ploeg", "cacc_path", "follower_stopper")
LABELS = {
    "ovm": "OVM",
    "povm": "P-OVM",
    "tovm": "T-OVM",
    "fovm": "F-OVM",
    "idm": "IDM",
    "acc": "ACC",
    "cacc_ploeg": "CACC (Ploeg)",
    "cacc_path": "CACC (PATH)",
    "follower_stopper": "FollowerStopper",
}
IMPAIRMENTS = {
    "none": [],
    "delay_0p2": ["network.leader.delay=0.2"],
    "delay_0p5": ["network.leader.delay=0.5"],
    "loss_10": ["network.leader.loss=0.1", "network.predecessor.loss=0.1"],
    "lag_0p5": ["dynamics.tau=0.5"],
}
IMPAIRMENT_LABELS = {
    "none": "none",
    "delay_0p2": "leader delay 0.2 s",
    "delay_0p5": "leader delay 0.5 s",
    "loss_10": "10 % loss",
    "lag_0p5": r"lag $\tau$ = 0.5 s",
}
QUICK_LAWS = ("ovm", "povm", "idm")
QUICK_IMPAIRMENTS = ("none", "delay_0p5", "lag_0p5")
PERIOD = 10.0
FAR = 0.25  # measured and linear amplification further apart than this (relative) are reported
PAPER_POVM = paper.PAPER_TABLE1[(1.2, 10)]  # Table 1, P-OVM, a = 1.2, p = 10 s


def _plain(impairment: str) -> str:
    """The impairment's label for markdown (no mathtext)."""
    return IMPAIRMENT_LABELS[impairment].replace(r"$\tau$", "tau")


def run_name(law: str, impairment: str) -> str:
    return f"t1x_{law}_{impairment}"


def scenarios(quick: bool) -> dict[str, Scenario]:
    laws = QUICK_LAWS if quick else LAWS
    imps = QUICK_IMPAIRMENTS if quick else tuple(IMPAIRMENTS)
    return {
        run_name(law, i): load(f"open_{law}", IMPAIRMENTS[i], rename=run_name(law, i)) for law in laws for i in imps
    }


def run(out: Path, backend: str, quick: bool, progress: Any = print) -> Outcome:
    sc = scenarios(quick)
    series = run_and_read(sc, out / "bags" / NAME, backend, progress)
    laws = [law for law in LAWS if run_name(law, "none") in sc]
    imps = [i for i in IMPAIRMENTS if run_name(laws[0], i) in sc]
    omega = 2.0 * math.pi / PERIOD
    cells: dict[str, dict[str, dict]] = {}
    for law in laws:
        cells[law] = {}
        for i in imps:
            name = run_name(law, i)
            m = analysis.analyze(series[name])
            lin = linear_analysis(sc[name])
            an = lin.analysis
            cells[law][i] = {
                "headway_std_m": m["headway_std_m"],
                "amplification": m["amplification"],
                "headway_std_by_vehicle_m": m["headway_std_by_vehicle_m"],
                "collisions": m["collision_count"],
                "min_headway_m": m["min_headway_m"],
                "linear_head_to_tail_at_omega": head_to_tail_at(lin, omega),
                "linear_head_to_tail_peak": string_peak(lin),
                "linear_discrete_growth_per_s": None if an is None else an.discrete_growth,
                "linear_discrete_verdict": None if an is None else an.discrete_verdict,
                "linear_note": lin.note,
            }
    figures = _figures(out, laws, imps, sc, series, cells)
    return _outcome(laws, imps, cells, figures)


def _figures(out: Path, laws, imps, sc, series, cells) -> dict[str, list[Path]]:
    from platoon_ros.plots import research

    fig_dir = out / "figures" / NAME
    std_curves = {LABELS[law]: cells[law]["none"]["headway_std_by_vehicle_m"][:-1] for law in laws}
    figs = {
        "amplification": research.amplification_by_vehicle(
            std_curves,
            fig_dir / "amplification_by_vehicle",
            r"open road, p = 10 s: headway std relative to vehicle $N-1$",
        ),
        "heatmap": research.headway_heatmaps(
            [(series[run_name(law, "none")], LABELS[law]) for law in laws],
            fig_dir / "headway_heatmaps",
            "open road, sinusoidal leader (p = 10 s), no impairment",
            shared_scale=False,
        ),
    }
    gammas, spectra = {}, {}
    for law in laws:
        lin = linear_analysis(sc[run_name(law, "none")], string=False)
        if not lin.available:
            continue
        gammas[LABELS[law]] = predecessor_gamma(lin)
        spectra[LABELS[law]] = (lin.analysis.roots.roots, lin.analysis.discrete_eigenvalues)
    if gammas:
        figs["gamma"] = research.gamma_curves(
            gammas,
            fig_dir / "gamma_predecessor",
            r"predecessor to follower $|\Gamma(i\omega)|$, largest over the followers (discrete time)",
            marker=2.0 * math.pi / PERIOD,
        )
        figs["spectra"] = research.eigenvalue_spectra(
            spectra,
            fig_dir / "eigenvalues",
            0.1,
            "open road, no impairment: rightmost roots and the one-step map's eigenvalues",
        )
    return figs


def _outcome(laws, imps, cells, figures) -> Outcome:
    head = "| law | " + " | ".join(_plain(i) for i in imps) + " |"
    md = [
        "Headway std (t >= 10 s, averaged over the followers, `headway_std_m`) / amplification (std of "
        "vehicle 1 over that of vehicle N-1) on the paper's open road: triangular V, leader at "
        "15 + 5 sin(2 pi t / 10) m/s, N = 10, dt = 0.1 s. Each law's parameters put its equilibrium "
        "headway at 22 m at 15 m/s where a parameter sets it (scenario files `config/experiments/open_*.yaml`). "
        "Loss is on both links; the delay only on the leader's link, so laws that do not read the leader "
        "(OVM, IDM, ACC, Ploeg's CACC, FollowerStopper) see it only through the leader's broadcast of its own "
        "position to vehicle N-1.",
        "",
        "Headway std [m] / amplification:",
        "",
        head,
        "|---" * (len(imps) + 1) + "|",
    ]
    for law in laws:
        row = [f"{fmt(cells[law][i]['headway_std_m'])} / {fmt(cells[law][i]['amplification'])}" for i in imps]
        hits = sum(cells[law][i]["collisions"] for i in imps)
        md.append(f"| {LABELS[law]}{f' (collisions: {hits})' if hits else ''} | " + " | ".join(row) + " |")
    md += [
        "",
        "Linear prediction (`model.linear.analyse_scenario`, the engine's discrete time, no impairment): "
        "|h_1 / h_N-1| at the leader's frequency "
        "(comparable with the measured amplification) and the peak over frequency (the string-stability verdict):",
        "",
        "| law | measured amplification | linear at omega = 2 pi / 10 | linear peak | string stable (linear) | agree |",
        "|---|---|---|---|---|---|",
    ]
    mismatch = []
    for law in laws:
        c = cells[law]["none"]
        at, peak = c["linear_head_to_tail_at_omega"], c["linear_head_to_tail_peak"]
        agree = None
        if at is not None and c["amplification"] is not None:
            agree = (c["amplification"] < 1.0) == (at < 1.0)
            if not agree:
                mismatch.append(LABELS[law])
        md.append(
            f"| {LABELS[law]} | {fmt(c['amplification'])} | {fmt(at)} | {fmt(peak)} | "
            f"{'-' if peak is None else ('yes' if peak <= 1.0 + 1e-9 else 'no')} | "
            + (fmt(agree) if at is not None else f"- ({c['linear_note']})")
            + " |"
        )
    md.append("")
    md += [
        "Under each impairment, measured amplification / linear |h_1 / h_N-1| at the leader's frequency "
        "(`model.linear.analyse_scenario` in the engine's discrete time: the delay in whole steps, the lag "
        "as the engine applies it; loss is not linearised, so its column repeats the unimpaired prediction):",
        "",
        head,
        "|---" * (len(imps) + 1) + "|",
    ]
    sides, far = [], []
    for law in laws:
        row = []
        for i in imps:
            c = cells[law][i]
            at, amp = c["linear_head_to_tail_at_omega"], c["amplification"]
            row.append(f"{fmt(amp)} / {fmt(at)}")
            if i != "none" and at is not None and amp is not None and (amp < 1.0) != (at < 1.0):
                sides.append(f"{LABELS[law]} with {_plain(i)} (measured {amp:.3f}, linear {at:.3f})")
            elif at is not None and amp is not None and at > 0 and abs(amp / at - 1.0) > FAR:
                far.append(f"{LABELS[law]} with {_plain(i)} ({amp:.3f} against {at:.3f})")
        md.append(f"| {LABELS[law]} | " + " | ".join(row) + " |")
    md.append("")
    povm = cells.get("povm", {}).get("none")
    disagreements = []
    if sides:
        disagreements.append(
            "Measured amplification and linear prediction fall on different sides of 1 for: " + "; ".join(sides) + "."
        )
    if far:
        disagreements.append(
            f"Measured amplification and linear prediction differ by more than {100 * FAR:.0f} % for: "
            + "; ".join(far)
            + " (loss is not linearised; elsewhere the 5 m/s forcing takes the motion out of the linear range)."
        )
    if povm:
        disagreements.append(
            f"P-OVM with no impairment gives a headway std of {povm['headway_std_m']:.4f} m against Table 1's "
            f"{PAPER_POVM:.4f} m (a = 1.2, p = 10 s): the paper does not define its 'average oscillation' "
            "(see the paper reproduction)."
        )
    if mismatch:
        disagreements.append(
            "The measured amplification and the linear prediction at the forcing frequency fall on different "
            "sides of 1 for: " + ", ".join(mismatch) + " (the motion leaves the linear range)."
        )
    checks = [
        Check(
            "with no impairment, each law's amplification is on the side of 1 the linear analysis predicts at "
            "the forcing frequency (laws it can linearise)",
            not mismatch,
        )
    ]
    if povm:
        checks.append(
            Check(
                "P-OVM oscillates less than OVM (paper's claim on the open road)",
                povm["headway_std_m"] < cells["ovm"]["none"]["headway_std_m"],
            )
        )
    numbers = {"period_s": PERIOD, "cells": cells, "paper_povm_m": PAPER_POVM}
    return Outcome(NAME, "Table 1 extended to every controller", numbers, figures, md, checks, disagreements)
