#!/usr/bin/env python
"""The sweep targets of issue 15, measured side by side in one run (not a test: nothing asserts).

    .venv/bin/python bench/sweep_bench.py                  # 100 000 runs end to end + the 20 000-run pair
    .venv/bin/python bench/sweep_bench.py --runs 2000 --pair 1000 --out /tmp/sb   # quick

Every run is the paper's ring (config/ring_povm.yaml: P-OVM, N = 12, 60 s, dt 0.1), one
``model.a`` value per run (linspace 0.2..2.4), so the engine vectorises each batch over ``a``.
- ``end_to_end``: ``platoon sweep`` (the CLI, a fresh process, a local cluster of 2 workers) on
  ``--runs`` runs, wall time to the written ``results.parquet``;
- ``pair``: the same on ``--pair`` runs with 1 worker and with 2 (interleaved, ``--repeats`` each,
  medians): the scaling ratio;
- ``engine``: ``engine.simulate_batch`` alone on batches of the sweep's size, in this process, CPU
  seconds per run; the sweep's overhead is (CPU seconds of the 1-worker sweep, its process and its
  workers - the engine's CPU seconds for its runs) / the engine's (CPU, not wall: on a shared
  machine the wall clock measures the neighbours);
- ``parts``: per-run CPU costs of each piece on one batch in this process (resolution, metrics,
  the linear verdict, the batch's Parquet write).
Writes ``OUT/sweep_bench.json`` and prints a table.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

BENCH = Path(__file__).resolve().parent
REPO = BENCH.parent
sys.path.insert(0, str(BENCH))
sys.path.insert(0, str(REPO))

from machine import describe  # noqa: E402

PLATOON = Path(sys.executable).parent / "platoon"


def sweep_file(directory: Path, runs: int, linear: bool) -> Path:
    f = directory / f"ring_{runs}_{'lin' if linear else 'nolin'}.yaml"
    f.write_text(
        f"scenario: {REPO / 'config' / 'ring_povm.yaml'}\nname: bench_{runs}\n"
        f"linear: {str(linear).lower()}\nbatch_size: 256\n"
        f"axes: {{model.a: {{linspace: [0.2, 2.4, {runs}]}}}}\n"
    )
    return f


def timed_sweep(f: Path, out: Path, workers: int, cpu: list | None = None) -> float:
    """Wall seconds of ``platoon sweep``; its CPU seconds (the process and its reaped workers) go to ``cpu``."""
    env = dict(os.environ, PYTHONPATH=str(REPO))
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    res = subprocess.run(
        [str(PLATOON), "sweep", str(f), "--out", str(out), "--workers", str(workers), "--force", "--no-progress"],
        env=env,
        capture_output=True,
        text=True,
    )
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if cpu is not None:
        cpu.append(after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime)
    if res.returncode != 0:
        raise SystemExit(f"sweep failed: {res.stderr.strip()}")
    return wall


def engine_and_parts(f: Path, repeats: int) -> dict:
    """Per-run seconds of the engine and of each piece of a batch, in this process."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from platoon_ros import engine, scenario
    from platoon_ros.sweep import spec, work
    from platoon_ros.sweep.plan import make_plan, yaml_text
    from platoon_ros.sweep.store import BATCH_SCHEMA

    sp = spec.load(f)
    plan = make_plan(sp, int(scenario.resolve(sp.scenario).network.seed))
    runs = plan.batches[len(plan.batches) // 2]
    fixed = [f"{k}={yaml_text(v)}" for k, v in sp.fixed]
    assign = [plan.assignments(r) for r in runs]
    n = len(runs)
    out: dict = {"batch_runs": n}
    samples: dict[str, list[float]] = {k: [] for k in ("engine", "resolve", "metrics", "linear", "parquet")}
    for _ in range(repeats):
        t = time.process_time()
        resolved = work.resolve_runs(sp.scenario, fixed, assign)
        samples["resolve"].append((time.process_time() - t) / n)
        t = time.process_time()
        batch = engine.simulate_batch(resolved)
        samples["engine"].append((time.process_time() - t) / n)
        t = time.process_time()
        work.batch_metrics(resolved, batch)
        samples["metrics"].append((time.process_time() - t) / n)
        work._linear_cache.clear()
        t = time.process_time()
        for s in resolved[:32]:
            work.linear(s)
        samples["linear"].append((time.process_time() - t) / min(32, n))
        cols = work.run_batch(sp.scenario, fixed, runs[:1], [0], assign[:1], False)
        cols = {k: v * n for k, v in cols.items()}
        t = time.process_time()
        with tempfile.TemporaryDirectory() as d:
            pq.write_table(pa.Table.from_pydict(cols, schema=BATCH_SCHEMA), Path(d) / "b.parquet")
        samples["parquet"].append((time.process_time() - t) / n)
    out.update({k: statistics.median(v) for k, v in samples.items()})
    out["samples"] = samples
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=100_000)
    ap.add_argument("--pair", type=int, default=20_000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", type=Path, default=BENCH / "sweep_out")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    result: dict = {"machine": describe(), "runs": args.runs, "pair_runs": args.pair}
    pair_file = sweep_file(args.out, args.pair, linear=False)
    parts = engine_and_parts(pair_file, args.repeats)
    result["parts_s_per_run"] = parts
    walls: dict[int, list[float]] = {1: [], 2: []}
    cpus: dict[int, list[float]] = {1: [], 2: []}
    for _ in range(args.repeats):
        for w in (1, 2):
            walls[w].append(timed_sweep(pair_file, args.out / f"pair_w{w}", w, cpus[w]))
    w1, w2 = statistics.median(walls[1]), statistics.median(walls[2])
    c1 = statistics.median(cpus[1])
    engine_s = parts["engine"] * args.pair  # the engine's CPU seconds for these runs
    result["pair"] = {
        "wall_1_worker_s": w1,
        "wall_2_workers_s": w2,
        "speedup": w1 / w2,
        "samples": walls,
        "cpu_1_worker_s": c1,
        "cpu_samples": cpus,
        "engine_cpu_s": engine_s,
        "overhead_cpu_vs_engine": (c1 - engine_s) / engine_s,
    }
    big = sweep_file(args.out, args.runs, linear=False)
    big_cpu: list[float] = []
    result["end_to_end_s"] = timed_sweep(big, args.out / "end_to_end", 2, big_cpu)
    result["end_to_end_cpu_s"] = big_cpu[0]
    lin = sweep_file(args.out, args.pair // 10, linear=True)
    result["with_linear"] = {"runs": args.pair // 10, "wall_2_workers_s": timed_sweep(lin, args.out / "lin", 2)}
    (args.out / "sweep_bench.json").write_text(json.dumps(result, indent=1) + "\n")
    p = parts
    print(
        f"machine: {result['machine']['cpu']}, {result['machine']['cores']} cores, "
        f"load at start {result['machine']['load_average_at_start']}"
    )
    print(
        f"engine alone: {p['engine'] * 1e6:.0f} us/run (batch of {p['batch_runs']}); resolve "
        f"{p['resolve'] * 1e6:.0f}, metrics {p['metrics'] * 1e6:.0f}, linear {p['linear'] * 1e6:.0f}, "
        f"parquet {p['parquet'] * 1e6:.1f} us/run"
    )
    print(
        f"{args.pair} runs: 1 worker {w1:.1f} s, 2 workers {w2:.1f} s wall, speedup {w1 / w2:.2f}x; the 1-worker "
        f"sweep's CPU {c1:.1f} s against the engine's {engine_s:.1f} s: "
        f"overhead {100 * (c1 - engine_s) / engine_s:.0f} %"
    )
    print(f"{args.runs} runs end to end, 2 workers: {result['end_to_end_s']:.1f} s wall, {big_cpu[0]:.1f} s CPU")
    print(
        f"{args.pair // 10} runs with the linear verdict, 2 workers: {result['with_linear']['wall_2_workers_s']:.1f} s"
    )


if __name__ == "__main__":
    main()
