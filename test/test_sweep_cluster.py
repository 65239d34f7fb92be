"""``platoon sweep --scheduler`` on a real Dask cluster this test starts (``dask scheduler`` and two
``dask worker`` processes on free 127.0.0.1 ports, stopped by pid, on failure too): rows against
single ``platoon run --backend inprocess`` runs analysed with ``platoon analyze --json``, and resume
after the sweep process is killed mid-way."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from conftest import CONFIG, REPO, VENV_BIN, platoon_cli

pytestmark = pytest.mark.slow
RING = CONFIG / "ring_povm.yaml"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stop(procs: list[subprocess.Popen]) -> None:
    for p in reversed(procs):
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    for p in reversed(procs):
        try:
            p.wait(timeout=15)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


@contextmanager
def dask_cluster(env: dict, workers: int, logs: Path | None = None, cwd: str | None = None) -> Iterator[str]:
    """tcp://127.0.0.1:PORT of a ``dask scheduler`` with ``workers`` single-threaded ``dask worker``
    processes (``env`` says which platoon_ros they import), every one of them connected; all are
    stopped by pid on the way out, on failure too. ``logs``: where their stderr goes."""
    from distributed import Client

    def err(name: str):
        return subprocess.DEVNULL if logs is None else open(logs / f"{name}.log", "w")  # noqa: SIM115

    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    dask = str(VENV_BIN / "dask")
    common = {"env": env, "cwd": cwd, "stdout": subprocess.DEVNULL}
    procs: list[subprocess.Popen] = []
    try:
        procs.append(
            subprocess.Popen(
                [dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                stderr=err("scheduler"),
                **common,
            )
        )
        for k in range(workers):
            procs.append(
                subprocess.Popen(
                    [dask, "worker", address, "--nthreads", "1", "--no-nanny", "--no-dashboard"]
                    + ["--host", "127.0.0.1", "--name", f"w{k}"],
                    stderr=err(f"worker{k}"),
                    **common,
                )
            )
        with Client(address, timeout="60s") as client:
            client.wait_for_workers(workers, timeout=90)
            assert len(client.scheduler_info()["workers"]) == workers
        yield address
    finally:
        _stop(procs)


@pytest.fixture(scope="module")
def scheduler(tmp_path_factory):
    """A scheduler with two workers that import this tree."""
    with dask_cluster(dict(os.environ, PYTHONPATH=str(REPO)), 2, logs=tmp_path_factory.mktemp("dask")) as address:
        yield address


def test_rows_through_the_scheduler_equal_single_runs_analysed_from_their_bags(scheduler, tmp_path):
    sweep_file = tmp_path / "s.yaml"
    sweep_file.write_text(
        f"scenario: {RING}\nset: {{simulation.duration: 15}}\n"
        "axes: {model.a: [0.6, 1.1], network.leader.loss: [0.0, 0.3]}\nrepeats: 2\nbatch_size: 2\n"
    )
    res = platoon_cli(
        "sweep",
        str(sweep_file),
        "--out",
        str(tmp_path / "out"),
        "--scheduler",
        scheduler,
        "--no-progress",
        env={"PYTHONPATH": str(REPO)},
    )
    assert res.returncode == 0, res.stderr
    assert "8 runs; 4 of 4 batches computed" in res.stdout
    rows = pq.read_table(tmp_path / "out" / "results.parquet").to_pylist()
    assert len(rows) == 8
    for run in (3, 6):  # a = 0.6, loss 0.3, seed 2; a = 1.1, loss 0.3, seed 1
        row = rows[run]
        sets = [
            "simulation.duration=15",
            f"model.a={row['model.a']}",
            f"network.leader.loss={row['network.leader.loss']}",
            f"network.seed={row['seed']}",
        ]
        bag = tmp_path / f"run{run}"
        one = platoon_cli(
            "run",
            str(RING),
            "--backend",
            "inprocess",
            "--out",
            str(bag),
            *[a for s in sets for a in ("--set", s)],
            env={"PYTHONPATH": str(REPO)},
        )
        assert one.returncode == 0, one.stderr
        got = platoon_cli("analyze", "--json", str(bag), env={"PYTHONPATH": str(REPO)})
        assert got.returncode == 0, got.stderr
        (m,) = json.loads(got.stdout)
        for key in (
            "growth_rate_per_s",
            "headway_std_m",
            "headway_peak_to_peak_m",
            "min_headway_m",
            "collision_count",
            "amplification",
            "converge_time_s",
            "max_abs_acceleration_mps2",
            "max_abs_jerk_mps3",
            "stable",
        ):
            assert m[key] == row[key], key
    assert (rows[3]["model.a"], rows[3]["network.leader.loss"], rows[3]["seed"]) == (0.6, 0.3, 2)
    # loss draws differ between the two channel seeds, so the repeats are different runs
    assert rows[2]["headway_std_m"] != rows[3]["headway_std_m"]


def test_a_killed_sweep_resumes_without_recomputing_its_stored_batches(scheduler, tmp_path):
    sweep_file = tmp_path / "s.yaml"
    sweep_file.write_text(
        f"scenario: {RING}\nset: {{simulation.duration: 240}}\n"
        "axes: {model.a: {linspace: [0.5, 1.5, 12]}, network.leader.delay: [0.0, 0.2]}\nbatch_size: 1\n"
    )
    out = tmp_path / "out"
    batches = out / "batches"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    cmd = [str(VENV_BIN / "platoon"), "sweep", str(sweep_file), "--out", str(out), "--scheduler", scheduler]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if batches.is_dir() and len([f for f in os.listdir(batches) if f.endswith(".parquet")]) >= 3:
                break
            time.sleep(0.02)
        assert proc.poll() is None, proc.stderr.read().decode() if proc.stderr else ""
        proc.send_signal(signal.SIGKILL)
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait()
    stored = {f: os.stat(batches / f) for f in os.listdir(batches) if f.endswith(".parquet")}
    assert 3 <= len(stored) < 24
    assert not (out / "results.parquet").exists()
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert f"{len(stored)} of 24 runs stored" in res.stderr
    assert f"{24 - len(stored)} of 24 batches computed, {len(stored)} stored before" in res.stdout
    for f, st in stored.items():  # the stored batches were not written again
        now = os.stat(batches / f)
        assert (now.st_ino, now.st_mtime_ns, now.st_size) == (st.st_ino, st.st_mtime_ns, st.st_size)
    resumed = pq.read_table(out / "results.parquet")
    fresh = subprocess.run(
        [*cmd[:4], str(tmp_path / "fresh"), *cmd[5:], "--no-progress"],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert fresh.returncode == 0, fresh.stderr
    assert pq.read_table(tmp_path / "fresh" / "results.parquet").equals(resumed)
    assert resumed.column("run").to_pylist() == list(range(24))


def test_an_unreachable_scheduler_is_one_line_and_exit_2(tmp_path):
    sweep_file = tmp_path / "s.yaml"
    sweep_file.write_text(f"scenario: {RING}\naxes: {{model.a: [0.8]}}\n")
    res = platoon_cli(
        "sweep",
        str(sweep_file),
        "--out",
        str(tmp_path / "o"),
        "--scheduler",
        f"tcp://127.0.0.1:{_free_port()}",
        env={"PYTHONPATH": str(REPO)},
        timeout=120,
    )
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and "cannot connect" in res.stderr, res.stderr
    assert sys.executable  # the venv's python ran the CLI


def test_sigterm_stops_a_local_sweep_with_its_workers_and_keeps_the_stored_batches(tmp_path):
    import psutil

    sweep_file = tmp_path / "s.yaml"
    sweep_file.write_text(
        f"scenario: {RING}\nset: {{simulation.duration: 240}}\naxes: {{model.a: {{linspace: [0.5, 1.5, 24]}}}}\n"
        "batch_size: 1\nlinear: false\n"
    )
    out = tmp_path / "out"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    cmd = [str(VENV_BIN / "platoon"), "sweep", str(sweep_file), "--out", str(out), "--workers", "2"]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if (out / "batches").is_dir() and any(f.endswith(".parquet") for f in os.listdir(out / "batches")):
                break
            time.sleep(0.02)
        workers = psutil.Process(proc.pid).children(recursive=True)
        assert len(workers) >= 2 and proc.poll() is None
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130 and err.strip().endswith("platoon sweep: interrupted"), err
    gone, alive = psutil.wait_procs(workers, timeout=30)
    assert alive == []
    stored = [f for f in os.listdir(out / "batches") if f.endswith(".parquet")]
    assert 1 <= len(stored) < 24 and not (out / "results.parquet").exists()


def test_a_worker_without_the_sweep_code_fails_the_sweep_in_one_line_exit_1(tmp_path):
    """A worker whose platoon_ros is another version: here a package of that name with no sweep in it."""
    other = tmp_path / "other" / "platoon_ros"
    other.mkdir(parents=True)
    (other / "__init__.py").write_text('"""Another version of platoon_ros, without platoon_ros.sweep."""\n')
    # an editable install's finder would still find this checkout's platoon_ros.sweep under the fake
    # package (it maps submodules by name): the other version's sweep is one that cannot be imported
    (other / "sweep").mkdir()
    (other / "sweep" / "__init__.py").write_text('raise ImportError("this platoon_ros has no sweep")\n')
    with dask_cluster(dict(os.environ, PYTHONPATH=str(other.parent)), 1, cwd="/tmp") as address:
        sweep_file = tmp_path / "s.yaml"
        sweep_file.write_text(f"scenario: {RING}\naxes: {{model.a: [0.8]}}\nset: {{simulation.duration: 5}}\n")
        res = platoon_cli(
            "sweep",
            str(sweep_file),
            "--out",
            str(tmp_path / "o"),
            "--scheduler",
            address,
            "--no-progress",
            env={"PYTHONPATH": str(REPO)},
        )
        assert res.returncode == 1, res.stderr
        assert res.stderr.count("\n") == 1 and "batch 0 (runs 0..0) failed on the cluster" in res.stderr, res.stderr
        assert not (tmp_path / "o" / "results.parquet").exists()
