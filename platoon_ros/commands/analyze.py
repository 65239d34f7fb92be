"""``platoon analyze BAG... [--json] [--plot DIR]``: metrics of recorded runs, from the bags alone."""

from __future__ import annotations

from pathlib import Path

from platoon_ros.commands.options import DOMAIN_ID_HELP, add_domain_id_argument, check_domain_id, check_number
from platoon_ros.jsonout import dumps


def add_parser(sub) -> None:
    from platoon_ros.analysis import DEFAULT_EPSILON, DEFAULT_TRANSIENT

    p = sub.add_parser(
        "analyze",
        help="headway oscillation, collisions, convergence, growth rate of recorded runs",
        description="Analyse recorded runs from their bags alone (the scenario comes from "
        "/world/scenario). Several bags are compared side by side. Metrics: README "
        "'Analysis metrics'.",
    )
    p.add_argument("bags", nargs="*", metavar="BAG", help="bag directory or .mcap file")
    p.add_argument(
        "--live",
        action="store_true",
        help="instead of bags, analyse the run on the ROS 2 domain "
        "(/world/scenario, /world/states, e.g. from 'platoon replay') once it is complete",
    )
    p.add_argument(
        "--timeout", type=float, metavar="S", help="--live: give up waiting after S seconds and analyse what arrived"
    )
    add_domain_id_argument(p, "--live: " + DOMAIN_ID_HELP)
    p.add_argument(
        "--namespace",
        metavar="NAME",
        help="the platoon's ROS namespace (a run with --namespace NAME): its /NAME/world/states; "
        "default: a bag's only platoon, found in the bag; --live: the root namespace",
    )
    p.add_argument(
        "--json",
        action="store_true",
        help="print the metrics as strict JSON (a list, one object per bag; a non-finite number is null)",
    )
    p.add_argument("--plot", metavar="DIR", help="write each run's figures (PNG and SVG) under DIR/<run name>/")
    p.add_argument(
        "--transient",
        type=float,
        default=DEFAULT_TRANSIENT,
        metavar="SECONDS",
        help="windowed metrics ignore t < SECONDS (default: %(default)s)",
    )
    p.add_argument(
        "--epsilon",
        type=float,
        default=DEFAULT_EPSILON,
        metavar="METRES",
        help="convergence band around the equilibrium headway (default: %(default)s)",
    )
    p.add_argument("--vehicle", type=int, metavar="I", help="vehicle of the velocity profile (default: N / 2)")
    p.set_defaults(func=main)


def analyze_bag(path: str, transient: float, epsilon: float, namespace: str | None = None):
    """(Series, metrics dict) of one bag; the metrics also name the bag and say if it was complete."""
    from platoon_ros import analysis
    from platoon_ros.bag import read_run, run_status

    run = read_run(path, namespace)
    s = analysis.series(run.scenario, run.time, run.position, run.velocity, run.acceleration)
    status, reason = run_status(path)
    metrics = {
        "bag": str(path),
        "complete": bool(run.complete),
        "status": status,
        "reason": reason,
        **analysis.analyze(s, transient, epsilon),
    }
    if run.scenario.world.engine == "sumo":  # SUMO's cut-ins and the policy's effect
        from platoon_ros.sumo.report import cut_ins

        metrics["cut_in_policy"] = run.scenario.world.cut_in_policy
        metrics["cut_ins"] = cut_ins(run.scenario, run.time, run.acceleration, run.events)
    return s, metrics


def main(args) -> int:

    from platoon_ros import analysis
    from platoon_ros.cli import UsageError

    check_number("--transient", args.transient, zero=True)
    check_number("--epsilon", args.epsilon)
    if args.live:
        return _live(args)
    if not args.bags:
        raise UsageError("give at least one BAG, or --live")
    results, runs = [], []
    for path in args.bags:
        s, m = analyze_bag(path, args.transient, args.epsilon, args.namespace)
        if args.vehicle is not None and not 1 <= args.vehicle <= s.count:
            raise UsageError(f"--vehicle {args.vehicle}: {path} has vehicles 1..{s.count}")
        runs.append(s)
        results.append(m)
    plots: list[Path] = []
    if args.plot:
        from platoon_ros.plots.runs import run_figures

        for s, path in zip(runs, args.bags):
            plots += run_figures(s, Path(args.plot) / (s.name or Path(path).name), args.vehicle)
    if args.json:
        print(dumps(results, indent=1))
    else:
        labels = [Path(p).name for p in args.bags]
        print(analysis.comparison_table(results, labels))
        for m in results:
            if not m["complete"]:
                print(f"note: {m['bag']} was cut short (TRUNCATED); its metrics cover the {m['states']} states read")
            if m["status"] not in ("", "ok"):
                print(
                    f"note: {m['bag']}: the run's status is {m['status']}" + (f": {m['reason']}" if m["reason"] else "")
                )
            for c in m["collisions"][:5]:
                print(
                    f"collision in {Path(m['bag']).name}: vehicle {c['vehicle']} at t = {c['time_s']:.1f} s "
                    f"(headway {c['headway_m']:.2f} m)"
                )
            if m["collision_count"] > 5:
                print(f"  ... {m['collision_count'] - 5} more collision episode(s) in {Path(m['bag']).name}")
            if "cut_ins" in m:
                from platoon_ros.sumo.report import lines

                print("\n".join(lines(m, Path(m["bag"]).name)))
    if plots:
        print(f"plots ({len(plots)} files): {Path(args.plot)}", flush=True)
    return 0


def _live(args) -> int:
    import sys

    from platoon_ros.cli import EXIT_FAILED, UsageError

    if args.bags:
        raise UsageError("--live analyses the live domain: give no BAG with it")
    if args.timeout is not None and not args.timeout > 0:
        raise UsageError(f"--timeout {args.timeout!r}: must be > 0")
    check_domain_id(args.domain_id)
    from platoon_ros.ros.analysis_node import analyze_live
    from platoon_ros.ros.interface import namespace_of, namespace_problem, resolve

    if problem := namespace_problem(args.namespace or ""):
        raise UsageError(f"--namespace: {problem}")
    ns = namespace_of(args.namespace or "")

    try:
        m = analyze_live(
            args.transient,
            args.epsilon,
            args.timeout,
            args.domain_id,
            ready=lambda: print(
                f"listening on {resolve('world/scenario', ns)} and {resolve('world/states', ns)}",
                file=sys.stderr,
                flush=True,
            ),
            namespace=ns,
        )
    except RuntimeError as err:
        print(f"platoon analyze: {err}", file=sys.stderr)
        return EXIT_FAILED
    if args.json:
        print(dumps([m], indent=1))
    else:
        from platoon_ros import analysis

        print(analysis.comparison_table([m], ["live"]))
        if not m["complete"]:
            print(f"note: the run was incomplete; its metrics cover the {m['states']} states received")
    return 0
