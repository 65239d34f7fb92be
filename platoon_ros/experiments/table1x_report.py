"""The report section of ``table1x`` (Table 1 extended): its tables, checks and the plain list of
where a result disagrees with the paper or with the linear prediction."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from platoon_ros import paper
from platoon_ros.experiments import laws as lw
from platoon_ros.experiments.common import Check, Outcome, fmt

FAR = 0.25  # relative difference of measured and linear amplification that is reported
CLOSE = 0.05  # in the linear range, measured within this (relative) of linear agrees


def _side(x: float) -> str:
    return "above" if x > 1.0 else "below"


def outcome(
    name: str,
    laws: list[str],
    imps: list[str],
    by_period: dict[float, dict[str, dict[str, dict[str, Any]]]],
    povm_a2: dict[float, dict[str, Any]],
    rerun: list[dict[str, Any]],
    figures: dict[str, list[Path]],
) -> Outcome:
    head = "| law | " + " | ".join(lw.plain(i) for i in imps) + " |"
    rule = "|---" * (len(imps) + 1) + "|"
    md = [
        "Headway std (t >= 10 s, averaged over the followers, `headway_std_m`) / amplification (std of vehicle 1 "
        "over that of vehicle N-1) / the linear |h_1 / h_N-1| at the leader's frequency "
        "(`model.linear.analyse_scenario` in the engine's discrete time: the delay in whole steps, the lag as the "
        "engine applies it; loss is not linearised, so its column has the unimpaired prediction) on the paper's "
        "open road: triangular V, leader at 15 + 5 sin(2 pi t / p) m/s at Table 1's periods, N = 10, dt = 0.1 s, "
        "10 s of transient then whole periods for at least 50 s. Each law's parameters put its equilibrium "
        "headway at 22 m at 15 m/s where a parameter sets it (`config/experiments/open_*.yaml`). Loss is on both "
        "links; the delay only on the leader's link, so laws that do not read the leader (OVM, IDM, ACC, "
        "Ploeg's CACC, FollowerStopper) see it only through the leader's broadcast to vehicle N-1.",
    ]
    for p, cells in by_period.items():
        md += ["", f"p = {p:g} s:", "", head, rule]
        for law in laws:
            row = [
                f"{fmt(c['headway_std_m'])} / {fmt(c['amplification'])} / {fmt(c['linear_head_to_tail_at_omega'])}"
                for c in (cells[law][i] for i in imps)
            ]
            hits = sum(cells[law][i]["collisions"] for i in imps)
            md.append(f"| {lw.LABELS[law]}{f' (collisions: {hits})' if hits else ''} | " + " | ".join(row) + " |")
    table1 = []
    if "povm" in laws:
        md += [
            "",
            "P-OVM against Table 1 (headway std [m], no impairment):",
            "",
            "| a | p [s] | ours | paper | ratio |",
        ]
        md.append("|---|---|---|---|---|")
        for p, cells in by_period.items():
            for a, c in ((1.2, cells["povm"]["none"]), (2.4, povm_a2.get(p))):
                ref = paper.PAPER_TABLE1.get((a, int(p)))
                if c is None or ref is None:
                    continue
                table1.append((a, p, c["headway_std_m"], ref))
                md.append(f"| {a:g} | {p:g} | {c['headway_std_m']:.4f} | {ref:.4f} | {c['headway_std_m'] / ref:.3f} |")
    if rerun:
        md += [
            "",
            "Cells whose measured amplification at 5 m/s falls on the other side of 1 from the linear prediction, "
            f"or differs from it by more than {100 * FAR:.0f} %, run again in the linear range: leader amplitude "
            f"{lw.AMPLITUDE:g} m/s divided by the linear amplification where it exceeds 1 (so the first follower's "
            "oscillation stays as small as the last one's), measured over whole periods after the run settles:",
            "",
            "| law | impairment | p [s] | measured, 5 m/s | leader amplitude [m/s] | measured there | linear |",
            "|---|---|---|---|---|---|---|",
        ]
        for r in rerun:
            md.append(
                f"| {lw.LABELS[r['law']]} | {lw.plain(r['impairment'])} | {r['period']:g} | {fmt(r['amplification'])} "
                f"| {r['small_leader_amplitude']:.3g} | {fmt(r['small_amplification'])} "
                f"| {fmt(r['linear_head_to_tail_at_omega'])} |"
            )
    md.append("")
    disagreements, settled, stays = [], [], []
    for r in rerun:
        lin, big, small = r["linear_head_to_tail_at_omega"], r["amplification"], r["small_amplification"]
        what = f"{lw.LABELS[r['law']]} with {lw.plain(r['impairment'])} at p = {r['period']:g} s"
        close = small is not None and (small < 1.0) == (lin < 1.0) and abs(small / lin - 1.0) <= CLOSE
        if close:
            settled.append(f"{what} ({big:.3f} at 5 m/s, {small:.3f} in the linear range, linear {lin:.3f})")
        elif "quiet_std_m" in r:
            (q_first, q_last), (f_first, f_last) = r["quiet_std_m"], r["small_std_m"]
            stays.append(
                f"{what} ({big:.3f} at 5 m/s, {fmt(small)} in the linear range, lossless linear {lin:.3f}: with the "
                f"leader at constant speed the losses alone move the headways of vehicles N-1 and 1 by a std of "
                f"{q_first:.3g} and {q_last:.3g} m, against {f_first:.3g} and {f_last:.3g} m with the forcing: a lost "
                "message leaves the receiver holding a position v dt = 1.5 m old, a disturbance of its own that no "
                "small forcing makes small)"
            )
        else:
            stays.append(f"{what} ({big:.3f} at 5 m/s, {fmt(small)} in the linear range, linear {lin:.3f})")
    if settled:
        disagreements.append(
            "At the paper's 5 m/s forcing the measured amplification leaves the linear prediction (other side of 1 "
            f"or more than {100 * FAR:.0f} % off) for these cells; in the linear range they agree (within "
            f"{100 * CLOSE:.0f} %), so the 5 m/s "
            "forcing's nonlinearity made the difference: " + "; ".join(settled) + "."
        )
    if stays:
        disagreements.append(
            "Measured and linear amplification differ even in the linear range: " + "; ".join(stays) + "."
        )
    off = [(a, p, ours / ref) for a, p, ours, ref in table1 if abs(ours / ref - 1.0) > 0.05]
    if off:
        ratios = [r for _, _, r in off]
        disagreements.append(
            f"P-OVM's headway std is {min(ratios):.2f} to {max(ratios):.2f} times Table 1's at "
            + ", ".join(f"(a = {a:g}, p = {p:g} s)" for a, p, _ in off)
            + ": the paper does not define its 'average oscillation' (see the paper reproduction)."
        )
    linear_range_ok = all(
        r["small_amplification"] is not None
        and (r["small_amplification"] < 1.0) == (r["linear_head_to_tail_at_omega"] < 1.0)
        for r in rerun
        if r["impairment"] != "loss_10"
    )
    checks = [
        Check(
            "in the linear range, every re-run cell's amplification is on the side of 1 the linear analysis "
            "predicts (impairments it linearises: delay, lag)",
            linear_range_ok,
        )
    ]
    if "povm" in laws:
        checks.append(
            Check(
                "P-OVM oscillates less than OVM at every period (paper's claim on the open road)",
                all(c["povm"]["none"]["headway_std_m"] < c["ovm"]["none"]["headway_std_m"] for c in by_period.values()),
            )
        )
    cells10 = by_period.get(10.0, next(iter(by_period.values())))
    numbers = {
        "periods_s": list(by_period),
        "cells": cells10,
        "by_period": {f"{p:g}": c for p, c in by_period.items()},
        "povm_a2p4": {f"{p:g}": c for p, c in povm_a2.items()},
        "linear_range_reruns": rerun,
        "paper_table1": [{"a": a, "period_s": p, "ours_m": o, "paper_m": r} for a, p, o, r in table1],
    }
    return Outcome(name, "Table 1 extended to every controller", numbers, figures, md, checks, disagreements)
