"""Start a run's world and vehicle processes on a private ROS domain, and see it through.

``run`` is what ``platoon run --backend ros`` (and ``platoon demo``/``paper``) call. It
allocates a ROS domain (``domain.acquire``), writes the resolved scenario and the nodes'
parameter files to a private temporary directory, starts the world and one process per
``vehicles_per_process`` vehicles, each in its own session (so a terminal's Ctrl-C reaches
only the launcher, which passes it on) and with a parent-death signal (so none outlives a
launcher killed hard). It waits for the world to finish, forwards SIGINT/SIGTERM, and on
every exit path stops each child it started by its pid (SIGTERM, then SIGKILL). Its options are
checked in ``launch_options``; the end-of-run report is ``launch_report``.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

from platoon_ros.errors import show_ids
from platoon_ros.model.spec import Scenario
from platoon_ros.ros import domain as domains
from platoon_ros.ros.interface import WORLD_NODE, resolve
from platoon_ros.ros.launch_options import (  # noqa: F401 (the launcher's names, as callers use them)
    MAX_PROCESSES,
    LaunchError,
    validate,
    validate_faults,
    validate_namespace,
    validate_remote,
    vehicle_groups,
)
from platoon_ros.ros.launch_report import _read_summary, _report, _steps_line, remote_count  # noqa: F401
from platoon_ros.ros.runtime import PARENT_ENV, SCHED_ENV, die_with_parent

DEFAULT_STEP_TIMEOUT = 5.0
# --supervise: how many times one vehicle process is restarted at most.
MAX_RESTARTS = 3
# How long children get to finish (a world finalizing its bag) before SIGKILL.
STOP_GRACE_S = 10.0
# A vehicle process of more vehicles runs them without parameter services (--no-parameter-services):
# 14 DDS endpoints per node, most of a large group's start-up (bench/FINDINGS.md, wave 3).
SERVICES_UP_TO = 12

RUN_DIR_PREFIX = "platoon_ros-run-"


def vehicle_argv(py: str, ids: list[int], params_file: Path, remap: list[str]) -> list[str]:
    """One vehicle process's command line, as the launcher starts it (``bench/runtime_bench`` too)."""
    services = ["--no-parameter-services"] if len(ids) > SERVICES_UP_TO else []
    vehicles = ["--vehicle-ids", ",".join(map(str, ids)), *services]
    return [
        py,
        "-m",
        "platoon_ros.ros.vehicle_node",
        *vehicles,
        "--ros-args",
        *remap,
        "--params-file",
        str(params_file),
    ]


def _remove_stale_run_dirs() -> None:
    """Temporary directories of launchers that died without cleaning up (SIGKILL)."""
    for d in Path(tempfile.gettempdir()).glob(f"{RUN_DIR_PREFIX}*-*"):
        try:
            pid = int(d.name[len(RUN_DIR_PREFIX) :].split("-", 1)[0])
        except ValueError:
            continue
        if pid != os.getpid() and not Path(f"/proc/{pid}").exists():
            shutil.rmtree(d, ignore_errors=True)


class Run:
    """The processes of one run. ``children`` maps pid -> Popen, in start order (world first)."""

    def __init__(self):
        self.children: dict[int, subprocess.Popen] = {}
        self.world: subprocess.Popen | None = None
        self.signal: int | None = None
        self.failed: tuple[int, int] | None = None  # (pid, status) of a vehicle process that failed
        self.groups: dict[int, list[int]] = {}  # vehicle process pid -> its vehicle ids
        self.argv: dict[int, list[str]] = {}  # vehicle process pid -> how it was started
        self.env: dict[str, str] = {}
        self.pids_file: Path | None = None
        self.stop_reason_file: Path | None = None  # why the launcher stops the world (read by it)
        self.supervise = False
        self.restarts: list[tuple[list[int], int, int, int]] = []  # (vehicle ids, old pid, signal, new pid)
        self.prefix: list[str] = []  # --launch-prefix
        self.remote = None  # hosts.RemoteVehicles with --hosts
        self.failure_text: str | None = None  # a remote vehicle process's failure

    def start_vehicles(self, argv: list[str], ids: list[int]) -> subprocess.Popen:
        proc = self.start(argv, self.env)
        self.groups[proc.pid] = ids
        self.argv[proc.pid] = argv
        return proc

    def failure(self) -> str:
        """The one-line reason of ``failed``."""
        if self.failure_text is not None:
            return self.failure_text
        assert self.failed is not None  # asked only once a process failed
        pid, status = self.failed
        ids = show_ids(self.groups[pid])
        return f"the process of vehicle(s) {ids} (pid {pid}) exited with status {status} during the run"

    def stop_for_failure(self, pid: int, status: int) -> None:
        """A vehicle process failed: tell the world why (it records that as the run's status), then stop it."""
        self.failed = (pid, status)
        if self.stop_reason_file is not None:
            tmp = self.stop_reason_file.with_suffix(".tmp")
            tmp.write_text(self.failure() + "\n")
            tmp.replace(self.stop_reason_file)
        self.stop_world()

    def write_pids(self) -> None:
        """{vehicle id: pid} for the world (kill_vehicle faults, dead-process detection, rejoins)."""
        if self.pids_file is None:
            return
        pids = {vid: pid for pid, ids in self.groups.items() for vid in ids}
        tmp = self.pids_file.with_suffix(".tmp")
        tmp.write_text(json.dumps(pids))
        tmp.replace(self.pids_file)

    def restart(self, pid: int) -> None:
        """--supervise: start a vehicle process that died by a signal again (it rejoins the run)."""
        old = self.children.pop(pid)
        ids, argv = self.groups.pop(pid), self.argv.pop(pid)
        proc = self.start_vehicles(argv, ids)
        self.restarts.append((ids, pid, -old.returncode, proc.pid))
        self.write_pids()
        print(
            f"[launcher] vehicle(s) {show_ids(ids)}: process {pid} died by signal {-old.returncode}; "
            f"restarted as pid {proc.pid}",
            file=sys.stderr,
            flush=True,
        )

    def start(self, argv: list[str], env: dict[str, str]) -> subprocess.Popen:
        proc = subprocess.Popen(
            [*self.prefix, *argv], env=env, stdin=subprocess.DEVNULL, start_new_session=True, preexec_fn=die_with_parent
        )
        self.children[proc.pid] = proc
        return proc

    def forward(self, signum: int, _frame=None) -> None:
        """SIGINT/SIGTERM to the launcher: the world stops and finalizes its bag."""
        self.signal = signum
        self.stop_world()

    def stop_world(self) -> None:
        if self.world is not None and self.world.poll() is None:
            self._kill(self.world, signal.SIGINT)

    @staticmethod
    def _kill(proc: subprocess.Popen, sig: int) -> None:
        try:
            os.killpg(proc.pid, sig)  # its own session: the group is the child and anything it started
        except ProcessLookupError:
            pass

    def stop_all(self) -> None:
        """Every child still alive: SIGTERM, a grace period, then SIGKILL; all reaped."""
        alive = [p for p in self.children.values() if p.poll() is None]
        for p in alive:
            self._kill(p, signal.SIGTERM)
            self._kill(p, signal.SIGCONT)  # a stopped (SIGSTOP) process acts on the SIGTERM only once continued
        deadline = time.monotonic() + STOP_GRACE_S
        for p in alive:
            try:
                p.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                self._kill(p, signal.SIGKILL)
                p.wait()
        for p in self.children.values():  # anything left in the groups (none expected)
            self._kill(p, signal.SIGKILL)


def run(
    scenario: Scenario,
    out: Path,
    *,
    compression: str | None = None,
    vehicles_per_process: int = 1,
    domain_id: int | None = None,
    time_mode: str | None = None,
    progress: bool = True,
    step_timeout: float = DEFAULT_STEP_TIMEOUT,
    start_hold: float = 0.0,
    supervise: bool = False,
    observers: int = 0,
    lease: domains.DomainLease | None = None,
    namespace: str | None = None,
    clock: bool = True,
    hosts: list[str] | dict[str, list[int]] | None = None,
    launch_prefix: str = "",
) -> int:
    """Run a resolved scenario on the ROS graph, recorded to the bag directory ``out``.

    Returns the exit status: 0 success, 1 the run failed (reason printed), 2 bad input,
    3 the run finished but faults were seen (named in the summary), 130 interrupted (the
    bag is finalized either way). ``supervise``: restart a vehicle process that dies by a
    signal (at most ``MAX_RESTARTS`` times each); it rejoins the run. ``observers``: step 0
    waits (like the graph, up to its timeout) until world/states and world/scenario each
    have that many readers beside the run. ``lease``: a domain the caller already holds (and
    releases itself), used instead of locking one here (``domain_id`` is then ignored).
    ``namespace``: the whole platoon, world included,
    runs under it (``-r __ns:=/NS``). ``clock``: the world publishes /clock (global: of several
    platoons on one domain, at most one should). ``domain_id`` None: an exported ROS_DOMAIN_ID,
    else a free domain. ``hosts``: the vehicle processes on those ``platoon host`` agents (a list:
    round robin; a mapping host -> vehicle ids), the world here (``ros/hosts.py``).
    ``launch_prefix``: a command that wraps each local process (split like a shell).
    Raises :class:`LaunchError` (an InputError) for a bad
    option and ``domain.DomainUnavailable`` (a PlatoonError) when no domain can be locked.
    """
    from platoon_ros.scenario import dump

    validate(
        vehicles_per_process=vehicles_per_process,
        domain_id=domain_id,
        time_mode=time_mode,
        step_timeout=step_timeout,
        start_hold=start_hold,
        supervise=supervise,
        observers=observers,
        count=scenario.vehicles.count,
    )
    validate_faults(scenario, vehicles_per_process)
    prefix = validate_remote(hosts, launch_prefix, supervise)
    ns = validate_namespace(namespace)
    own_lease = lease is None
    if lease is None:
        domain_id, asked = domains.requested(domain_id)
        # DomainUnavailable: a PlatoonError, exit 1 (not bad input)
        lease = domains.acquire(domain_id, asked=asked, namespace=ns)
    _remove_stale_run_dirs()
    tmp = Path(tempfile.mkdtemp(prefix=f"{RUN_DIR_PREFIX}{os.getpid()}-"))
    launch = Run()
    launch.prefix = prefix
    previous = {sig: signal.signal(sig, launch.forward) for sig in (signal.SIGINT, signal.SIGTERM)}
    t0 = time.monotonic()
    try:
        scenario_file = tmp / "scenario.yaml"
        scenario_file.write_text(dump(scenario))
        summary_file = tmp / "summary.json"
        world_params = tmp / "world.yaml"
        world_params.write_text(
            yaml.safe_dump(
                {
                    resolve(WORLD_NODE, ns): {
                        "ros__parameters": {
                            "scenario_file": str(scenario_file),
                            "bag_dir": str(Path(out).absolute()),
                            "compression": compression or "none",
                            "time_mode": time_mode or "",
                            "step_timeout": float(step_timeout),
                            "start_hold": float(start_hold),
                            "progress": bool(progress),
                            "summary_file": str(summary_file),
                            "pids_file": str(tmp / "pids.json"),
                            "supervised": bool(supervise),
                            "observers": int(observers),
                            "stop_reason_file": str(tmp / "stop_reason.txt"),
                            "publish_clock": bool(clock),
                        }
                    }
                }
            )
        )
        vehicle_params = tmp / "vehicles.yaml"
        vehicle_params.write_text(yaml.safe_dump({"/**": {"ros__parameters": {"scenario_file": str(scenario_file)}}}))
        env = domains.ros_environment(lease.domain_id)
        env[PARENT_ENV] = str(os.getpid())
        if (time_mode or scenario.simulation.time_mode) == "realtime":
            env.setdefault(SCHED_ENV, "fifo")  # deadlines: runtime.set_scheduling says why
        launch.env, launch.pids_file, launch.supervise = env, tmp / "pids.json", supervise
        launch.stop_reason_file = tmp / "stop_reason.txt"
        py = sys.executable
        remap = ["-r", f"__ns:={ns}"] if ns != "/" else []
        launch.world = launch.start(
            [py, "-m", "platoon_ros.ros.world_node", "--ros-args", *remap, "--params-file", str(world_params)], env
        )
        groups = vehicle_groups(scenario.vehicles.count, vehicles_per_process)
        if hosts:
            from platoon_ros.ros.hosts import start_remote

            start_remote(launch, hosts, groups, ns, scenario_file.read_text(), progress)
            groups = []
        for ids in groups:
            launch.start_vehicles(vehicle_argv(py, ids, vehicle_params, remap), ids)
        launch.write_pids()
        if progress:
            print(
                f"[launcher] {scenario.name}: world + {len(launch.groups) + remote_count(launch)} "
                f"vehicle process(es) for "
                f"N = {scenario.vehicles.count} on ROS_DOMAIN_ID={lease.domain_id}"
                + (f" under namespace {ns}" if ns != "/" else ""),
                file=sys.stderr,
            )
        code = _wait(launch)
        summary = _read_summary(summary_file)
        _report(scenario, out, summary, code, launch, time.monotonic() - t0, lease.domain_id)
        if launch.failed is not None:
            if summary is None or summary.get("status") != "failed":  # else the world's line said it
                print(f"run {scenario.name}: failed: {launch.failure()}", file=sys.stderr)
            return 1
        if code == 0 and launch.signal is not None:
            code = 130
        return 1 if code < 0 else code  # the world killed by a signal: the run failed
    finally:
        if launch.remote is not None:
            from platoon_ros.ros.hosts import stop_remote

            stop_remote(launch)
        launch.stop_all()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if own_lease:
            lease.close()
        shutil.rmtree(tmp, ignore_errors=True)


def _wait(launch: Run) -> int:
    """The world's exit status.

    A vehicle process that exits with an error status (bad parameters, a scenario it cannot
    load) would never answer: the world is told to stop at once (it finalizes the bag) and
    the failure is kept in ``launch.failed``. A vehicle process killed by a signal is a
    fault the world's step timeout (and its policy) answers, so it is left to the world.
    """
    world = launch.world
    assert world is not None  # started before the wait
    while True:
        try:
            return world.wait(timeout=0.2)
        except subprocess.TimeoutExpired:
            pass
        if launch.remote is not None and launch.failed is None and (bad := launch.remote.poll()):
            launch.failure_text = launch.remote.failure(*bad)
            launch.stop_for_failure(bad[0][1], bad[1])
        if launch.failed is None:
            for pid, proc in list(launch.children.items()):
                if proc is launch.world or proc.poll() is None:
                    continue
                if proc.returncode > 0:
                    launch.stop_for_failure(pid, proc.returncode)
                    break
                if (
                    proc.returncode < 0
                    and launch.supervise
                    and launch.signal is None
                    and sum(launch.groups[pid] == r[0] for r in launch.restarts) < MAX_RESTARTS
                ):
                    launch.restart(pid)
