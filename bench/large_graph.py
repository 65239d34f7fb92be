"""A large graph against SUMO's TraCI loop in one run (issue 17 item 3): the paper's ring at N
vehicles, SUMO + TraCI with subscriptions (``sumo_peer``) and our ``platoon run --backend ros``
in groups, alternated, medians of the repeats.

    .venv/bin/python bench/large_graph.py [--vehicles 1000] [--per-process 100] [--steps 300] [--repeats 2]

Ours: lockstep, recording (as a user runs it); ms per step from the world's stepping time (the
steps line), start-up as launch to step 0. A run that ends with any event (a timeout, a flood)
is reported as such: at this size those were the defects of wave 7 (bench/FINDINGS.md).
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

BENCH = Path(__file__).resolve().parent
REPO = BENCH.parent
STEPS_LINE = re.compile(r"(\d+)/(\d+) steps in ([\d.]+) s \(.*?; ([\d.]+) s with start-up\)")


def ours(count: int, per_process: int, steps: int, out: Path) -> dict:
    import ab_runtime

    argv = ab_runtime.ring_run_argv(REPO, count, per_process, steps, out)
    proc = subprocess.run(argv, capture_output=True, text=True, cwd=REPO, timeout=3600)
    m = STEPS_LINE.search(proc.stdout)
    if m is None:
        raise SystemExit(f"large_graph: exit {proc.returncode}: {(proc.stderr.strip().splitlines() or ['-'])[-1]}")
    done, stepping, total = int(m.group(1)), float(m.group(3)), float(m.group(4))
    events = re.search(r"(\d+) event\(s\)", proc.stdout)
    return {
        "ms_per_step": stepping / done * 1e3,
        "startup_s": total - stepping,
        "complete": done == int(m.group(2)) and proc.returncode == 0,
        "events": int(events.group(1)) if events else -1,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicles", type=int, default=1000)
    ap.add_argument("--per-process", type=int, default=100)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args()
    sys.path.insert(0, str(BENCH))
    import sumo_peer

    scenario = sumo_peer.ring_scenario(args.vehicles, args.steps)
    traci, graph = [], []
    with tempfile.TemporaryDirectory(prefix="platoon_bench_large-") as tmp:
        for r in range(args.repeats):
            traci.append(sumo_peer.run("traci_subscriptions", scenario, args.steps)["step_s"] * 1e3)
            out = Path(tmp) / f"run{r}"
            got = ours(args.vehicles, args.per_process, args.steps, out)
            shutil.rmtree(out, ignore_errors=True)  # the bag this script asked for
            graph.append(got)
            print(
                f"repeat {r}: TraCI with subscriptions {traci[-1]:.2f} ms/step; ours {got['ms_per_step']:.2f} ms/step, "
                f"start-up {got['startup_s']:.1f} s, complete {got['complete']}, {got['events']} event(s); "
                f"load {os.getloadavg()[0]:.1f}",
                flush=True,
            )
    ms = statistics.median(g["ms_per_step"] for g in graph)
    print(
        f"N = {args.vehicles} in groups of {args.per_process}: ours {ms:.2f} ms/step ({1e3 / ms:.1f} steps/s), "
        f"TraCI with subscriptions {statistics.median(traci):.2f}; ratio {ms / statistics.median(traci):.3f}"
    )


if __name__ == "__main__":
    main()
