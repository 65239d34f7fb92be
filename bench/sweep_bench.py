#!/usr/bin/env python
"""The sweep targets of issue 15, measured side by side in one run (not a test: nothing asserts).

    .venv/bin/python bench/sweep_bench.py                          # 100 000 runs + the 20 000-run pair
    .venv/bin/python bench/sweep_bench.py --runs 2000 --pair 1000 --out /tmp/sb   # quick, RESULTS.md untouched

Every run is the paper's ring (config/ring_povm.yaml: P-OVM, N = 12, 60 s, dt 0.1), one ``model.a``
per run (linspace 0.2..2.4), ``batch_size`` runs per batch (default 256; a Dask task holds several), ``linear: false``.
- ``in_process``: one batch as a worker computes it, in this process (with the workers' allocator
  settings), CPU per run: the engine
  alone (``engine.simulate_batch``) and the whole batch (``work.run_batch``: resolution, engine,
  metrics, hashes, columns), and each piece; the task's overhead is (task - engine) / engine;
- ``startup``: a sweep of one batch (``platoon sweep``, a fresh process, a local cluster), 1 and 2
  workers: the fixed cost of a sweep; and a bare local cluster, processes against threads;
- ``pair``: ``--pair`` runs with 1 worker and with 2, interleaved, ``--repeats`` each (medians):
  the scaling ratio, and the marginal CPU per run of the sweep (CPU of the 1-worker pair minus
  that of the 1-worker one-batch sweep, over the runs between them): its overhead over the engine;
- ``end_to_end``: ``--runs`` runs, 2 workers, wall time to the written ``results.parquet``.
CPU seconds are those of the sweep's process and its reaped workers (RUSAGE_CHILDREN). Writes
``OUT/sweep_bench.json``; with the default ``--out``, also ``bench/sweep_results.json`` and the
"Sweeps" section of ``bench/RESULTS.md`` (``bench/run.py`` keeps that section when it rewrites the file).
"""

from __future__ import annotations

import argparse
import json
import logging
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
RESULTS_JSON = BENCH / "sweep_results.json"
BEGIN, END = "<!-- sweep_bench: begin -->", "<!-- sweep_bench: end -->"


def sweep_file(directory: Path, runs: int, batch: int) -> Path:
    f = directory / f"ring_{runs}.yaml"
    f.write_text(
        f"scenario: {REPO / 'config' / 'ring_povm.yaml'}\nname: bench_{runs}\nlinear: false\nbatch_size: {batch}\n"
        f"axes: {{model.a: {{linspace: [0.2, 2.4, {runs}]}}}}\n"
    )
    return f


def timed_sweep(f: Path, out: Path, workers: int) -> tuple[float, float]:
    """(wall seconds, CPU seconds) of ``platoon sweep``: the process and its reaped workers."""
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
    if res.returncode != 0:
        raise SystemExit(f"sweep failed: {res.stderr.strip()}")
    return wall, after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def as_a_worker() -> None:
    """The local cluster's workers' glibc allocator settings (``driver.WORKER_*``), in this process,
    so that ``in_process`` measures what a worker computes (their absence cost ~140 us a run)."""
    import ctypes

    from platoon_ros.sweep import driver

    libc = ctypes.CDLL(None)
    libc.mallopt(-1, driver.WORKER_TRIM_THRESHOLD)  # M_TRIM_THRESHOLD
    libc.mallopt(-3, driver.WORKER_MMAP_THRESHOLD)  # M_MMAP_THRESHOLD


def in_process(f: Path, repeats: int) -> dict:
    """CPU seconds per run of one batch's pieces, in this process (medians of ``repeats``), with a
    worker's allocator settings."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from platoon_ros import engine, scenario
    from platoon_ros.sweep import spec, work
    from platoon_ros.sweep.plan import make_plan, yaml_text
    from platoon_ros.sweep.store import BATCH_SCHEMA

    as_a_worker()
    sp = spec.load(f)
    plan = make_plan(sp, int(scenario.resolve(sp.scenario).network.seed))
    runs = plan.batches[len(plan.batches) // 2]
    fixed = [f"{k}={yaml_text(v)}" for k, v in sp.fixed]
    assign = [plan.assignments(r) for r in runs]
    repeats_of = [plan.point_of(r)[1] for r in runs]
    n = len(runs)
    keys = ("task", "engine", "resolve", "metrics", "hash", "parquet")
    samples: dict[str, list[float]] = {k: [] for k in keys}
    work.run_batch(sp.scenario, fixed, runs, repeats_of, assign, False)  # warm
    for _ in range(repeats):
        t = _cpu()
        cols = work.run_batch(sp.scenario, fixed, runs, repeats_of, assign, False)
        samples["task"].append((_cpu() - t) / n)
        t = _cpu()
        resolved, derived = work._resolve_runs(sp.scenario, fixed, assign)
        samples["resolve"].append((_cpu() - t) / n)
        t = _cpu()
        batch = engine.simulate_batch(resolved)
        samples["engine"].append((_cpu() - t) / n)
        t = _cpu()
        work.batch_metrics(resolved, batch)
        samples["metrics"].append((_cpu() - t) / n)
        del batch
        t = _cpu()
        work._hashes(resolved, derived)
        samples["hash"].append((_cpu() - t) / n)
        t = _cpu()
        with tempfile.TemporaryDirectory() as d:
            pq.write_table(pa.Table.from_pydict(cols, schema=BATCH_SCHEMA), Path(d) / "b.parquet")
        samples["parquet"].append((_cpu() - t) / n)
    out: dict = {"batch_runs": n, "samples": samples}
    out.update({k: statistics.median(v) for k, v in samples.items()})
    out["overhead_vs_engine"] = (out["task"] - out["engine"]) / out["engine"]
    return out


def bare_cluster(processes: bool) -> dict:
    """Wall and CPU seconds of a local cluster of 2 workers: start, a first task on each worker
    (which imports ``sweep.work``), close."""
    from distributed import Client, LocalCluster

    def probe() -> int:
        import platoon_ros.sweep.work  # noqa: F401

        return os.getpid()

    self0, kids0 = _cpu(), resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    if processes:  # the sweep's own cluster (its configuration and the workers' allocator settings)
        from platoon_ros.sweep import driver

        cluster = driver.local_cluster(2)
    else:
        cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=False, silence_logs=logging.CRITICAL)
    client = Client(cluster)
    t1 = time.perf_counter()
    client.gather([client.submit(probe, pure=False) for _ in range(4)])
    t2 = time.perf_counter()
    client.close()
    cluster.close()
    t3 = time.perf_counter()
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = _cpu() - self0 + kids.ru_utime + kids.ru_stime - kids0.ru_utime - kids0.ru_stime
    return {"start_s": t1 - t0, "first_tasks_s": t2 - t1, "close_s": t3 - t2, "wall_s": t3 - t0, "cpu_s": cpu}


def measure(args: argparse.Namespace) -> dict:
    out = args.out
    loads: dict[str, float] = {}
    result: dict = {"machine": describe(), "runs": args.runs, "pair_runs": args.pair, "batch_size": args.batch}
    result["date"] = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    pair_file = sweep_file(out, args.pair, args.batch)
    loads["in_process"] = os.getloadavg()[0]
    result["in_process"] = in_process(pair_file, args.repeats)
    loads["bare_cluster"] = os.getloadavg()[0]
    result["bare_cluster"] = {"processes": bare_cluster(True), "threads": bare_cluster(False)}
    small = sweep_file(out, args.batch, args.batch)  # one batch
    loads["startup"] = os.getloadavg()[0]
    result["startup"] = {w: dict(zip(("wall_s", "cpu_s"), timed_sweep(small, out / f"one_w{w}", w))) for w in (1, 2)}
    loads["pair"] = os.getloadavg()[0]
    walls: dict[int, list[float]] = {1: [], 2: []}
    cpus: dict[int, list[float]] = {1: [], 2: []}
    for _ in range(args.repeats):
        for w in (1, 2):
            wall, cpu = timed_sweep(pair_file, out / f"pair_w{w}", w)
            walls[w].append(wall)
            cpus[w].append(cpu)
    w1, w2 = statistics.median(walls[1]), statistics.median(walls[2])
    c1 = statistics.median(cpus[1])
    engine = result["in_process"]["engine"]
    marginal = (c1 - result["startup"][1]["cpu_s"]) / (args.pair - args.batch)
    result["pair"] = {
        "wall_1_worker_s": w1,
        "wall_2_workers_s": w2,
        "speedup": w1 / w2,
        "cpu_1_worker_s": c1,
        "cpu_2_workers_s": statistics.median(cpus[2]),
        "wall_samples": walls,
        "cpu_samples": cpus,
        "marginal_cpu_per_run_s": marginal,
        "overhead_vs_engine": (marginal - engine) / engine,
    }
    loads["end_to_end"] = os.getloadavg()[0]
    big = sweep_file(out, args.runs, args.batch)
    wall, cpu = timed_sweep(big, out / "end_to_end", 2)
    result["end_to_end"] = {"wall_s": wall, "cpu_s": cpu, "runs_per_s": args.runs / wall}
    loads["end"] = os.getloadavg()[0]
    result["load_1min"] = loads
    return result


def markdown(r: dict) -> list[str]:
    """The "Sweeps" section of RESULTS.md from a ``sweep_results.json``."""
    m, p, e, ip = r["machine"], r["pair"], r["end_to_end"], r["in_process"]
    us = lambda s: f"{s * 1e6:.0f} us"  # noqa: E731
    met = lambda ok: "**met**" if ok else "**missed**"  # noqa: E731
    lines = [
        "## Sweeps (issue 15, `bench/sweep_bench.py`)",
        "",
        f"Run {r['date']} on {m['cpu']}, {m['cores']} cores, {m['memory_gib']} GiB; 1-minute load average "
        + ", ".join(f"{k} {v:.1f}" for k, v in r["load_1min"].items())
        + " (a shared machine). Every run: the paper's ring (P-OVM, N = 12, 60 s, dt 0.1), one `model.a` per run, "
        f"{r['batch_size']} runs per batch, no linear verdict. CPU = the sweep's process and its workers.",
        "",
        "| target | measured | limit | |",
        "|---|---|---|---|",
        f"| {r['runs']} runs end to end, 2 local workers | {e['wall_s']:.1f} s wall ({e['cpu_s']:.1f} s CPU) "
        f"| 60 s | {met(e['wall_s'] <= 60)} |",
        f"| 2 workers / 1 worker, {r['pair_runs']} runs (wall) | {p['speedup']:.2f}x ({p['wall_1_worker_s']:.1f} s / "
        f"{p['wall_2_workers_s']:.1f} s; CPU {p['cpu_1_worker_s']:.1f} s / {p['cpu_2_workers_s']:.1f} s) | >= 1.7x "
        f"| {met(p['speedup'] >= 1.7)} |",
        f"| sweep overhead per run over the engine, end to end (marginal CPU {us(p['marginal_cpu_per_run_s'])} "
        f"against the engine's {us(ip['engine'])}) | {100 * p['overhead_vs_engine']:.0f} % | 20 % "
        f"| {met(p['overhead_vs_engine'] <= 0.2)} |",
        f"| the same inside one batch (what a worker computes: {us(ip['task'])} against {us(ip['engine'])}) "
        f"| {100 * ip['overhead_vs_engine']:.0f} % | 20 % | {met(ip['overhead_vs_engine'] <= 0.2)} |",
        "",
        f"One batch of {ip['batch_runs']} runs, CPU per run: engine {us(ip['engine'])}, resolution "
        f"{us(ip['resolve'])}, metrics {us(ip['metrics'])}, scenario hashes {ip['hash'] * 1e6:.1f} us, "
        f"Parquet {ip['parquet'] * 1e6:.1f} us; the whole batch {us(ip['task'])}.",
        "",
        "| fixed cost | wall | CPU |",
        "|---|---|---|",
    ]
    for w, cost in r["startup"].items():
        lines.append(f"| a sweep of one batch, {w} worker(s) | {cost['wall_s']:.1f} s | {cost['cpu_s']:.1f} s |")
    for kind, cost in r["bare_cluster"].items():
        lines.append(
            f"| a bare local cluster of 2 workers ({kind}): start {cost['start_s']:.1f} s, first task "
            f"{cost['first_tasks_s']:.1f} s, close {cost['close_s']:.1f} s | {cost['wall_s']:.1f} s "
            f"| {cost['cpu_s']:.1f} s |"
        )
    return lines


def write_results_md(r: dict, path: Path) -> None:
    """Replace (or add, before the findings) the marked Sweeps section of RESULTS.md."""
    text = path.read_text() if path.exists() else "# platoon_ros benchmark results\n"
    section = "\n".join([BEGIN, *markdown(r), END])
    if BEGIN in text and END in text:
        head, rest = text.split(BEGIN, 1)
        text = head + section + rest.split(END, 1)[1]
    elif "## Findings" in text:
        head, rest = text.split("## Findings", 1)
        text = head + section + "\n\n## Findings" + rest
    else:
        text = text.rstrip("\n") + "\n\n" + section + "\n"
    path.write_text(text)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=100_000)
    ap.add_argument("--pair", type=int, default=20_000)
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", type=Path, default=None, help="scratch directory (default: a temporary one)")
    args = ap.parse_args()
    default_out = args.out is None
    with tempfile.TemporaryDirectory() as scratch:
        args.out = Path(scratch) if default_out else args.out
        args.out.mkdir(parents=True, exist_ok=True)
        result = measure(args)
        (args.out / "sweep_bench.json").write_text(json.dumps(result, indent=1) + "\n")
    if default_out:
        RESULTS_JSON.write_text(json.dumps(result, indent=1) + "\n")
        write_results_md(result, BENCH / "RESULTS.md")
    print("\n".join(markdown(result)))


if __name__ == "__main__":
    main()
