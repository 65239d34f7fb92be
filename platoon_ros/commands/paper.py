"""``platoon paper --out DIR``: every experiment of the paper, its figures, Table 1 and the claims checked."""

from __future__ import annotations

from platoon_ros.commands.reproduction import add_output_args, output_tree, require_backend


def add_parser(sub) -> None:
    p = sub.add_parser(
        "paper",
        help="reproduce the paper: run all 32 experiments, draw every figure, check claims",
        description="Run every scenario of config/paper, record each to a bag under DIR/bags, "
        "analyse the bags, write every figure of the paper under DIR/figures, Table 1 "
        "(DIR/table1.csv) and DIR/report.md, which sets each figure beside the paper's "
        "claim. Exit status 1 if a claim does not hold.",
    )
    add_output_args(p, "paper")
    p.set_defaults(func=main)


def main(args) -> int:
    from platoon_ros import paper
    from platoon_ros.cli import EXIT_FAILED, UsageError

    require_backend(args.backend)
    with output_tree(args.out, args.force, "paper") as out:
        try:
            result = paper.reproduce(out, args.backend)
        except FileNotFoundError as err:
            raise UsageError(str(err)) from None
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
