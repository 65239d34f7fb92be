"""``platoon paper --out DIR``: every experiment of the paper, its figures, Table 1 and the claims checked."""

from __future__ import annotations


def add_parser(sub) -> None:
    p = sub.add_parser(
        "paper",
        help="reproduce the paper: run all 32 experiments, draw every figure, check claims",
        description="Run every scenario of config/paper, record each to a bag under DIR/bags, "
        "analyse the bags, write every figure of the paper under DIR/figures, Table 1 "
        "(DIR/table1.csv) and DIR/report.md, which sets each figure beside the paper's "
        "claim. Exit status 1 if a claim does not hold.",
    )
    p.add_argument(
        "--out",
        required=True,
        metavar="DIR",
        help="output directory (must be empty or absent); every file written is listed in DIR/.platoon-manifest.json",
    )
    p.add_argument(
        "--backend",
        choices=("inprocess", "ros"),
        default="inprocess",
        help="engine to run the experiments on (default: %(default)s)",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="replace an earlier paper run in DIR: remove exactly the files its manifest lists "
        "(anything else in DIR: refused, nothing removed)",
    )
    p.set_defaults(func=main)


def main(args) -> int:
    from platoon_ros.cli import EXIT_FAILED, UsageError

    if args.backend == "ros":
        try:
            from platoon_ros.ros import launcher  # noqa: F401
        except ImportError:
            raise UsageError("--backend ros: the ROS 2 runtime (platoon_ros.ros.launcher) is not available") from None
    from platoon_ros import outdir, paper

    out = outdir.prepare_tree(args.out, args.force, "paper")
    try:
        result = paper.reproduce(out, args.backend)
    except FileNotFoundError as err:
        raise UsageError(str(err)) from None
    finally:  # interrupted too: what was written so far stays replaceable by --force
        outdir.write_manifest(out, "paper")
    print()
    for c in result.claims:
        mark = "HOLDS" if c.holds else "FAILS"
        print(f"  {mark:5s} {'' if c.gating else '(not gating) '}{c.text}")
    print(
        "Table 1 (P-OVM average oscillation, ours / paper): "
        + ", ".join(f"a={r['a']:g} p={r['period_s']}: {r['ratio']:.2f}" for r in result.table1)
    )
    if result.missing:
        print(f"figures not produced: {', '.join(result.missing)}")
    print(f"report: {out / 'report.md'}")
    print(f"figures: {out / 'figures'}")
    return 0 if result.all_hold else EXIT_FAILED
