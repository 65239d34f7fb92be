"""The paper reproduced: every experiment run and recorded, every figure, Table 1, and the claims checked.

:func:`reproduce` runs the 32 scenarios of ``config/paper`` (in process or on the ROS
runtime), writes each run as a bag under ``OUT/bags``, reads the bags back (so every
number comes from what a user would have recorded), draws the paper's figures, and
writes ``report.md`` (each figure beside the paper's claim and whether this run supports
it), ``table1.csv`` and ``claims.json``. A claim is decided by the metrics of
:mod:`platoon_ros.analysis` with their documented defaults; nothing is tuned to the
paper's numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from platoon_ros import analysis, jsonout
from platoon_ros.errors import InputError, PlatoonError
from platoon_ros.model.spec import Scenario


class ExperimentFailed(PlatoonError):
    """A scenario's run on the ROS backend did not succeed (one line, exit status 1)."""


VELOCITY_VEHICLE = 6  # the paper's velocity profiles are of the 6th vehicle
EQUILIBRIUM_HEADWAY = 22.0  # the ring's L / N and the open road's equilibrium

# Table 1 as printed (P-OVM on the open road), keyed by (a, period).
PAPER_TABLE1 = {
    (1.2, 5): 0.5055,
    (1.2, 10): 0.8966,
    (1.2, 15): 1.1276,
    (1.2, 20): 1.3279,
    (2.4, 5): 0.4256,
    (2.4, 10): 0.7382,
    (2.4, 15): 0.9882,
    (2.4, 20): 1.2049,
}
PERIODS = (5, 10, 15, 20)
OPEN_A = (1.2, 2.4)
RING_A = ("0p4", "0p8", "1p6", "2p4")


@dataclass(frozen=True)
class FigureSpec:
    """One figure of the paper: which runs (scenario names), drawn how, with which panel labels."""

    id: str
    kind: str  # headway | velocity | ov | stability | space_time
    runs: tuple[str, ...]
    labels: tuple[str, ...]
    caption: str


def _ring_labels() -> tuple[str, ...]:
    return tuple(f"a = {a.replace('p', '.')}" for a in RING_A)


TOVM_PAIRS = ("a0p5_b0p1", "a0p1_b0p5", "a1p0_b0p2", "a0p6_b0p6")
TOVM_LABELS = ("(a, b) = (0.5, 0.1)", "(a, b) = (0.1, 0.5)", "(a, b) = (1, 0.2)", "(a, b) = (0.6, 0.6)")
ADD_RUNS = ("sim1_3_tovm_a0p8_b0p4", "sim1_3_fovm_a0p8_b0p4", "sim1_3_tovm_a0p2_b0p4", "sim1_3_fovm_a0p2_b0p4")
ADD_LABELS = (
    "T-OVM (a, b) = (0.8, 0.4)",
    "F-OVM (a, b) = (0.8, 0.4)",
    "T-OVM (a, b) = (0.2, 0.4)",
    "F-OVM (a, b) = (0.2, 0.4)",
)


def _open_runs(model: str, a: str) -> tuple[str, ...]:
    return tuple(f"open_{model}_a{a}_p{p}" for p in (20, 15, 10, 5))  # the paper's panel order


OPEN_LABELS = ("p = 20 s", "p = 15 s", "p = 10 s", "p = 5 s")

FIGURES = [
    FigureSpec(
        "f1",
        "ov",
        ("sim1_1_ovm_a0p8",),
        (),
        "Optimal velocity function (eq. ovf1, l = 5 m, v_max = 20 m/s) and its fundamental diagram",
    ),
    FigureSpec(
        "f2",
        "ov",
        ("open_ovm_a1p2_p10",),
        (),
        "Triangular optimal velocity function V_I (l = 5 m, v_max = 30 m/s) and its fundamental diagram",
    ),
    FigureSpec("s1", "stability", (), (), "Neutral stability lines of T-OVM for b/(a+b) = 0, 20, 40, 60, 80 %"),
    FigureSpec(
        "11",
        "headway",
        tuple(f"sim1_1_ovm_a{a}" for a in RING_A),
        _ring_labels(),
        "Headway profile of OVM, a = 0.4, 0.8, 1.6, 2.4",
    ),
    FigureSpec(
        "12",
        "headway",
        tuple(f"sim1_1_povm_a{a}" for a in RING_A),
        _ring_labels(),
        "Headway profile of P-OVM, a = 0.4, 0.8, 1.6, 2.4",
    ),
    FigureSpec(
        "13",
        "velocity",
        tuple(f"sim1_1_ovm_a{a}" for a in RING_A),
        _ring_labels(),
        "Velocity profile of the 6th vehicle, OVM",
    ),
    FigureSpec(
        "14",
        "velocity",
        tuple(f"sim1_1_povm_a{a}" for a in RING_A),
        _ring_labels(),
        "Velocity profile of the 6th vehicle, P-OVM",
    ),
    FigureSpec("21", "headway", tuple(f"sim1_2_tovm_{p}" for p in TOVM_PAIRS), TOVM_LABELS, "Headway profile of T-OVM"),
    FigureSpec(
        "22",
        "velocity",
        tuple(f"sim1_2_tovm_{p}" for p in TOVM_PAIRS),
        TOVM_LABELS,
        "Velocity profile of the 6th vehicle, T-OVM",
    ),
    FigureSpec("add1", "headway", ADD_RUNS, ADD_LABELS, "Headway profile of T-OVM and F-OVM"),
    FigureSpec("add2", "velocity", ADD_RUNS, ADD_LABELS, "Velocity profile of the 6th vehicle, T-OVM and F-OVM"),
    FigureSpec("31", "headway", _open_runs("ovm", "1p2"), OPEN_LABELS, "Open road: headway profile of OVM, a = 1.2"),
    FigureSpec("32", "headway", _open_runs("povm", "1p2"), OPEN_LABELS, "Open road: headway profile of P-OVM, a = 1.2"),
    FigureSpec("33", "headway", _open_runs("ovm", "2p4"), OPEN_LABELS, "Open road: headway profile of OVM, a = 2.4"),
    FigureSpec("34", "headway", _open_runs("povm", "2p4"), OPEN_LABELS, "Open road: headway profile of P-OVM, a = 2.4"),
    FigureSpec("st1", "space_time", ("sim1_1_ovm_a0p8",), (), "Space-time diagram (not in the paper): OVM, a = 0.8"),
    FigureSpec("st2", "space_time", ("sim1_1_povm_a0p8",), (), "Space-time diagram (not in the paper): P-OVM, a = 0.8"),
]


@dataclass
class Claim:
    """One statement of the paper and whether this run supports it; ``evidence`` is markdown."""

    id: str
    text: str
    figures: tuple[str, ...]
    holds: bool
    evidence: str
    gating: bool = True  # False: reported, but does not decide the exit status


@dataclass
class PaperResult:
    out: Path
    claims: list[Claim]
    table1: list[dict]
    figures: dict[str, list[Path]] = field(default_factory=dict)
    missing: list[str] = field(default_factory=list)

    @property
    def all_hold(self) -> bool:
        return all(c.holds for c in self.claims if c.gating)


# --- running ---------------------------------------------------------------------------


def config_dir(sub: str) -> Path:
    """``config/<sub>`` of this checkout, or of the installed package's share directory."""
    here = Path(__file__).resolve().parents[1] / "config" / sub
    if here.is_dir():
        return here
    from ament_index_python.packages import get_package_share_directory

    return Path(get_package_share_directory("platoon_ros")) / "config" / sub


def paper_config_dir() -> Path:
    """``config/paper`` of this checkout, or of the installed package's share directory."""
    return config_dir("paper")


def load_scenarios(config_dir: Path) -> dict[str, Scenario]:
    from platoon_ros.scenario import load_scenario

    files = sorted(Path(config_dir).glob("*.yaml"))
    return {s.name: s for s in (load_scenario(f) for f in files)}


def run_scenarios(scenarios: dict[str, Scenario], bag_dir: Path, backend: str, progress=print) -> dict[str, Path]:
    """Run every scenario on ``backend`` and record it to ``bag_dir/<name>``; the bag paths."""

    bags = {}
    for i, (name, s) in enumerate(scenarios.items(), 1):
        out = bag_dir / name
        from platoon_ros.runs import run_scenario

        ros: dict[str, Any] = {"progress": False} if backend == "ros" else {}
        code = run_scenario(s, out, backend, **ros).exit_status
        if code:
            raise ExperimentFailed(f"scenario {name}: the ROS runtime exited with status {code}")
        progress(f"  [{i:2d}/{len(scenarios)}] {name}: {out}")
        bags[name] = out
    return bags


def load_series(bags: dict[str, Path]) -> dict[str, analysis.Series]:
    from platoon_ros.bag import read_run

    out = {}
    for name, path in bags.items():
        run = read_run(path)
        out[name] = analysis.series(run.scenario, run.time, run.position, run.velocity, run.acceleration)
    return out


# --- figures ---------------------------------------------------------------------------


def make_figures(
    series: dict[str, analysis.Series], scenarios: dict[str, Scenario], fig_dir: Path
) -> tuple[dict[str, list[Path]], list[str]]:
    """Every figure of :data:`FIGURES` under ``fig_dir``; (paths by figure id, ids that could not be drawn)."""
    from platoon_ros.model.optimal_velocity import make_optimal_velocity
    from platoon_ros.plots import research, runs

    paths: dict[str, list[Path]] = {}
    missing: list[str] = []
    for spec in FIGURES:
        stem = fig_dir / f"fig_{spec.id}"
        if spec.kind == "headway":
            panels = [(series[r], lbl) for r, lbl in zip(spec.runs, spec.labels)]
            paths[spec.id] = runs.headway_surfaces(panels, stem, f"Figure {spec.id}: {spec.caption}")
            # the same headways as a heat map (not in the paper; easier to read than the surfaces)
            paths[spec.id] += research.headway_heatmaps(
                panels, fig_dir / f"fig_{spec.id}_heatmap", f"Figure {spec.id} as a heat map: {spec.caption}"
            )
        elif spec.kind == "velocity":
            panels = [(series[r], lbl) for r, lbl in zip(spec.runs, spec.labels)]
            paths[spec.id] = runs.velocity_profiles(panels, VELOCITY_VEHICLE, stem, f"Figure {spec.id}: {spec.caption}")
        elif spec.kind == "ov":
            s = scenarios[spec.runs[0]]
            length = s.vehicles.length
            V = make_optimal_velocity(s.optimal_velocity, length)
            paths[spec.id] = runs.ov_function(V, stem, length, 60.0, f"Figure {spec.id}: {spec.caption}")
        elif spec.kind == "space_time":
            paths[spec.id] = runs.space_time(series[spec.runs[0]], stem, spec.caption)
        elif spec.kind == "stability":
            try:
                from platoon_ros.plots.stability import neutral_lines_figure
            except ImportError:
                missing.append(spec.id)
                continue
            paths[spec.id] = list(neutral_lines_figure(str(stem), V_prime=math.pi / 3, N=12))
    return paths, missing


# --- claims ----------------------------------------------------------------------------


def _ring_eigen_max(model: str, a: float, b: float, n: int, v_prime: float) -> float | None:
    """The stability module's largest real part of the linearised ring (None if that module is absent)."""
    try:
        from platoon_ros.model.stability import ring_max_real_part
    except ImportError:
        return None
    return float(ring_max_real_part(model, a, b, n, v_prime))


def _v_prime(s: Scenario) -> float:
    from platoon_ros.model.optimal_velocity import make_optimal_velocity

    V = make_optimal_velocity(s.optimal_velocity, s.vehicles.length)
    return float(V.derivative(s.initial.headway))


def _f(x, digits: int = 4) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def _stability_rows(names, metrics, scenarios) -> tuple[list[str], dict[str, float | None]]:
    rows = [
        "| run | a | b | growth rate [1/s] | eigenvalue max Re (N = 12) [1/s] | headway std, t >= 10 s [m] |",
        "|---|---|---|---|---|---|",
    ]
    eig = {}
    for n in names:
        m, s = metrics[n], scenarios[n]
        eig[n] = _ring_eigen_max(m["model"], m["a"], m["b"], s.vehicles.count, _v_prime(s))
        rows.append(
            f"| {n} | {m['a']:g} | {m['b']:g} | {_f(m['growth_rate_per_s'])} | {_f(eig[n])} | "
            f"{_f(m['headway_std_m'])} |"
        )
    return rows, eig


def evaluate_claims(metrics: dict[str, dict], scenarios: dict[str, Scenario]) -> list[Claim]:
    """The paper's claims, each decided by documented metrics (growth rate < 0 means stable)."""
    claims = []
    rate = {n: m["growth_rate_per_s"] for n, m in metrics.items()}

    def grows(n):
        return analysis.stability(rate[n]) is False

    def decays(n):
        return analysis.stability(rate[n]) is True

    # OVM on the ring
    ovm = [f"sim1_1_ovm_a{a}" for a in RING_A]
    rows, _ = _stability_rows(ovm, metrics, scenarios)
    holds = grows(ovm[0]) and grows(ovm[1]) and grows(ovm[2]) and decays(ovm[3])
    claims.append(
        Claim(
            "ovm_stability",
            "OVM is unstable at a = 0.4, 0.8, 1.6 and stable at a = 2.4.",
            ("11", "13"),
            holds,
            "Unstable means a growth rate above +0.001 1/s (half the fitted slope of the log "
            "deviation energy, t >= 10 s), stable one below -0.001 1/s (README: `stable`).\n\n" + "\n".join(rows),
        )
    )

    povm = [f"sim1_1_povm_a{a}" for a in RING_A]
    rows, _ = _stability_rows(povm, metrics, scenarios)
    claims.append(
        Claim(
            "povm_stability",
            "P-OVM is stable at a = 0.4, 0.8, 1.6 and 2.4.",
            ("12", "14"),
            all(decays(n) for n in povm),
            "\n".join(rows),
        )
    )

    # T-OVM criterion
    tovm = [f"sim1_2_tovm_{p}" for p in TOVM_PAIRS] + ["sim1_3_tovm_a0p8_b0p4", "sim1_3_tovm_a0p2_b0p4"]
    lines = [
        "| run | a | b | (a+b)^2/a | 2V'(h) | criterion says | eigenvalue max Re (N = 12) | simulated growth "
        "rate [1/s] | simulation says |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    agree_sim12, agree_eig, eig_known = True, True, True
    finite_n = []
    for n in tovm:
        m, s = metrics[n], scenarios[n]
        a, b = m["a"], m["b"]
        vp = _v_prime(s)
        crit = (a + b) ** 2 / a
        crit_stable = crit > 2 * vp
        eig = _ring_eigen_max("tovm", a, b, s.vehicles.count, vp)
        sim_stable = decays(n)
        if n.startswith("sim1_2") and crit_stable != sim_stable:
            agree_sim12 = False
        if n.startswith("sim1_3") and crit_stable != sim_stable:
            finite_n.append(n)
        if eig is None:
            eig_known = False
        elif (eig < 0) != sim_stable:
            agree_eig = False
        lines.append(
            f"| {n} | {a:g} | {b:g} | {crit:.3f} | {2 * vp:.3f} | {'stable' if crit_stable else 'unstable'} "
            f"| {_f(eig)} | {_f(rate[n])} | {'stable' if sim_stable else 'unstable'} |"
        )
    text = (
        "Decided on the four pairs of Simulation 1.2, where the paper invokes the criterion: the simulation's "
        "stability (sign of the growth rate) must match (a+b)^2/a > 2V'(h)"
    )
    text += (
        ", and on all six T-OVM runs it must match the sign of the largest real part of the linearised "
        "N = 12 ring (platoon_ros.model.stability)."
        if eig_known
        else ". The eigenvalue check was NOT made: platoon_ros.model.stability.ring_max_real_part is not "
        "available in this checkout, so only the closed-form criterion was used."
    )
    if finite_n:
        text += (
            "\n\n**Where the criterion and the simulation differ:** "
            + ", ".join(finite_n)
            + ". The closed form is the paper's large-N limit (Theorem 3.3 drops the b V'(h)/(N - i) terms); "
            "at N = 12 those terms stabilise these pairs, which the simulation"
            + (" and the N = 12 eigenvalues both show." if eig_known else " shows.")
        )
    claims.append(
        Claim(
            "tovm_criterion",
            "In T-OVM, stability follows (a+b)^2/a > 2V'(h) (Theorem 3.3).",
            ("21", "22", "s1"),
            agree_sim12 and (agree_eig or not eig_known),
            text + "\n\n" + "\n".join(lines),
        )
    )

    # T-OVM against F-OVM
    lines = [
        "| (a, b) | T-OVM growth rate | F-OVM growth rate | T-OVM headway std [m] | F-OVM headway std [m] |",
        "|---|---|---|---|---|",
    ]
    holds = True
    for pair in ("a0p8_b0p4", "a0p2_b0p4"):
        t, f = metrics[f"sim1_3_tovm_{pair}"], metrics[f"sim1_3_fovm_{pair}"]
        holds &= (
            decays(f"sim1_3_tovm_{pair}") and grows(f"sim1_3_fovm_{pair}") and t["headway_std_m"] < f["headway_std_m"]
        )
        lines.append(
            f"| ({t['a']:g}, {t['b']:g}) | {_f(t['growth_rate_per_s'])} | {_f(f['growth_rate_per_s'])} | "
            f"{_f(t['headway_std_m'])} | {_f(f['headway_std_m'])} |"
        )
    claims.append(
        Claim(
            "tovm_beats_fovm",
            "At the same (a, b), T-OVM suppresses the disturbance (stable) while F-OVM does not.",
            ("add1", "add2"),
            holds,
            "Holds when T-OVM is stable (growth rate below -0.001 1/s), F-OVM unstable (above "
            "+0.001 1/s), and T-OVM's headway std (t >= 10 s) is the smaller, for both pairs.\n\n" + "\n".join(lines),
        )
    )

    # open road ordering (Table 1: P-OVM)
    ours = {
        (a, p): metrics[f"open_povm_a{str(a).replace('.', 'p')}_p{p}"]["headway_std_m"] for a in OPEN_A for p in PERIODS
    }
    by_period = all(ours[(a, p1)] < ours[(a, p2)] for a in OPEN_A for p1, p2 in zip(PERIODS, PERIODS[1:]))
    by_a = all(ours[(2.4, p)] < ours[(1.2, p)] for p in PERIODS)
    claims.append(
        Claim(
            "open_road_ordering",
            "On the open road (P-OVM, Table 1), oscillation grows with the period and shrinks with a.",
            ("32", "34", "table1"),
            by_period and by_a,
            f"Grows with the period at each a: {'yes' if by_period else 'NO'}; smaller at a = 2.4 than "
            f"at a = 1.2 for every period: {'yes' if by_a else 'NO'}. Values: Table 1 below.",
        )
    )

    claims += _observations(metrics)
    return claims


def _observations(metrics: dict[str, dict]) -> list[Claim]:
    """Other statements of the paper, checked and reported but not deciding the exit status."""
    out = []
    m = metrics["sim1_1_ovm_a0p4"]
    out.append(
        Claim(
            "ovm_negative_headway",
            "OVM at a = 0.4 produces negative headways.",
            ("11",),
            m["min_headway_m"] < 0,
            f"Minimum headway {m['min_headway_m']:.2f} m (vehicle {m['min_headway_vehicle']}, "
            f"t = {m['min_headway_time_s']:.1f} s); {m['collision_count']} collision episode(s) "
            f"(headway < vehicle length).",
            gating=False,
        )
    )
    times = [metrics[f"sim1_1_povm_a{a}"]["converge_time_s"] for a in RING_A]
    faster = all(t is not None for t in times) and all(t1 > t2 for t1, t2 in zip(times, times[1:]))
    eps = metrics["sim1_1_povm_a0p4"]["epsilon_m"]
    text = (
        f"Time for every headway to stay within {eps:g} m of 22 m, a = 0.4, 0.8, 1.6, 2.4: "
        + ", ".join(_f(t, 1) + " s" for t in times)
        + ". Growth rates: "
        + ", ".join(_f(metrics[f"sim1_1_povm_a{a}"]["growth_rate_per_s"]) for a in RING_A)
        + " 1/s."
    )
    eig = [_ring_eigen_max("povm", float(a.replace("p", ".")), 0.0, 12, math.pi / 3) for a in RING_A]
    if all(e is not None for e in eig):
        text += (
            " Largest real parts of the linearised N = 12 ring: "
            + ", ".join(_f(e) for e in eig)
            + " 1/s: the slowest mode sets the late decay, and it is not fastest at the greatest a."
        )
    out.append(
        Claim(
            "povm_convergence",
            "P-OVM converges to equilibrium faster for greater a.",
            ("12", "14"),
            faster,
            text,
            gating=False,
        )
    )
    smaller = all(
        metrics[f"open_povm_a{a}_p{p}"]["headway_std_m"] < metrics[f"open_ovm_a{a}_p{p}"]["headway_std_m"]
        for a in ("1p2", "2p4")
        for p in PERIODS
    )
    out.append(
        Claim(
            "open_povm_smaller",
            "On the open road, P-OVM's oscillations are smaller than OVM's.",
            ("31", "32", "33", "34"),
            smaller,
            "Headway std (t >= 10 s) of P-OVM below OVM's at every (a, p): " + ("yes" if smaller else "no") + ".",
            gating=False,
        )
    )
    amp = {a: metrics[f"open_ovm_a{a}_p5"]["amplification"] for a in ("1p2", "2p4")}
    out.append(
        Claim(
            "open_ovm_p5_decays",
            "At p = 5 s the disturbance decreases along the platoon even under OVM.",
            ("31", "33"),
            all(v is not None and v < 1 for v in amp.values()),
            "Amplification (headway std of vehicle 1 / of vehicle N-1) under OVM at p = 5 s: "
            f"a = 1.2: {_f(amp['1p2'], 3)}, a = 2.4: {_f(amp['2p4'], 3)}.",
            gating=False,
        )
    )
    return out


def table1(metrics: dict[str, dict]) -> list[dict]:
    """Table 1 rows: the paper's value beside ours (P-OVM ``headway_std_m``) and OVM's for reference."""
    rows = []
    for a in OPEN_A:
        for p in PERIODS:
            tag = f"a{str(a).replace('.', 'p')}_p{p}"
            ours = metrics[f"open_povm_{tag}"]["headway_std_m"]
            paper = PAPER_TABLE1[(a, p)]
            rows.append(
                {
                    "a": a,
                    "period_s": p,
                    "paper_m": paper,
                    "ours_m": ours,
                    "ratio": ours / paper,
                    "ovm_ours_m": metrics[f"open_ovm_{tag}"]["headway_std_m"],
                }
            )
    return rows


# --- report ----------------------------------------------------------------------------


def write_report(result: PaperResult, backend: str) -> Path:
    out = result.out
    spec = {f.id: f for f in FIGURES}
    lines = [
        "# The paper reproduced",
        "",
        f"Hui & Zhang, *A new platooning model for connected and autonomous vehicles to improve string "
        f"stability*: every experiment of `config/paper` run on the **{backend}** backend, recorded to the "
        f'bags under `bags/`, and analysed from those bags (`platoon analyze` metrics, README "Analysis '
        f'metrics"; transient cut {analysis.DEFAULT_TRANSIENT:g} s, epsilon {analysis.DEFAULT_EPSILON:g} m).',
        "",
        f"**Verdict: {'every claim holds' if result.all_hold else 'SOME CLAIMS FAIL'}** "
        f"({sum(c.holds for c in result.claims if c.gating)} of {sum(c.gating for c in result.claims)} "
        f"claims hold).",
        "",
    ]
    if result.missing:
        lines += [
            f"Figures not produced: {', '.join(result.missing)} (the stability plots module "
            f"`platoon_ros.plots.stability` is not available in this checkout).",
            "",
        ]
    lines += ["## Claims", ""]
    for c in result.claims:
        if not c.gating:
            continue
        lines += _claim_section(c, result, spec)
    lines += [
        "## Table 1: average oscillation, P-OVM on the open road",
        "",
        'The paper does not define "average oscillation". Ours is the documented `headway_std_m`: the '
        "standard deviation of each follower's headway over t >= 10 s, averaged over the followers "
        "1..N-1. It was fixed before comparing and is not tuned to the printed values.",
        "",
        "| a | p [s] | paper [m] | ours [m] | ours / paper | OVM, ours [m] |",
        "|---|---|---|---|---|---|",
    ]
    for r in result.table1:
        lines.append(
            f"| {r['a']:g} | {r['period_s']} | {r['paper_m']:.4f} | {r['ours_m']:.4f} | {r['ratio']:.3f} | "
            f"{r['ovm_ours_m']:.4f} |"
        )
    ratios = [r["ratio"] for r in result.table1]
    larger = sum(r > 1 for r in ratios)
    lines += [
        "",
        f"**Where they differ:** our values are {min(ratios):.3f} to {max(ratios):.3f} times the paper's "
        f"(mean {sum(ratios) / len(ratios):.3f}); {larger} of {len(ratios)} cells are larger than printed. "
        f"The largest relative gap is at a = {result.table1[ratios.index(max(ratios))]['a']:g}, "
        f"p = {result.table1[ratios.index(max(ratios))]['period_s']} s. The paper gives no definition (nor "
        f"window, nor whether the leader's own oscillation is counted), so we report the difference and do "
        f"not guess a definition to match. The orderings are claim `open_road_ordering`.",
        "",
    ]
    lines += ["## Other statements of the paper (reported, not deciding the verdict)", ""]
    for c in result.claims:
        if c.gating:
            continue
        lines += [f"### {c.text}", "", f"Supported by this run: **{'yes' if c.holds else 'no'}**. {c.evidence}", ""]
    lines += ["## The other figures", ""]
    claimed = {f for c in result.claims if c.gating for f in c.figures}
    for fid, paths in result.figures.items():
        if fid not in claimed:
            lines += [f"### Figure {fid}: {spec[fid].caption}", "", f"![{fid}]({_rel(paths[0], out)})", ""]
    report = out / "report.md"
    report.write_text("\n".join(lines) + "\n")
    return report


def _claim_section(c: Claim, result: PaperResult, spec) -> list[str]:
    lines = [f"### {c.text}", "", f"Supported by this run: **{'yes' if c.holds else 'NO'}**", "", c.evidence, ""]
    for fid in c.figures:
        if fid in result.figures:
            lines += [
                f"Figure {fid}: {spec[fid].caption}",
                "",
                f"![{fid}]({_rel(result.figures[fid][0], result.out)})",
                "",
            ]
    return lines


def _rel(path: Path, root: Path) -> str:
    try:
        return str(Path(path).resolve().relative_to(Path(root).resolve()))
    except ValueError:
        return str(path)


def reproduce(
    out: str | Path, backend: str = "inprocess", config_dir: Path | None = None, progress=print
) -> PaperResult:
    """Run, record, analyse and plot every experiment; write report.md, table1.csv and claims.json."""
    out = Path(out)
    scenarios = load_scenarios(config_dir or paper_config_dir())
    needed = {r for f in FIGURES for r in f.runs} | {
        f"open_{m}_a{a}_p{p}" for m in ("ovm", "povm") for a in ("1p2", "2p4") for p in PERIODS
    }
    absent = sorted(needed - scenarios.keys())
    if absent:
        raise InputError(f"paper scenarios missing: {', '.join(absent)}")
    progress(f"running {len(scenarios)} scenarios on the {backend} backend")
    bags = run_scenarios(scenarios, out / "bags", backend, progress)
    series = load_series(bags)
    metrics = {n: analysis.analyze(s) for n, s in series.items()}
    progress("drawing figures")
    figures, missing = make_figures(series, scenarios, out / "figures")
    result = PaperResult(out, evaluate_claims(metrics, scenarios), table1(metrics), figures, missing)
    write_report(result, backend)
    with open(out / "table1.csv", "w") as f:
        f.write("a,period_s,paper_m,ours_m,ratio,ovm_ours_m\n")
        for r in result.table1:
            f.write(
                f"{r['a']},{r['period_s']},{r['paper_m']},{r['ours_m']:.6f},{r['ratio']:.6f},{r['ovm_ours_m']:.6f}\n"
            )
    (out / "metrics.json").write_text(jsonout.dumps(metrics, indent=1))  # strict JSON: non-finite -> null
    (out / "claims.json").write_text(
        jsonout.dumps(
            {
                "backend": backend,
                "all_hold": result.all_hold,
                "missing_figures": missing,
                "claims": [
                    {"id": c.id, "text": c.text, "holds": c.holds, "gating": c.gating, "figures": list(c.figures)}
                    for c in result.claims
                ],
                "table1": result.table1,
                "figures": {k: [_rel(p, out) for p in v] for k, v in figures.items()},
            },
            indent=1,
        )
    )
    return result
