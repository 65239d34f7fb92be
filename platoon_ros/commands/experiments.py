"""``platoon experiments --out DIR``: the ring-road wave, the penetration rate and Table 1 extended,
with a report of where each agrees and disagrees with its source."""

from __future__ import annotations

EXPERIMENT_NAMES = ("ring_wave", "penetration", "table1x")  # platoon_ros.experiments.EXPERIMENTS, without importing it


def add_parser(sub) -> None:
    p = sub.add_parser(
        "experiments",
        help="run the experiments beyond the paper (ring wave, penetration rate, Table 1 extended) with a report",
        description="Run the scenarios of config/experiments, record each to a bag under DIR/bags, analyse "
        "the bags, and write DIR/report.md, DIR/results.json and the figures under DIR/figures. "
        "Exit status 1 if a check of the report does not hold.",
    )
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (must be empty or absent)")
    p.add_argument(
        "--only",
        action="append",
        choices=EXPERIMENT_NAMES,
        metavar="NAME",
        help=f"run only this experiment (repeatable; one of {', '.join(EXPERIMENT_NAMES)})",
    )
    p.add_argument("--backend", choices=("inprocess", "ros"), default="inprocess", help="engine (default: %(default)s)")
    p.add_argument("--quick", action="store_true", help="shorter runs and fewer cases (a smoke run)")
    p.add_argument(
        "--force",
        action="store_true",
        help="replace an earlier experiments run in DIR (only the files its manifest lists are removed)",
    )
    p.set_defaults(func=main)


def main(args) -> int:
    from platoon_ros.cli import EXIT_FAILED, UsageError

    if args.backend == "ros":
        try:
            from platoon_ros.ros import launcher  # noqa: F401
        except ImportError:
            raise UsageError("--backend ros: the ROS 2 runtime (platoon_ros.ros.launcher) is not available") from None
    from platoon_ros import experiments, outdir

    out = outdir.prepare_tree(args.out, args.force, "experiments")
    try:
        outcomes = experiments.reproduce(out, args.only, args.backend, args.quick)
    finally:  # interrupted too: what was written so far stays replaceable by --force
        outdir.write_manifest(out, "experiments")
    print()
    for o in outcomes:
        for c in o.checks:
            print(f"  {'HOLDS' if c.holds else 'FAILS'} [{o.name}] {c.text}")
    print(f"report: {out / 'report.md'}")
    print(f"numbers: {out / 'results.json'}")
    return 0 if all(o.all_hold for o in outcomes) else EXIT_FAILED
