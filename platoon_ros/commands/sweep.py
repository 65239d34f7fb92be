"""``platoon sweep SWEEP.yaml --out DIR`` and ``platoon sweep plot DIR``: parameter sweeps and Monte
Carlo on Dask, one Parquet table of metrics (docs/guide/sweeps.md)."""

from __future__ import annotations

import argparse
import sys


def add_parser(sub) -> None:
    p = sub.add_parser(
        "sweep",
        help="parameter sweeps and Monte Carlo on Dask, results in DIR/results.parquet; 'sweep plot DIR' maps them",
        description="Run every point of SWEEP.yaml (axes x repeats) on a Dask cluster (a local one by default) "
        "into DIR/results.parquet, one row per run; an interrupted sweep resumes. 'platoon sweep plot DIR' draws "
        "a metric over two axes. Format and columns: docs/guide/sweeps.md.",
    )
    p.add_argument("target", nargs="+", metavar="SWEEP.yaml | plot DIR", help="a sweep file, or 'plot DIR'")
    p.add_argument("--out", metavar="DIR", help="output directory (a sweep file: required)")
    p.add_argument("--workers", type=int, metavar="K", help="local cluster: K worker processes (default: one per core)")
    p.add_argument("--scheduler", metavar="ADDR", help="run on an existing Dask cluster, e.g. tcp://HOST:8786")
    p.add_argument(
        "--keep-bags",
        nargs="?",
        const="",
        default=None,
        metavar="PRED",
        help="write a rosbag2 bag under DIR/bags/ for every run, or for the runs where PRED holds "
        "(e.g. 'collisions > 0'); put it after SWEEP.yaml, or write --keep-bags=PRED",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="replace an earlier 'platoon sweep' output in DIR (only what it wrote; anything else: refused)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    g = p.add_argument_group("plot DIR")
    g.add_argument("--metric", default="growth_rate_per_s", metavar="M", help="column to map (default: %(default)s)")
    g.add_argument("--x", metavar="KEY", help="horizontal axis (default: the first axis)")
    g.add_argument("--y", metavar="KEY", help="vertical axis (default: the second axis)")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from platoon_ros.cli import UsageError

    if args.target[0] == "plot":
        if len(args.target) != 2:
            raise UsageError("sweep plot: give one DIR (a 'platoon sweep' output)")
        for flag in ("out", "workers", "scheduler", "keep_bags"):
            if getattr(args, flag) is not None:
                raise UsageError(f"sweep plot: --{flag.replace('_', '-')} is for running a sweep")
        return _plot(args)
    if len(args.target) != 1:
        raise UsageError(f"give one SWEEP.yaml (got {len(args.target)} arguments)")
    if args.out is None:
        raise UsageError("--out DIR is required")
    from platoon_ros.sweep import sweep

    done = sweep(
        args.target[0],
        args.out,
        workers=args.workers,
        scheduler=args.scheduler,
        keep_bags=args.keep_bags,
        force=args.force,
        progress=None if args.no_progress else sys.stderr,
    )
    print(
        f"results: {done.table} ({done.runs} runs; {done.computed} of {done.batches} batches computed, "
        f"{done.resumed} stored before; {done.wall_time_s:.1f} s)"
    )
    if done.bags:
        print(f"bags ({len(done.bags)}): {done.bags[0].parent}")
    return 0


def _plot(args: argparse.Namespace) -> int:
    from platoon_ros.sweep.results import plot

    for path in plot(args.target[1], args.metric, args.x, args.y):
        print(path)
    return 0
