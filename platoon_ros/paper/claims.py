"""The paper's claims decided by documented metrics, and Table 1 beside the printed one."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from platoon_ros import analysis
from platoon_ros.model.spec import Scenario
from platoon_ros.paper.catalogue import OPEN_A, PAPER_TABLE1, PERIODS, RING_A, TOVM_PAIRS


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
