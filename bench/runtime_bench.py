"""The ROS runtime's lockstep step cost, start-up and recording cost.

A run here is what ``platoon run --backend ros`` starts (``platoon_ros.ros.launcher.run``): one
``world_node`` and ``vehicle_node`` processes of ``vehicles_per_process`` vehicles each, on a
domain from the runtime's allocator, with the launcher's environment (``domain.ros_environment``:
loopback discovery, its transport choice). It is started here from the launcher's own pieces
(``Run``, ``vehicle_groups``) rather than through ``launcher.run``, for one reason: the world
node's ``bag_dir`` parameter is empty to run without recording, which the launcher (always
recording) has no flag for. Everything else is passed as the launcher passes it.

Step cost comes from the difference of two run lengths, so start-up and shutdown cancel:
``(T(long) - T(short)) / (long - short)`` with T launch-to-exit. The world's own stepping wall
time (``wall_time_s`` of its summary, step 0 to the end) is kept as a cross-check. Start-up is
launch-to-exit minus the world's stepping time: launch to step 0 with every subscription matched,
plus the world's teardown (an upper bound; without a bag the teardown is a few ms). A pair whose
difference is not positive (the noise of a loaded machine above the signal of short runs, as in
``--quick``) gives the long run's mean step instead, and is counted in ``noisy_pairs``.
"""

from __future__ import annotations

import json
import os
import subprocess
import tempfile
import time
from pathlib import Path

import yaml

# The world's own limits (its parameters here): the graph must complete within GRAPH_TIMEOUT_S of
# the world's start, and every step within STEP_TIMEOUT_S, or the world ends the run itself. A run
# is given up on only past them: on a loaded machine start-up alone can outlast a fixed budget.
GRAPH_TIMEOUT_S, STEP_TIMEOUT_S = 60.0, 10.0


def scenario(count: int, steps: int, a: float = 2.4) -> dict:
    """The benchmark ring: the paper's cosine V, h = 22 m (L = 22 N), OVM (the peer's law), a = 2.4 (stable)."""
    from platoon_ros.scenario import load_scenario

    paper = Path(__file__).resolve().parent.parent / "config" / "paper"
    return load_scenario(
        paper / "sim1_1_ovm_a2p4.yaml",
        [
            f"vehicles.count={count}",
            f"road.length={22.0 * count}",
            f"model.a={a}",
            f"simulation.duration={steps * 0.1:.1f}",
            "simulation.time_mode=lockstep",
        ],
    )


def run_graph(
    s: dict,
    per_process: int,
    record: bool,
    timeout: float,
    profile_dir: Path | None = None,
    profile_rate: int = 250,
    profile_after: float = 5.0,
    env_extra: dict | None = None,
    cpu_window: tuple[float, float] | None = None,
) -> dict:
    """One run: seconds from launch to the world's exit, the world's summary, the bag size.

    It is given up on (RuntimeError) ``timeout`` s past the world's own limits (GRAPH_TIMEOUT_S and
    STEP_TIMEOUT_S per step), which end a run that cannot go on.

    With ``profile_dir``, py-spy samples the world and the first vehicle process from
    ``profile_after`` s after launch (past start-up) to the end, into raw stack-count files there.
    ``env_extra`` is added to the processes' environment (``PLATOON_SCHED=normal``, say).
    With ``cpu_window = (start, length)``, the CPU time of every thread of every process is read
    from /proc ``start`` s after the world said its graph was complete (every process's DDS
    threads exist and step 0 comes next, however long start-up took) and ``length`` s later,
    while the world still steps: ``thread_cpu`` in the result, {"world main": share of one core,
    "vehicle dds.shm": ..., ...}, summed over processes.
    """
    import sys

    from platoon_ros.ros import domain as domains
    from platoon_ros.ros.launcher import Run, vehicle_argv, vehicle_groups
    from platoon_ros.ros.runtime import PARENT_ENV, die_with_parent
    from platoon_ros.scenario import dump

    with domains.acquire() as lease, tempfile.TemporaryDirectory(prefix="platoon_bench_run-") as tmp_name:
        tmp = Path(tmp_name)
        (tmp / "scenario.yaml").write_text(dump(s))
        bag = tmp / "bag"
        summary_file = tmp / "summary.json"
        (tmp / "world.yaml").write_text(
            yaml.safe_dump(
                {
                    "world": {
                        "ros__parameters": {
                            "scenario_file": str(tmp / "scenario.yaml"),
                            "bag_dir": str(bag) if record else "",
                            "compression": "none",
                            "time_mode": "lockstep",
                            "step_timeout": STEP_TIMEOUT_S,
                            "graph_timeout": GRAPH_TIMEOUT_S,
                            "start_hold": 0.0,
                            # a CPU window starts from the world's "graph complete" line (step 0 next)
                            "progress": cpu_window is not None,
                            "summary_file": str(summary_file),
                        }
                    }
                }
            )
        )
        (tmp / "vehicles.yaml").write_text(
            yaml.safe_dump({"/**": {"ros__parameters": {"scenario_file": str(tmp / "scenario.yaml")}}})
        )
        env = domains.ros_environment(lease.domain_id)
        env[PARENT_ENV] = str(os.getpid())
        env.update(env_extra or {})
        py = sys.executable
        launch = Run()
        # beyond the world's own limits (start-up, graph, every step), plus the caller's margin
        bound = timeout + GRAPH_TIMEOUT_S + (s.simulation.steps + 1) * STEP_TIMEOUT_S
        spies: list[subprocess.Popen] = []
        world_err = None
        try:
            t0 = time.monotonic()
            world_argv = [
                py,
                "-m",
                "platoon_ros.ros.world_node",
                "--ros-args",
                "--params-file",
                str(tmp / "world.yaml"),
            ]
            if cpu_window is None:
                launch.world = launch.start(world_argv, env)
            else:  # as Run.start does, with the world's stderr (its progress lines) in a file
                world_err = open(tmp / "world.stderr", "w")  # noqa: SIM115 (closed in finally)
                launch.world = subprocess.Popen(
                    world_argv,
                    env=env,
                    stdin=subprocess.DEVNULL,
                    stderr=world_err,
                    start_new_session=True,
                    preexec_fn=die_with_parent,
                )
                launch.children[launch.world.pid] = launch.world
            groups = vehicle_groups(s.vehicles.count, per_process)
            procs = [launch.start(vehicle_argv(py, ids, tmp / "vehicles.yaml", []), env) for ids in groups]
            thread_cpu = None
            if cpu_window is not None:
                _await_line(launch.world, tmp / "world.stderr", "graph complete", t0 + bound)
                time.sleep(cpu_window[0])
                pids = {launch.world.pid: "world", **{p.pid: "vehicle" for p in procs}}
                first, t_first = _thread_times(pids), time.monotonic()
                time.sleep(cpu_window[1])
                last, t_last = _thread_times(pids), time.monotonic()
                if launch.world.poll() is not None:
                    raise RuntimeError(f"the run ended inside the CPU window: {s.simulation.steps} steps are too few")
                thread_cpu = _shares(first, last, t_last - t_first)
            if profile_dir is not None:
                time.sleep(profile_after)
                spies = [
                    _spy(launch.world.pid, profile_dir / "world.txt", profile_rate),
                    _spy(procs[0].pid, profile_dir / f"vehicles_{len(groups[0])}.txt", profile_rate),
                ]
            code = launch.world.wait(timeout=bound)
            total = time.monotonic() - t0
        except subprocess.TimeoutExpired:
            raise RuntimeError(f"the run did not finish within {bound:g} s") from None
        finally:
            launch.stop_all()
            if world_err is not None:
                world_err.close()
            for spy in spies:
                try:
                    spy.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    spy.kill()
                    spy.wait()
        if not summary_file.is_file():
            raise RuntimeError(f"the world ended with status {code} and no summary")
        summary = json.loads(summary_file.read_text())
        if summary.get("status") != "ok":
            raise RuntimeError(f"the world ended {summary.get('status')}: {summary.get('reason')}")
        bag_bytes = sum(f.stat().st_size for f in bag.iterdir()) if record else 0
        return {
            "total_s": total,
            "world_wall_s": float(summary["wall_time_s"]),
            "steps_done": int(summary["steps_done"]),
            "startup_s": total - float(summary["wall_time_s"]),
            "processes": 1 + len(groups),
            "bag_bytes": bag_bytes,
            "thread_cpu": thread_cpu,
        }


def _await_line(proc: subprocess.Popen, path: Path, needle: str, deadline: float) -> None:
    """Until ``needle`` is in the file proc writes its stderr to (RuntimeError if proc ends first)."""
    while needle not in path.read_text():
        if proc.poll() is not None:
            raise RuntimeError(f"the world ended with status {proc.returncode} before '{needle}'")
        if time.monotonic() > deadline:
            raise RuntimeError(f"no '{needle}' from the world within the run's timeout")
        time.sleep(0.05)  # a file has nothing to wait on


def _thread_times(pids: dict[int, str]) -> dict[tuple[int, int], tuple[str, float]]:
    """{(pid, tid): (process kind + thread class, CPU seconds so far)} from /proc/<pid>/task/*/stat."""
    tick = os.sysconf("SC_CLK_TCK")
    out = {}
    for pid, kind in pids.items():
        try:
            tids = os.listdir(f"/proc/{pid}/task")
        except OSError:
            continue
        for tid in tids:
            try:
                stat = Path(f"/proc/{pid}/task/{tid}/stat").read_text()
            except OSError:
                continue
            name = stat[stat.index("(") + 1 : stat.rindex(")")]
            fields = stat[stat.rindex(")") + 2 :].split()
            # Fast DDS names its threads dds.<job>.<port>: class them by job (shm receive, events, ...)
            cls = "main" if tid == str(pid) else (".".join(name.split(".")[:2]) if name.startswith("dds.") else "other")
            out[(pid, int(tid))] = (f"{kind} {cls}", (int(fields[11]) + int(fields[12])) / tick)
    return out


def _shares(first: dict, last: dict, seconds: float) -> dict[str, float]:
    """Share of one core per thread class between two :func:`_thread_times` readings."""
    out: dict[str, float] = {}
    for key, (cls, cpu) in last.items():
        if key in first:
            out[cls] = out.get(cls, 0.0) + (cpu - first[key][1]) / seconds
    return dict(sorted(out.items(), key=lambda kv: -kv[1]))


def _spy(pid: int, out: Path, rate: int) -> subprocess.Popen:
    import sys

    spy = str(Path(sys.executable).parent / "py-spy")
    out.parent.mkdir(parents=True, exist_ok=True)
    return subprocess.Popen(
        [
            spy,
            "record",
            "--pid",
            str(pid),
            "--rate",
            str(rate),
            "--format",
            "raw",
            "--nonblocking",
            "--output",
            str(out),
        ],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )


def step_cost(
    count: int,
    per_process: int,
    records: tuple[bool, ...],
    short: int,
    long: int,
    repeats: int,
    timeout_per_step: float = 0.05,
    env_extra: dict | None = None,
) -> dict[bool, dict]:
    """Per recording mode: the step cost of each repeat from a short and a long run.

    Runs are interleaved (for each repeat, each length, each mode), so that the machine's drift
    hits recording and not recording alike. Per repeat: ``world_step_s`` = (W(long) - W(short)) /
    (long - short) with W the world's stepping time, ``launch_step_s`` the same with launch-to-exit
    times; ``startup_s`` of every run.
    """
    out = {
        rec: {
            "count": count,
            "per_process": per_process,
            "record": rec,
            "short": short,
            "long": long,
            "world_step_s": [],
            "launch_step_s": [],
            "startup_s": [],
            "runs": [],
        }
        for rec in records
    }
    for _ in range(repeats):
        pair: dict[bool, dict[int, dict]] = {rec: {} for rec in records}
        for steps in (short, long):
            for rec in records:
                r = run_graph(
                    scenario(count, steps), per_process, rec, timeout=60 + steps * timeout_per_step, env_extra=env_extra
                )
                pair[rec][steps] = r
                out[rec]["runs"].append({"steps": steps, **r})
                out[rec]["startup_s"].append(r["startup_s"])
        for rec in records:
            a, b = pair[rec][short], pair[rec][long]
            world = (b["world_wall_s"] - a["world_wall_s"]) / (long - short)
            launch = (b["total_s"] - a["total_s"]) / (long - short)
            if not (world > 0 and launch > 0):  # noise above the signal (short runs, a loaded machine):
                world, launch = b["world_wall_s"] / long, b["total_s"] / long  # the long run's mean, counted
                out[rec]["noisy_pairs"] = out[rec].get("noisy_pairs", 0) + 1
            out[rec]["world_step_s"].append(world)
            out[rec]["launch_step_s"].append(launch)
    return out
