"""Table 1 extended to every controller: headway std and amplification on the paper's sinusoidal open
road at the paper's periods (p = 5, 10, 15, 20 s, Table 1's) for eight laws, each with no impairment,
a leader link delay of 0.2 s and 0.5 s, 10 % loss on both links, and an engine lag tau = 0.5 s;
P-OVM also at a = 2.4 (Table 1's other column). A cell whose measured amplification and linear
prediction fall on different sides of 1 (or differ by more than :data:`FAR`) is run again in the
linear range (leader amplitude ``laws.AMPLITUDE``) and both are reported.

Scenarios: ``config/experiments/open_<law>.yaml`` with ``experiments.laws`` overrides, so every
run's bag holds its full resolved scenario; the runs of one shape are integrated as one batch.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from platoon_ros import analysis, paper
from platoon_ros.experiments import laws as lw
from platoon_ros.experiments.common import (
    Outcome,
    head_to_tail_at,
    linear_analysis,
    predecessor_gamma,
    run_and_read,
    string_peak,
)
from platoon_ros.experiments.table1x_report import FAR, outcome
from platoon_ros.model.spec import Scenario

NAME = "table1x"
LAWS = tuple(law for law in lw.LAWS if law != "fovm")
LABELS = lw.LABELS
IMPAIRMENTS = lw.IMPAIRMENTS
QUICK_LAWS = ("ovm", "povm", "idm")
QUICK_IMPAIRMENTS = ("none", "delay_0p5", "lag_0p5")
PERIODS = tuple(float(p) for p in paper.PERIODS)  # Table 1's periods (s)
QUICK_PERIODS = (10.0,)
PERIOD = 10.0  # the period of the figures and of ``cells``
POVM_A = 2.4  # Table 1's other column for P-OVM (the scenario file has a = 1.2)


def duration(period: float) -> float:
    """10 s of transient, then whole periods for at least 50 s."""
    return 10.0 + period * math.ceil(50.0 / period - 1e-9)


def run_name(law: str, impairment: str, period: float = PERIOD) -> str:
    return f"t1x_{law}_{impairment}" + ("" if period == PERIOD else f"_p{period:g}")


def _sinusoid(period: float) -> list[str]:
    return [f"leader.period={period!r}", f"simulation.duration={duration(period)!r}"]


def scenarios(quick: bool) -> dict[str, Scenario]:
    laws = QUICK_LAWS if quick else LAWS
    imps = QUICK_IMPAIRMENTS if quick else tuple(IMPAIRMENTS)
    out = {}
    for p in QUICK_PERIODS if quick else PERIODS:
        for law in laws:
            for i in imps:
                out[run_name(law, i, p)] = lw.scenario(law, run_name(law, i, p), i, _sinusoid(p))
        if not quick:
            name = run_name("povm_a2p4", "none", p)
            out[name] = lw.scenario("povm", name, "none", [*_sinusoid(p), f"model.a={POVM_A!r}"])
    return out


def _cell(sc: Scenario, s: analysis.Series, period: float) -> dict[str, Any]:
    m = analysis.analyze(s)
    lin = linear_analysis(sc)
    an = lin.analysis
    return {
        "headway_std_m": m["headway_std_m"],
        "amplification": m["amplification"],
        "headway_std_by_vehicle_m": m["headway_std_by_vehicle_m"],
        "collisions": m["collision_count"],
        "min_headway_m": m["min_headway_m"],
        "linear_head_to_tail_at_omega": head_to_tail_at(lin, 2.0 * math.pi / period),
        "linear_head_to_tail_peak": string_peak(lin),
        "linear_discrete_growth_per_s": None if an is None else an.discrete_growth,
        "linear_discrete_verdict": None if an is None else an.discrete_verdict,
        "linear_note": lin.note,
    }


def _flagged(c: dict[str, Any]) -> bool:
    at, amp = c["linear_head_to_tail_at_omega"], c["amplification"]
    if at is None or amp is None:
        return False
    return (amp < 1.0) != (at < 1.0) or (at > 0 and abs(amp / at - 1.0) > FAR)


def small_amplitude(linear: float | None) -> float:
    """The re-run's leader amplitude: laws.AMPLITUDE, divided by the linear amplification where it
    exceeds 1, so that the first follower's oscillation stays as small as the last one's."""
    return lw.AMPLITUDE / max(1.0, linear or 0.0)


def _linear_range(
    sc: dict[str, Scenario], flagged: list[tuple[float, str, str]], cells: dict[float, dict[str, dict[str, dict]]]
) -> dict[str, Scenario]:
    """The flagged cells again in the linear range (``<run>_small``); with loss also with the leader at
    constant speed (``<run>_quiet``: what the losses alone do)."""
    out = {}
    for p, law, i in flagged:
        settle = lw.forcing(linear_analysis(sc[run_name(law, i, p)]))["paper"]["settle"]
        amp = small_amplitude(cells[p][law][i]["linear_head_to_tail_at_omega"])
        name = run_name(law, i, p)
        out[name + "_small"] = lw.scenario(law, name + "_small", i, lw.leader(amp, p, settle + lw.CYCLES * p))
        if i == "loss_10":
            out[name + "_quiet"] = lw.scenario(law, name + "_quiet", i, lw.leader(0.0, p, settle + lw.CYCLES * p))
    return out


def _std_ends(s: analysis.Series, start: float) -> tuple[float, float]:
    """Headway std over t >= start of vehicle N-1 (the first follower) and of vehicle 1."""
    m = analysis.analyze(s, transient=start)["headway_std_by_vehicle_m"]
    return float(m[s.considered[-1]]), float(m[s.considered[0]])


def run(out: Path, backend: str, quick: bool, progress: Any = print) -> Outcome:
    sc = scenarios(quick)
    series = run_and_read(sc, out / "bags" / NAME, backend, progress)
    periods = QUICK_PERIODS if quick else PERIODS
    laws = [law for law in LAWS if run_name(law, "none") in sc]
    imps = [i for i in IMPAIRMENTS if run_name(laws[0], i) in sc]
    by_period: dict[float, dict[str, dict[str, dict]]] = {}
    for p in periods:
        by_period[p] = {
            law: {i: _cell(sc[run_name(law, i, p)], series[run_name(law, i, p)], p) for i in imps} for law in laws
        }
    povm_a2 = {p: _cell(sc[n], series[n], p) for p in periods if (n := run_name("povm_a2p4", "none", p)) in sc}
    flagged = [(p, law, i) for p in periods for law in laws for i in imps if _flagged(by_period[p][law][i])]
    small = _linear_range(sc, flagged, by_period) if flagged else {}
    small_series = run_and_read(small, out / "bags" / NAME, backend, progress) if small else {}
    rerun = []
    for p, law, i in flagged:
        name = run_name(law, i, p)
        settle = lw.forcing(linear_analysis(sc[name]))["paper"]["settle"]
        m = analysis.analyze(small_series[name + "_small"], transient=settle)
        row = {"period": p, "law": law, "impairment": i, "small_amplification": m["amplification"]}
        row["small_leader_amplitude"] = small_amplitude(by_period[p][law][i]["linear_head_to_tail_at_omega"])
        if name + "_quiet" in small_series:  # what the losses alone do, and the same with the forcing
            row["quiet_std_m"] = _std_ends(small_series[name + "_quiet"], settle)
            row["small_std_m"] = _std_ends(small_series[name + "_small"], settle)
        rerun.append(row | by_period[p][law][i])
    figures = _figures(out, laws, sc, series, by_period[PERIOD] if PERIOD in by_period else by_period[periods[0]])
    return outcome(NAME, laws, imps, by_period, povm_a2, rerun, figures)


def _figures(out: Path, laws: list[str], sc: dict, series: dict, cells: dict) -> dict[str, list[Path]]:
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
