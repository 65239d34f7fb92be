"""``platoon demo``: the paper's headline comparison, OVM against P-OVM on the ring at one a."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def add_parser(sub) -> None:
    p = sub.add_parser(
        "demo",
        help="the headline comparison: ring road, N = 12, OVM vs P-OVM at the same a",
        description="Run the ring road (N = 12, L = 264 m) under OVM and P-OVM at the same "
        "sensitivity a, record both, and say whether the perturbation grew or decayed.",
    )
    p.add_argument(
        "--out",
        default="runs/demo",
        metavar="DIR",
        help="parent directory of the two bags and the plots (default: %(default)s); an earlier demo "
        "there is replaced: exactly the files its DIR/.platoon-manifest.json lists",
    )
    p.add_argument("-a", "--sensitivity", type=float, default=0.8, help="sensitivity a (default: %(default)s)")
    p.add_argument(
        "--backend", choices=("inprocess", "ros"), default="ros", help="engine to run on (default: %(default)s)"
    )
    p.add_argument(
        "--domain-id",
        type=int,
        default=None,
        metavar="ID",
        help="--backend ros: ROS_DOMAIN_ID of both runs, 0..101 (default: an exported ROS_DOMAIN_ID, else a free one)",
    )
    p.set_defaults(func=main)


def perturbation_trend(position: np.ndarray, ring_length: float, dt: float, window: float = 5.0) -> tuple[float, float]:
    """Headway standard deviation over the first and the last ``window`` seconds."""
    from platoon_ros.model.platoon import headways

    h = headways(position, ring_length)
    w = max(1, int(round(window / dt)))
    return float(h[:w].std()), float(h[-w:].std())


def main(args) -> int:
    from platoon_ros import outdir
    from platoon_ros.cli import UsageError

    config = Path(__file__).resolve().parents[2] / "config" / "ring_povm.yaml"
    if not config.is_file():
        from ament_index_python.packages import get_package_share_directory

        config = Path(get_package_share_directory("platoon_ros")) / "config" / "ring_povm.yaml"
    if not args.sensitivity > 0:
        raise UsageError(f"--sensitivity {args.sensitivity!r}: must be > 0")
    if args.backend == "ros":
        from platoon_ros.ros import launcher

        launcher.validate(  # --domain-id or an exported ROS_DOMAIN_ID: checked before the tree is touched
            vehicles_per_process=1, domain_id=args.domain_id, time_mode=None, step_timeout=5.0, start_hold=0.0
        )
    elif args.domain_id is not None:
        raise UsageError("--domain-id: only with --backend ros")
    root = outdir.prepare_tree(args.out, True, "demo")
    try:
        return _demo(args, config, root)
    finally:  # interrupted too: what was written so far stays replaceable
        outdir.write_manifest(root, "demo")


def _demo(args, config: Path, root: Path) -> int:
    from platoon_ros import analysis, bag
    from platoon_ros.commands.options import prepare_out
    from platoon_ros.commands.run import run_inprocess
    from platoon_ros.plots import runs
    from platoon_ros.runs import run_scenario
    from platoon_ros.scenario import load_scenario

    rows, results, series = [], [], []
    for model in ("ovm", "povm"):
        s = load_scenario(config, [f"model.type={model}", f"model.a={args.sensitivity}", f"name=ring_{model}"])
        out = prepare_out(str(root / model), force=False)  # the tree was emptied above
        if args.backend == "ros":
            code = run_scenario(s, out, "ros", progress=False, domain_id=args.domain_id).exit_status
            if code:
                return code
        else:
            run_inprocess(s, out, None)
        run = bag.read_run(out)
        assert s.road.length is not None  # the demo's road is config/ring_povm.yaml's ring
        first, last = perturbation_trend(run.position, s.road.length, s.simulation.dt)
        rows.append((model, first, last, out))
        series.append(analysis.series(run.scenario, run.time, run.position, run.velocity, run.acceleration))
        results.append({"bag": str(out), **analysis.analyze(series[-1])})
    print()
    print(f"Ring road, N = 12, a = {args.sensitivity}: headway standard deviation, first 5 s -> last 5 s")
    for model, first, last, out in rows:
        verdict = "GREW" if last > first else "DECAYED"
        print(f"  {model.upper():5s} {first:8.3f} m -> {last:8.3f} m   perturbation {verdict}   bag: {out}")
    print()
    print("Analysis (platoon analyze; README 'Analysis metrics'):")
    print(analysis.comparison_table(results, [m.upper() for m, *_ in rows]))
    plot_dir = root / "plots"
    paths = runs.headway_surfaces(
        [(one, f"{one.model.upper()}, a = {one.a:g}") for one in series],
        plot_dir / "headway_surfaces",
        "Headway profile: OVM vs P-OVM",
    )
    paths += runs.velocity_profiles(
        [(one, f"{one.model.upper()}, a = {one.a:g}") for one in series],
        6,
        plot_dir / "velocity_v6",
        "Velocity of vehicle 6",
    )
    for one in series:
        paths += runs.space_time(one, plot_dir / f"space_time_{one.model}", f"Space-time diagram: {one.model.upper()}")
    print()
    print(f"Plots ({len(paths)} files) in {plot_dir}:")
    for p in paths:
        if p.suffix == ".png":
            print(f"  {p}")
    return 0
