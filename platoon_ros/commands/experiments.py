"""``platoon experiments --out DIR``: the ring-road wave, the penetration rate and Table 1 extended,
with a report of where each agrees and disagrees with its source."""

from __future__ import annotations

from platoon_ros.commands.reproduction import add_output_args, output_tree, require_backend

EXPERIMENT_NAMES = (
    "ring_wave",
    "penetration",
    "table1x",
    "stability",
)  # platoon_ros.experiments.EXPERIMENTS, without importing it


def add_parser(sub) -> None:
    p = sub.add_parser(
        "experiments",
        help="run the experiments beyond the paper (ring wave, penetration rate, Table 1 extended, "
        "platoon stability against simulation) with a report",
        description="Run the scenarios of config/experiments, record each to a bag under DIR/bags, analyse "
        "the bags, and write DIR/report.md, DIR/results.json and the figures under DIR/figures. "
        "Exit status 1 if a check of the report does not hold.",
    )
    p.add_argument(
        "--only",
        action="append",
        choices=EXPERIMENT_NAMES,
        metavar="NAME",
        help=f"run only this experiment (repeatable; one of {', '.join(EXPERIMENT_NAMES)})",
    )
    p.add_argument("--quick", action="store_true", help="shorter runs and fewer cases (a smoke run)")
    add_output_args(p, "experiments")
    p.set_defaults(func=main)


def main(args) -> int:
    from platoon_ros import experiments
    from platoon_ros.cli import EXIT_FAILED

    require_backend(args.backend)
    with output_tree(args.out, args.force, "experiments") as out:
        outcomes = experiments.reproduce(out, args.only, args.backend, args.quick)
    print()
    for o in outcomes:
        for c in o.checks:
            print(f"  {'HOLDS' if c.holds else 'FAILS'} [{o.name}] {c.text}")
    print(f"report: {out / 'report.md'}")
    print(f"numbers: {out / 'results.json'}")
    return 0 if all(o.all_hold for o in outcomes) else EXIT_FAILED
