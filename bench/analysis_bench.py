"""The analysis time of a 1-hour bag: 36 000 steps x 12 vehicles, written with ``bag.write_run``.

What is timed is what ``platoon analyze BAG`` does for one bag (``commands.analyze.analyze_bag``:
``bag.read_run`` then ``analysis.series`` and ``analysis.analyze``), in process, split into
reading and metrics; plus the whole ``platoon analyze BAG --json`` command as a user runs it
(interpreter start-up and imports included).
"""

from __future__ import annotations

import subprocess
import tempfile
import time
from pathlib import Path


def make_bag(directory: Path, steps: int) -> Path:
    from platoon_ros.bag import write_run
    from platoon_ros.engine import simulate
    from platoon_ros.scenario import load_scenario

    paper = Path(__file__).resolve().parent.parent / "config" / "paper"
    s = load_scenario(paper / "sim1_1_povm_a0p8.yaml", [f"simulation.duration={steps * 0.1:.1f}"])
    return write_run(simulate(s), directory / "hour")


def time_analysis(steps: int, repeats: int, cli: bool = True) -> dict:
    from platoon_ros import analysis
    from platoon_ros.bag import read_run
    from platoon_ros.commands.analyze import analyze_bag

    with tempfile.TemporaryDirectory(prefix="platoon_bench_bag-") as tmp:
        bag = make_bag(Path(tmp), steps)
        size = sum(f.stat().st_size for f in bag.iterdir())
        read_s, metrics_s, total_s, cli_s, cpu_s = [], [], [], [], []
        analyze_bag(str(bag), analysis.DEFAULT_TRANSIENT, analysis.DEFAULT_EPSILON)  # warm-up
        for _ in range(repeats):
            t = time.perf_counter()
            run = read_run(bag)
            t1 = time.perf_counter()
            s = analysis.series(run.scenario, run.time, run.position, run.velocity, run.acceleration)
            m = analysis.analyze(s, analysis.DEFAULT_TRANSIENT, analysis.DEFAULT_EPSILON)
            t2 = time.perf_counter()
            read_s.append(t1 - t)
            metrics_s.append(t2 - t1)
            t, c = time.perf_counter(), time.process_time()
            analyze_bag(str(bag), analysis.DEFAULT_TRANSIENT, analysis.DEFAULT_EPSILON)
            total_s.append(time.perf_counter() - t)
            cpu_s.append(time.process_time() - c)
            if cli:
                import sys

                platoon = Path(sys.executable).parent / "platoon"
                t = time.perf_counter()
                done = subprocess.run([str(platoon), "analyze", str(bag), "--json"], capture_output=True, text=True)
                cli_s.append(time.perf_counter() - t)
                if done.returncode != 0:
                    raise RuntimeError(f"platoon analyze failed: {done.stderr.strip()[-200:]}")
        return {
            "states": int(run.position.shape[0]),
            "vehicles": int(run.position.shape[1]),
            "bag_bytes": size,
            "read_s": read_s,
            "metrics_s": metrics_s,
            "total_s": total_s,
            "cli_s": cli_s,
            "cpu_s": cpu_s,
            "metric_keys": sorted(m),
        }
