"""Penetration rate: P-OVM vehicles mixed into OVM traffic on the paper's ring, fractions 0, 0.1 ... 1.

Scenario: ``config/experiments/penetration_povm_in_ovm.yaml`` with ``vehicles.mix.fraction`` set per
run (placement ``even``). The simulated growth rate (``analysis.growth_rate``) is set beside the
linear verdict of ``model.linear.analyse_scenario`` on the mixed ring.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from platoon_ros import analysis
from platoon_ros.errors import InputError
from platoon_ros.experiments.common import Check, Outcome, fmt, linear_analysis, load, run_and_read
from platoon_ros.model.spec import Scenario

NAME = "penetration"
SCENARIO = "penetration_povm_in_ovm"
FRACTIONS = tuple(round(0.1 * k, 1) for k in range(11))
QUICK_FRACTIONS = (0.0, 0.5, 1.0)
SIGN = {"unstable": 1.0, "stable": -1.0, "neutral": 0.0}


def run_name(fraction: float) -> str:
    return f"penetration_f{round(100 * fraction):03d}"


def scenarios(quick: bool) -> dict[str, Scenario]:
    return {
        run_name(f): load(SCENARIO, [f"vehicles.mix.fraction={f!r}"], rename=run_name(f))
        for f in (QUICK_FRACTIONS if quick else FRACTIONS)
    }


def povm_ids(s: Scenario) -> list[int]:
    """The vehicles that run P-OVM (the resolved mix, an explicit override)."""
    return sorted(i for o in s.vehicles.overrides if o.model.type == "povm" for i in o.ids)


def linear(s: Scenario) -> Any:
    """``model.linear.analyse_scenario`` on one (mixed) penetration ring: a ``PlatoonAnalysis``
    (continuous roots and the engine's one-step map, translation mode deflated)."""
    lin = linear_analysis(s, string=False)
    if not lin.available:
        raise InputError(f"{s.name}: no linear analysis ({lin.note})")
    return lin.analysis


def run(out: Path, backend: str, quick: bool, progress: Any = print) -> Outcome:
    from platoon_ros.plots import research

    sc = scenarios(quick)
    series = run_and_read(sc, out / "bags" / NAME, backend, progress)
    rows = []
    spectra = {}
    for name, s in sc.items():
        m = analysis.analyze(series[name])
        an = linear(s)
        spectra[name] = (an.roots.roots, an.discrete_eigenvalues)
        sim = analysis.stability(m["growth_rate_per_s"])
        rows.append(
            {
                "fraction": _fraction(name),
                "povm_vehicles": povm_ids(s),
                "growth_rate_per_s": m["growth_rate_per_s"],
                "simulation_verdict": {True: "stable", False: "unstable", None: "neutral"}[sim],
                "linear_max_real_per_s": an.max_real,
                "linear_continuous_verdict": an.verdict,
                "linear_spectral_radius": an.spectral_radius,
                "linear_discrete_growth_per_s": an.discrete_growth,
                "linear_verdict": an.discrete_verdict,  # the engine integrates the discrete map
                "headway_std_m": m["headway_std_m"],
            }
        )
    x = [r["fraction"] for r in rows]
    figures = {
        "growth": research.series_against(
            x,
            [
                (
                    "growth rate [1/s]",
                    {
                        "simulation (fit of the deviation energy)": [r["growth_rate_per_s"] for r in rows],
                        r"linear, continuous: max $\mathrm{Re}\,\lambda$": [r["linear_max_real_per_s"] for r in rows],
                        r"linear, the engine's map: $\ln\rho\,/\,\Delta t$": [
                            r["linear_discrete_growth_per_s"] for r in rows
                        ],
                    },
                ),
                (
                    "verdict (+1 unstable, -1 stable)",
                    {
                        "simulation": [SIGN[r["simulation_verdict"]] for r in rows],
                        "linear (the engine's map)": [SIGN[r["linear_verdict"]] for r in rows],
                    },
                ),
            ],
            out / "figures" / NAME / "growth_rate",
            "fraction of P-OVM vehicles among 1..N-1",
            "P-OVM in OVM traffic, paper ring (N = 12, a = 0.8): growth rate and verdict",
        )
    }
    shown = {f"fraction {_fraction(n):.1f}": spectra[n] for n in sc if _fraction(n) in (0.0, 0.5, 1.0)}
    figures["spectra"] = research.eigenvalue_spectra(
        shown, out / "figures" / NAME / "eigenvalues", 0.1, "P-OVM in OVM traffic on the paper ring: eigenvalues"
    )
    agree = [r for r in rows if r["simulation_verdict"] != "neutral"]
    mismatched = [r["fraction"] for r in agree if r["simulation_verdict"] != r["linear_verdict"]]
    first_stable = next((r["fraction"] for r in rows if r["linear_verdict"] == "stable"), None)
    checks = [
        Check(
            "OVM alone (fraction 0) is unstable on the paper's ring at a = 0.8 (simulation)",
            rows[0]["simulation_verdict"] == "unstable",
        ),
        Check(
            "P-OVM on every follower (fraction 1) is stable (simulation)", rows[-1]["simulation_verdict"] == "stable"
        ),
        Check(
            "the simulated growth rate has the linear verdict's sign at every fraction where it is not neutral",
            not mismatched,
        ),
    ]
    md = [
        "The paper's ring (N = 12, L = 264 m, cosine V, a = 0.8, where OVM is unstable) with a fraction of "
        "the vehicles 1..N-1 running P-OVM (`vehicles.mix`, placement `even`). The growth rate is half "
        "the fitted slope of the log deviation energy over t >= 10 s (`analysis.growth_rate`; neutral within "
        f"{analysis.NEUTRAL_RATE:g} 1/s); the initial perturbation is 0.01 m so the motion stays linear.",
        "",
        "| fraction | P-OVM vehicles | simulated growth [1/s] | simulation | linear max Re [1/s] "
        "| linear ln(rho)/dt [1/s] | linear (discrete) |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        md.append(
            f"| {r['fraction']:.1f} | {', '.join(map(str, r['povm_vehicles'])) or '-'} "
            f"| {fmt(r['growth_rate_per_s'], 4)} | {r['simulation_verdict']} | {r['linear_max_real_per_s']:.4f} "
            f"| {r['linear_discrete_growth_per_s']:.4f} | {r['linear_verdict']} |"
        )
    split = [r["fraction"] for r in rows if r["linear_continuous_verdict"] != r["linear_verdict"]]
    md += [
        "",
        "The linear verdict is the engine's one-step map (forward Euler velocity, Heun position, dt = 0.1 s), "
        "which is what the simulation integrates; the continuous-time real part is beside it. Both come from "
        "`model.linear.analyse_scenario` on each (mixed) ring, the same analysis `platoon stability` runs. "
        f"The discrete map is first stable at fraction {fmt(first_stable, 1)}. "
        + (
            "Simulation and linear analysis agree on every fraction."
            if not mismatched
            else f"They disagree at fraction(s) {', '.join(f'{f:.1f}' for f in mismatched)}."
        ),
        "",
    ]
    disagreements = []
    if mismatched:
        disagreements.append(
            "The simulated growth rate and the linear verdict differ at fraction(s) "
            + ", ".join(f"{f:.1f}" for f in mismatched)
            + "."
        )
    if split:
        disagreements.append(
            "At fraction(s) " + ", ".join(f"{f:.1f}" for f in split) + " the continuous-time linearisation says "
            "stable but the engine's discrete map (and the simulation) grow: the time step, not the law, decides there."
        )
    neutral = [r["fraction"] for r in rows if r["simulation_verdict"] == "neutral"]
    if neutral:
        disagreements.append(
            "At fraction(s) " + ", ".join(f"{f:.1f}" for f in neutral) + " the simulated growth rate is within the "
            "neutral band, so the simulation gives no verdict there."
        )
    numbers = {"rows": rows}
    return Outcome(NAME, "Penetration rate: P-OVM in OVM traffic", numbers, figures, md, checks, disagreements)


def _fraction(name: str) -> float:
    return int(name.rsplit("_f", 1)[1]) / 100.0
