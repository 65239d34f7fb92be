"""``platoon stability``: linear and string stability of a scenario, with communication delay."""

from __future__ import annotations

from typing import TYPE_CHECKING

from platoon_ros.commands.options import add_scenario_arguments
from platoon_ros.jsonout import dumps

if TYPE_CHECKING:  # only for the annotations: the command imports its modules in main
    from platoon_ros.model.spec import Scenario


def add_parser(sub) -> None:
    p = sub.add_parser(
        "stability",
        help="linear/string stability of a scenario (eigenvalues, delay, frequency response)",
        description="Analyse SCENARIO.yaml at its equilibrium: eigenvalues of the linearised platoon "
        "(continuous time and the exact one-step map of the integrator), the paper's "
        "closed-form criterion, delays from network.*.delay, and on the open road the "
        "frequency response from the leader to every follower.",
    )
    add_scenario_arguments(p, "network.leader.delay=0.5 (repeatable)")
    p.add_argument("--json", action="store_true", help="print the report as strict JSON (a non-finite number is null)")
    p.add_argument(
        "--critical-delay",
        action="store_true",
        help="also compute the critical delay tau* on the leader and the predecessor link",
    )
    p.add_argument(
        "--safe-delay",
        action="store_true",
        help="also compute the safe delay (no collision) on the leader link by simulation",
    )
    p.add_argument("--plots", metavar="DIR", help="write the stability figures (PNG + SVG) to DIR")
    p.add_argument(
        "--measure",
        metavar="BAG",
        help="open road: also measure the follower amplitudes in a recorded run of this scenario "
        "(last max(20 s, one period)) and compare them with the prediction",
    )
    p.set_defaults(func=main)


def main(args) -> int:
    from platoon_ros import stability_report
    from platoon_ros.scenario import load_scenario

    s = load_scenario(args.scenario, args.overrides)
    if stability_report.numerical_only(s):
        return _any_law(s, args)
    # the paper's closed forms, plus the same answers by the numerical linearisation every law gets
    report = stability_report.report(s, critical_delays=args.critical_delay)
    if args.safe_delay:
        from platoon_ros.safe_delay import safe_delay

        report["safe_delay"] = safe_delay(s, s.model["a"], s.model.params.get("b", 0.0), "leader").as_dict()
    if args.measure:
        report["measured"] = measure_bag(args.measure, report)
    if args.plots:
        from platoon_ros.plots import stability as figs

        report["plots"] = [str(x) for x in figs.scenario_figures(s, args.plots)]
    if args.json:
        print(dumps(report, indent=2))
    else:
        print(format_report(report))
    return 0


def _any_law(s: Scenario, args) -> int:
    """Any law, a mixed platoon or an actuator lag: the numerical linearisation (``model.linear``)."""
    from platoon_ros.cli import UsageError
    from platoon_ros.stability_report import law_report

    what = "a mixed platoon" if s.vehicles.overrides or s.vehicles.switches else s.model.type
    for flag, given in (
        ("--critical-delay", args.critical_delay),
        ("--safe-delay", args.safe_delay),
        ("--plots", args.plots),
        ("--measure", args.measure),
    ):
        if given:
            raise UsageError(
                f"{flag}: only for the paper's laws (ovm, povm, tovm, fovm) without a lag or overrides, not {what}"
            )
    report = law_report(s)
    if args.json:
        print(dumps(report, indent=2))
        return 0
    print(format_any(report))
    return 0


def format_any(report: dict) -> str:
    """The text form of ``_any_law``'s report."""
    r, per_vehicle = report, report["vehicles"]  # the report's rows, one a vehicle
    laws = sorted({v["law"] for v in per_vehicle if v["law"]})
    d = r["delay"]
    lines = [
        f"stability {r['scenario']}: {', '.join(laws)}{' (mixed)' if r['mixed'] else ''}, N = {r['count']}, "
        f"{'ring' if r['ring'] else 'open road'}, dt = {r['dt']:g} s; "
        f"equilibrium v = {r['equilibrium']['velocity']:.4g} m/s",
        f"  delays: leader {d['leader']:g} s ({d['leader_steps']} steps), predecessor {d['predecessor']:g} s "
        f"({d['predecessor_steps']} steps); lags {sorted({v['lag_tau'] for v in per_vehicle})} s",
    ]
    if r.get("note"):
        lines.append(f"  note: analyses {r['note']}")
    if r["ignored_impairments"]:
        lines.append(f"  note: jitter/loss on {', '.join(r['ignored_impairments'])} not part of the linear analysis")
    c, q = r["continuous"], r["discrete"]
    if c["max_real"] is None:
        lines.append(f"  continuous time: {c['method']}")
    else:
        lines.append(f"  continuous time: max Re(lambda) = {c['max_real']:+.6f} 1/s -> {c['verdict']} ({c['method']})")
    fam = r.get("family")
    if fam and fam["dimension"]:
        lines.append(
            f"  a family of equilibria of dimension {fam['dimension']} besides the translation (eigenvalue 1 each: "
            "a perturbation along it lands on another equilibrium); the verdicts below are on the rest"
        )
    lines.append(
        f"  one-step map: spectral radius {q['spectral_radius']:.8f} per step (growth {q['growth']:+.6f} 1/s) "
        f"-> {q['verdict']} ({q['state_dimension']} states)"
    )
    hw = r.get("headways")
    if r["ring"] and hw and (hw["verdict"] != q["verdict"] or abs(hw["spectral_radius"] - q["spectral_radius"]) > 1e-4):
        lines.append(
            f"  headways (the part of the map they observe): spectral radius {hw['spectral_radius']:.8f} "
            f"(growth {hw['growth']:+.6f} 1/s) -> {hw['verdict']}"
        )
    if r.get("sides"):
        vs = ", ".join(
            f"{k}: {v['discrete_verdict']}"
            + (f", head-to-tail max {v['string_head_to_tail']:.4g}" if "string_head_to_tail" in v else "")
            for k, v in r["sides"].items()
        )
        lines.append(
            f"  vehicles {', '.join(map(str, r['kinks']))} sit on a kink of their law; one-sided linearisations "
            f"({vs}): a verdict only where both sides agree"
        )
    if r.get("string_verdict") == "undetermined":
        lines.append("  string stability undetermined: the two sides of the kink disagree (see sides)")
    for kind, st in (r["string"] or {}).items():
        lines.append(
            f"  string stability ({kind}): head-to-tail max {st['head_to_tail']['max']:.4f}, predecessor->follower "
            f"max {st['predecessor']['max']:.4f} (vehicle {st['predecessor']['follower']}), leader->follower max "
            f"{st['leader']['max']:.4f} -> {'string stable' if st['string_stable'] else 'string unstable'}"
        )
    return "\n".join(lines)


def measure_bag(path: str, report: dict) -> dict:
    """Follower headway amplitudes measured from a bag against the report's discrete-time prediction."""
    from platoon_ros import bag
    from platoon_ros.cli import UsageError
    from platoon_ros.model.platoon import headways
    from platoon_ros.model.string_stability import measured_amplitudes

    if "string" not in report:
        raise UsageError("--measure: only open-road scenarios have a frequency response to compare with")
    run = bag.read_run(path)
    n = report["N"]
    if run.position.shape[1] != n:
        raise UsageError(f"--measure {path!r}: the bag has {run.position.shape[1]} vehicles, the scenario {n}")
    g = report["string"]
    measured = measured_amplitudes(run.time, headways(run.position, None)[:, :-1], g["period"])
    predicted = g["predicted_headway_amplitude_discrete"]
    return {
        "bag": str(path),
        "headway_amplitude": measured.tolist(),
        "relative_error": [float(m / p - 1.0) for m, p in zip(measured, predicted)],
    }


def _fmt_delay(d: dict) -> str:
    return f"{d['seconds']:g} s ({d['steps']} steps)"


def format_report(r: dict) -> str:
    lines = [
        f"stability {r['scenario']}: {r['model']} on the {r['road']} road, N={r['N']}, a={r['a']:g}, "
        f"b={r['b']:g}, dt={r['dt']:g} s"
    ]
    lines.append(
        f"  delays: leader {_fmt_delay(r['delay']['leader'])}, predecessor {_fmt_delay(r['delay']['predecessor'])}"
    )
    if r.get("note"):
        lines.append(f"  note: analyses {r['note']}")
    if r["ignored_impairments"]:
        lines.append(f"  note: jitter/loss on {', '.join(r['ignored_impairments'])} not part of the linear analysis")
    e = r["equilibrium"]
    kind = "uniform" if e["uniform"] else "delayed relative"
    lines.append(
        f"  {kind} equilibrium: v = {e['velocity']:.4f} m/s, headways {e['headway_min']:.4f}.."
        f"{e['headway_max']:.4f} m, V' {e['V_prime_min']:.4f}..{e['V_prime_max']:.4f} 1/s"
    )
    c = r["continuous"]
    zm = ", zero mode excluded" if c["zero_mode_excluded"] else ""
    lines.append(f"  continuous time: max Re(lambda) = {c['max_real_part']:+.6f} 1/s{zm} -> {c['verdict']}")
    lines.append(f"    ({c['method']})")
    d = r["discrete"]
    lines.append(
        f"  discrete time: spectral radius = {d['spectral_radius']:.8f} per step "
        f"(growth {d['growth_rate']:+.6f} 1/s) -> {d['verdict']}"
    )
    lines.append(f"    ({d['method']}, {d['state_dimension']} states)")
    if "criterion" in r:
        k = r["criterion"]
        verdict = "satisfied (stable)" if k["stable"] else "not satisfied"
        lines.append(
            f"  criterion ({k['theorem']}): {k['formula']}: {k['lhs']:.4f} vs {k['rhs']:.4f} "
            f"(V'(h) = {k['V_prime']:.4f}) -> {verdict}"
        )
        agree = "agrees with" if k["agrees_with_finite_N"] else "DISAGREES with"
        note = f"; {k['note']}" if k["note"] else ""
        lines.append(f"    {agree} the finite-N eigenvalues{note}")
    if "string" in r:
        g = r["string"]
        lines.append(
            f"  string stability (leader A = {g['amplitude']:g} m/s, p = {g['period']:g} s, "
            f"omega = {g['omega']:.4f} rad/s):"
        )
        amps = ", ".join(f"{x:.3f}" for x in g["predicted_headway_amplitude_discrete"])
        lines.append(f"    predicted headway amplitudes, followers 1..N-1 (m, discrete time): {amps}")
        lines.append(
            f"    head-to-tail |h_1/h_N-1| at omega = {g['head_to_tail_at_omega']:.4f}; "
            f"max over omega = {g['head_to_tail_max']:.4f} at {g['head_to_tail_argmax_omega']:.3f} rad/s"
            f" -> {'string stable' if g['string_stable'] else 'string unstable'}"
        )
        lo, hi = g["perceived_gap_range"]
        lin = "inside" if g["linear_range"] else "LEAVES"
        lines.append(f"    perceived gaps swing {lo:.2f}..{hi:.2f} m: {lin} the range where V' is constant")
    if "measured" in r:
        m = r["measured"]
        amps = ", ".join(f"{x:.3f}" for x in m["headway_amplitude"])
        worst = max(abs(e) for e in m["relative_error"])
        lines.append(f"    measured in {m['bag']}: {amps} (largest deviation from the prediction {worst:.2%})")
    if "critical_delay" in r:
        for lk, cd in r["critical_delay"].items():
            cont = (
                f"{cd['continuous']:.4f} s"
                if cd["continuous"] is not None
                else f"none up to {cd['continuous_searched_to']:g} s"
            )
            disc = (
                f"{cd['discrete_steps']} steps ({cd['discrete']:g} s)"
                if cd["discrete"] is not None
                else f"none up to {cd['discrete_searched_to']:g} s"
            )
            lines.append(f"  critical delay on the {lk} link: continuous {cont}; discrete {disc}")
    if "safe_delay" in r:
        sd = r["safe_delay"]
        if sd["steps"][0] < 0:
            txt = "collides even without delay"
        elif not sd["bounded"][0]:
            txt = f"no collision up to {sd['max_steps'] * sd['dt']:g} s"
        else:
            txt = (
                f"{sd['seconds'][0]:g} s ({sd['steps'][0]} steps); min headway {sd['min_headway_safe'][0]:.3f} m "
                f"there, {sd['min_headway_above'][0]:.3f} m one step more"
            )
        lines.append(f"  safe delay on the leader link (simulation): {txt}")
    for path in r.get("plots", []):
        lines.append(f"  wrote {path}")
    return "\n".join(lines)
