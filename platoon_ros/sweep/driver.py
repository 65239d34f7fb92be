"""``sweep(...)``: a sweep file run on Dask, batches as tasks, stored as they complete, then one
``results.parquet``. Without a scheduler a local ``dask.distributed`` cluster (one single-threaded
worker process per core, or ``workers``) is started and closed again.
"""

from __future__ import annotations

import logging
import os
import re
import signal
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

from platoon_ros import scenario
from platoon_ros.errors import InputError, PlatoonError
from platoon_ros.sweep import predicate, spec, store, work
from platoon_ros.sweep.plan import Plan, make_plan, yaml_text
from platoon_ros.untrusted import show

if TYPE_CHECKING:
    from distributed import LocalCluster

MAX_BAGS = 1000  # bags --keep-bags writes at most (each is a whole run's MCAP file)
# Dask starts its workers with MALLOC_TRIM_THRESHOLD_=65536: freed memory goes back to the system at
# once, so every batch's histories are fresh pages faulted in again (measured: 10x the page faults,
# about 100 us of system time per run). The local cluster's workers keep up to this much for reuse.
WORKER_TRIM_THRESHOLD = 1 << 30
# Setting the trim threshold also fixes glibc's mmap threshold at 128 KiB: every larger numpy
# temporary (a metrics block's 1 MB) was a fresh mmap, faulted in and unmapped again (measured in
# one process: 480 -> 340 us CPU a run). Blocks up to glibc's maximum, 32 MiB, come from the heap.
WORKER_MMAP_THRESHOLD = 1 << 25
# Dask's own periodic work, for the local cluster only (a --scheduler cluster keeps its settings):
# the worker's statistical profiler (a thread sampling every 10 ms), the event-loop health tick
# (every 20 ms in each server), the system and memory monitors. An idle cluster of 2 workers
# (client, scheduler, nannies, workers), measured: 0.09-0.13 -> 0.02 CPU s per second of wall.
LOCAL_CLUSTER_CONFIG: dict[str, object] = {
    "distributed.worker.profile.enabled": False,
    "distributed.worker.profile.interval": "1s",
    "distributed.worker.profile.cycle": "10s",
    "distributed.admin.tick.interval": "500ms",
    "distributed.admin.system-monitor.interval": "2s",
    "distributed.admin.system-monitor.disk": False,
    "distributed.admin.system-monitor.gil.enabled": False,
    "distributed.worker.memory.monitor-interval": "1s",
}
# a Dask task holds batches worth about this much CPU (a run's cost estimated from its vehicle-
# steps), and each worker gets at least TASKS_PER_WORKER tasks, so the last ones end together
TASK_SECONDS = 1.0
TASKS_PER_WORKER = 8
SECONDS_PER_VEHICLE_STEP = 5e-8  # engine and metrics, measured: ~0.35 ms a run of 12 x 600 steps
_ADDRESS = re.compile(r"^(tcp|tls|inproc|ws|wss)://[A-Za-z0-9_.\-\[\]:]{1,200}$")


@dataclass(frozen=True)
class SweepOutcome:
    table: Path  # DIR/results.parquet
    runs: int
    batches: int
    computed: int  # batches computed by this call
    resumed: int  # batches found stored and skipped
    bags: list  # bag directories written
    wall_time_s: float


def sweep(
    sweep_file: str | os.PathLike | spec.SweepSpec,
    out: str | os.PathLike,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    keep_bags: str | bool | None = None,
    force: bool = False,
    progress: TextIO | None = None,
) -> SweepOutcome:
    """Run a sweep into ``out``. ``keep_bags``: True (every run) or a predicate (``predicate.py``);
    ``progress``: a stream for the progress bar (None: no bar)."""
    t0 = time.perf_counter()
    sp = sweep_file if isinstance(sweep_file, spec.SweepSpec) else spec.load(Path(sweep_file))
    if workers is not None and not 1 <= workers <= 512:
        raise spec.SweepError(f"--workers {workers}: must be in 1..512")
    if scheduler is not None and not _ADDRESS.match(scheduler):
        raise spec.SweepError(f"--scheduler {show(scheduler)}: must be an address such as tcp://HOST:PORT")
    if scheduler is not None and workers is not None:
        raise spec.SweepError("--workers sizes the local cluster: give it or --scheduler, not both")
    base = _resolve(sp, [])
    plan = make_plan(sp, int(base.network.seed))
    for run in sorted({0, plan.runs - 1}):  # the corners of the plan, checked before anything runs
        _resolve(sp, plan.overrides(run), run)
    keep = _keep(keep_bags, plan)
    root, stored = store.prepare(out, plan, force)
    pending = [i for i in range(len(plan.batches)) if i not in stored]
    bar = _Bar(progress, plan.runs, sum(len(plan.batches[i]) for i in stored), sp.name)
    if pending:
        run_seconds = base.vehicles.count * base.steps * SECONDS_PER_VEHICLE_STEP
        _execute(plan, pending, root, workers, scheduler, bar, run_seconds)
    bar.close()
    table = store.write_results(root, plan)
    bags = _write_bags(root, plan, table, keep, progress) if keep is not None else []
    from platoon_ros import outdir

    outdir.write_manifest(root, store.COMMAND)
    return SweepOutcome(table, plan.runs, len(plan.batches), len(pending), len(stored), bags, time.perf_counter() - t0)


def _resolve(sp: spec.SweepSpec, items: list[str], run: int | None = None) -> scenario.Scenario:
    fixed = [f"{k}={yaml_text(v)}" for k, v in sp.fixed]
    try:
        return scenario.resolve(sp.scenario, items if run is not None else fixed)
    except InputError as err:
        what = f"run {run} ({' '.join(items)})" if run is not None else "base scenario"
        raise spec.SweepError(f"{sp.source}: {what}: {err}") from None


def _keep(keep_bags: str | bool | None, plan: Plan):
    if keep_bags is None or keep_bags is False:
        return None
    if keep_bags is True or (isinstance(keep_bags, str) and not keep_bags.strip()):
        return lambda row: True
    return predicate.parse(str(keep_bags), set(work.COMPUTED) | set(plan.columns))


def local_cluster(workers: int) -> LocalCluster:
    """The sweep's own ``LocalCluster``: single-threaded worker processes on loopback, with the
    workers' allocator settings and ``LOCAL_CLUSTER_CONFIG``."""
    import dask
    from distributed import LocalCluster

    environ = dict(dask.config.get("distributed.nanny.pre-spawn-environ", {}))
    environ["MALLOC_TRIM_THRESHOLD_"] = WORKER_TRIM_THRESHOLD
    environ["MALLOC_MMAP_THRESHOLD_"] = WORKER_MMAP_THRESHOLD
    # the nannies pass this process's configuration on to their workers
    with dask.config.set({**LOCAL_CLUSTER_CONFIG, "distributed.nanny.pre-spawn-environ": environ}):
        return LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            scheduler_port=0,
            dashboard_address="127.0.0.1:0",  # loopback, a free port (None still binds :8787)
            silence_logs=logging.CRITICAL,
        )


def task_groups(plan: Plan, pending: list[int], workers: int, run_seconds: float) -> list[list[int]]:
    """The pending batches in tasks of consecutive batches: each about ``TASK_SECONDS`` of work
    (``run_seconds`` a run), at least ``TASKS_PER_WORKER`` tasks a worker while there are batches."""
    cap = max(1, -(-len(pending) // (TASKS_PER_WORKER * max(1, workers))))
    groups: list[list[int]] = []
    seconds = 0.0
    for i in pending:
        if not groups or len(groups[-1]) >= cap or seconds >= TASK_SECONDS:
            groups.append([])
            seconds = 0.0
        groups[-1].append(i)
        seconds += len(plan.batches[i]) * run_seconds
    return groups


def _execute(
    plan: Plan, pending: list[int], root: Path, workers: int | None, scheduler: str | None, bar, run_seconds: float
) -> None:
    from distributed import Client, as_completed

    for name in ("distributed", "tornado", "asyncio"):
        logging.getLogger(name).setLevel(logging.CRITICAL)
    cluster = None
    previous = None
    if threading.current_thread() is threading.main_thread():
        # SIGTERM as Ctrl-C: the local cluster is closed (its worker processes stopped), the stored batches stay
        previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        if scheduler is None:
            cluster = local_cluster(workers or os.cpu_count() or 1)
            client = Client(cluster)
        else:
            try:
                client = Client(scheduler, timeout="10s")
            except (OSError, TimeoutError) as err:
                raise spec.SweepError(f"--scheduler {show(scheduler)}: cannot connect ({err})") from None
        with client:
            base = client.scatter(plan.spec.scenario, broadcast=True)
            fixed = [f"{k}={yaml_text(v)}" for k, v in plan.spec.fixed]
            tag = plan.fingerprint()[:12]
            size = sum(client.nthreads().values()) if cluster is None else len(cluster.workers)
            tasks = {}
            for group in task_groups(plan, pending, size, run_seconds):
                batches = [
                    (runs, [plan.point_of(r)[1] for r in runs], [plan.assignments(r) for r in runs])
                    for runs in (plan.batches[i] for i in group)
                ]
                fut = client.submit(
                    work.run_batches,
                    base,
                    fixed,
                    batches,
                    plan.spec.linear,
                    key=f"platoon-sweep-{tag}-{group[0]}",
                    pure=False,
                    retries=0,
                )
                tasks[fut] = group
            for fut in as_completed(tasks):
                group = tasks[fut]
                for i, cols in zip(group, _checked(fut, [plan.batches[i] for i in group], group)):
                    store.write_batch(root, i, cols)  # resume: each batch stored on its own
                    bar.add(len(plan.batches[i]))
    finally:
        if cluster is not None:
            cluster.close()
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _checked(fut, batches: list[list[int]], indices: list[int]) -> list[dict]:
    """A task's batches' columns from the cluster: its own errors (bad input) as they are, anything
    else as one line; the answer itself is input from the network and is checked before it is stored."""
    try:
        answer = fut.result()
    except PlatoonError:
        raise
    except Exception as err:  # a worker's crash, a lost connection, a worker without this package
        first, last = batches[0][0], batches[-1][-1]
        what = f"batch {indices[0]}" if len(indices) == 1 else f"batches {indices[0]}..{indices[-1]}"
        raise SweepFailed(f"{what} (runs {first}..{last}) failed on the cluster: {type(err).__name__}: {err}") from None
    if not isinstance(answer, list) or len(answer) != len(batches):
        raise spec.SweepError(f"batch {indices[0]}: the cluster's answer is not the task's batches (another version?)")
    for cols, runs, index in zip(answer, batches, indices):
        ok = isinstance(cols, dict) and all(
            isinstance(cols.get(c), list) and len(cols[c]) == len(runs) for c in work.COMPUTED
        )
        if not ok or cols["run"] != list(runs):
            raise spec.SweepError(f"batch {index}: the cluster's answer is not the batch's columns (another version?)")
    return answer


class SweepFailed(PlatoonError):
    """A batch failed on the cluster for a reason that is not the sweep file's: one line, exit status 1."""


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt


def _write_bags(root: Path, plan: Plan, table_path: Path, keep, progress) -> list[Path]:
    """Bags of the chosen runs, run again on the engine (bit for bit the rows' runs), as
    ``platoon run --backend inprocess`` writes them."""
    import pyarrow.parquet as pq

    from platoon_ros import outdir, runs

    rows = pq.read_table(table_path).to_pylist()
    chosen = [row["run"] for row in rows if keep(row)]
    if len(chosen) > MAX_BAGS and progress is not None:
        print(f"sweep: {len(chosen)} runs match --keep-bags; the first {MAX_BAGS} get bags", file=progress)
    out = []
    for run in chosen[:MAX_BAGS]:
        s = _resolve(plan.spec, plan.overrides(run), run)
        path = outdir.prepare_bag_dir(root / "bags" / f"run-{run:06d}", force=True)
        runs.run_scenario(s, path)
        out.append(path)
    return out


class _Bar:
    """Runs done, the rate and the ETA on one line of ``stream`` (redrawn in place on a terminal)."""

    def __init__(self, stream: TextIO | None, total: int, done: int, name: str):
        self.stream, self.total, self.done, self.name = stream, total, done, name
        self.start_done, self.t0, self.last = done, time.perf_counter(), 0.0
        self.tty = bool(stream is not None and getattr(stream, "isatty", lambda: False)())
        if stream is not None and done:
            print(f"sweep {name}: resuming, {done} of {total} runs stored", file=stream, flush=True)

    def add(self, n: int) -> None:
        self.done += n
        now = time.perf_counter()
        if now - self.last >= (0.2 if self.tty else 2.0):
            self.last = now
            self._draw(now)

    def _draw(self, now: float) -> None:
        if self.stream is None:
            return
        rate = (self.done - self.start_done) / max(now - self.t0, 1e-9)
        eta = (self.total - self.done) / rate if rate > 0 else float("inf")
        width = 30
        filled = int(width * self.done / max(self.total, 1))
        line = (
            f"sweep {self.name} [{'#' * filled}{'.' * (width - filled)}] {self.done}/{self.total} runs "
            f"{rate:.0f} runs/s ETA {_duration(eta)}"
        )
        self.stream.write(("\r" + line) if self.tty else line + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.stream is None or self.done == self.start_done:
            return
        self._draw(time.perf_counter())
        if self.tty:
            self.stream.write("\n")
        self.stream.flush()


def _duration(seconds: float) -> str:
    if seconds == float("inf"):
        return "?"
    s = int(round(seconds))
    return f"{s // 60}m{s % 60:02d}s" if s >= 60 else f"{s}s"
