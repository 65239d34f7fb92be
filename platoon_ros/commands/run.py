"""``platoon run``: one scenario, on the in-process engine or the ROS 2 graph, recorded to a bag."""

from __future__ import annotations

import shutil
import time
from pathlib import Path

BACKENDS = ("inprocess", "ros")


def add_parser(sub) -> None:
    p = sub.add_parser("run", help="run one scenario and record it to a rosbag2 (MCAP) bag",
                       description="Run SCENARIO.yaml and record it to a rosbag2 directory with an MCAP file.")
    p.add_argument("scenario", metavar="SCENARIO.yaml", help="scenario file (see config/)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="dotted.key=value",
                   help="override a scenario key, e.g. --set model.a=1.6 (repeatable; value is YAML)")
    p.add_argument("--backend", choices=BACKENDS, default="inprocess",
                   help="inprocess: numpy reference engine; ros: one ROS 2 node per vehicle (default: %(default)s)")
    p.add_argument("--out", required=True, metavar="DIR", help="bag directory to create")
    p.add_argument("--force", action="store_true", help="replace DIR if it already holds a bag")
    p.add_argument("--compression", choices=("none", "zstd", "lz4"), default="none",
                   help="MCAP chunk compression (default: %(default)s)")
    p.set_defaults(func=main)


def prepare_out(out: str, force: bool) -> Path:
    from platoon_ros.cli import UsageError

    path = Path(out)
    if path.exists():
        if not path.is_dir():
            raise UsageError(f"--out {out!r}: exists and is not a directory")
        if any(path.iterdir()):
            if not force:
                raise UsageError(f"--out {out!r}: directory is not empty (use --force to replace it)")
            if not (path / "metadata.yaml").exists() and not list(path.glob("*.mcap")):
                raise UsageError(f"--out {out!r}: --force only replaces a bag directory, and this is not one")
            shutil.rmtree(path)
    return path


def main(args) -> int:
    from platoon_ros.cli import UsageError
    from platoon_ros.scenario import load_scenario

    scenario = load_scenario(args.scenario, args.overrides)
    out = prepare_out(args.out, args.force)
    compression = None if args.compression == "none" else args.compression
    if args.backend == "ros":
        try:
            from platoon_ros.ros import launcher
        except ImportError:
            raise UsageError("--backend ros: the ROS 2 runtime is not available yet") from None
        return launcher.run(scenario, out, compression=compression, args=args)
    return run_inprocess(scenario, out, compression)


def run_inprocess(scenario: dict, out: Path, compression: str | None) -> int:
    from platoon_ros import bag, engine
    from platoon_ros.scenario import steps_of

    t0 = time.perf_counter()
    result = engine.simulate(scenario)
    t1 = time.perf_counter()
    bag.write_run(result, out, compression)
    t2 = time.perf_counter()
    steps = steps_of(scenario)
    n = scenario["vehicles"]["count"]
    print(f"run {scenario['name']}: {scenario['model']['type']} on the {scenario['road']['type']} road, "
          f"N={n}, {steps} steps of {scenario['simulation']['dt']} s (backend inprocess)")
    print(f"  simulated in {t1 - t0:.3f} s, bag written in {t2 - t1:.3f} s; "
          f"{len(result.collisions)} collision event(s)")
    print(f"  bag: {out}")
    return 0
