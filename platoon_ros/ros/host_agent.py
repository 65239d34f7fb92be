"""``platoon host``: the agent that starts and supervises vehicle processes for remote runs.

It serves ``/platoon_host/<name>`` (``host_protocol``) on its ROS domain. For each run (a run id
of the requester's choosing) it starts ``python -m platoon_ros.ros.vehicle_node`` processes on
``spawn``, reports their exit statuses on ``status`` and stops them on ``stop``. Each child gets its
own session and a parent-death signal, as the launcher's do, so none outlives the agent; the
agent stops every child of a run whose requester has not been heard for ``lease_s`` seconds (the
launcher polls ``status`` twice a second), and every child when it is itself stopped. ``kill``
SIGKILLs one child of a run (a ``kill_vehicle`` fault, asked by the run's world) and answers once
it is reaped. A request whose ``id`` it has answered before gets that answer again from a cache
(``MAX_ANSWERS``), not a second execution: the requester resends until answered (host_protocol).
"""

from __future__ import annotations

import os
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from platoon_ros.ros import host_protocol as proto
from platoon_ros.ros.runtime import PARENT_ENV, StopFlag, die_with_parent, init_rclpy

LEASE_S = 15.0
MAX_PROCESSES = 128  # vehicle processes at once, over all runs (a run has at most launcher.MAX_PROCESSES)
MAX_RUNS = 16
STOP_GRACE_S = 10.0
KILL_WAIT_S = 5.0  # a SIGKILLed child is reaped within ms; an answer comes at the latest after this
MAX_ANSWERS = 1024  # answers kept by request id (a requester resends within seconds)


@dataclass
class RunOnHost:
    """One requester's run on this agent: its files and processes."""

    run: str
    dir: Path
    scenario: str
    heard: float
    procs: dict[int, subprocess.Popen] = field(default_factory=dict)
    ids: dict[int, tuple[int, ...]] = field(default_factory=dict)


class Agent:
    """The agent's state, ROS-free: the service callback calls :meth:`handle` with the request text."""

    def __init__(self, name: str, prefix: list[str], env: dict[str, str], lease_s: float = LEASE_S):
        self.name, self.prefix, self.env, self.lease_s = name, prefix, env, lease_s
        self.runs: dict[str, RunOnHost] = {}
        self.refused = 0
        self.repeated = 0  # requests answered from the cache
        self.answers: OrderedDict[str, dict] = OrderedDict()  # request id -> its answer
        self.tmp = Path(tempfile.mkdtemp(prefix=f"platoon_ros-host-{os.getpid()}-"))

    def log(self, text: str) -> None:
        print(f"[host {self.name}] {text}", file=sys.stderr, flush=True)

    def handle(self, text: object) -> dict:
        """The answer to one request; a repeated id gets its first answer again, nothing redone."""
        rid = proto.request_id(text)
        if rid is not None and rid in self.answers:
            self.repeated += 1
            self.log(f"answered a repeated request {rid} from the cache ({self.repeated} so far)")
            return self.answers[rid]
        answer = self._handle(text)
        if rid is not None:
            self.answers[rid] = answer
            if len(self.answers) > MAX_ANSWERS:
                self.answers.popitem(last=False)
        return answer

    def _handle(self, text: object) -> dict:
        try:
            req = proto.parse(text)
            return self._do(req)
        except proto.Refused as err:
            self.refused += 1
            self.log(f"refused a request ({self.refused} so far): {err}")
            return {"ok": False, "error": str(err)}
        except OSError as err:  # this machine's fault (a full disk, no processes left), not the request's
            self.log(f"could not serve a request: {err}")
            return {"ok": False, "error": f"host {self.name}: {err}"}

    def _do(self, req: proto.Request) -> dict:
        if req.op == "ping":
            return {"ok": True, "host": self.name}
        run = self.runs.get(req.run)
        if req.op == "spawn":
            return {"ok": True, "pid": self._spawn(req, run)}
        if run is None:
            raise proto.Refused(f"run {req.run!r}: no such run on host {self.name}")
        run.heard = time.monotonic()
        if req.op == "status":
            return {"ok": True, "processes": {str(pid): p.poll() for pid, p in run.procs.items()}}
        if req.op == "kill":
            return {"ok": True, "status": self.kill(run, req.pid)}
        return {"ok": True, "processes": {str(pid): rc for pid, rc in self.stop_run(run, "asked").items()}}

    def _spawn(self, req: proto.Request, run: RunOnHost | None) -> int:
        if run is None:
            if len(self.runs) >= MAX_RUNS:
                raise proto.Refused(f"host {self.name} already serves {MAX_RUNS} runs")
            d = self.tmp / req.run
            d.mkdir()
            (d / "scenario.yaml").write_text(req.scenario)
            params = {"/**": {"ros__parameters": {"scenario_file": str(d / "scenario.yaml")}}}
            (d / "vehicles.yaml").write_text(yaml.safe_dump(params))
            run = self.runs[req.run] = RunOnHost(req.run, d, req.scenario, time.monotonic())
        elif req.scenario != run.scenario:
            raise proto.Refused(f"run {req.run!r}: a different scenario than its first process's")
        taken = {i for ids in run.ids.values() for i in ids}
        if taken & set(req.vehicle_ids):
            raise proto.Refused(f"run {req.run!r}: vehicle(s) {sorted(taken & set(req.vehicle_ids))} already started")
        if sum(len(r.procs) for r in self.runs.values()) >= MAX_PROCESSES:
            raise proto.Refused(f"host {self.name} already runs {MAX_PROCESSES} vehicle processes")
        remap = ["-r", f"__ns:={req.namespace}"] if req.namespace != "/" else []
        argv = [
            *self.prefix,
            sys.executable,
            "-m",
            "platoon_ros.ros.vehicle_node",
            "--vehicle-ids",
            ",".join(map(str, req.vehicle_ids)),
            "--ros-args",
            *remap,
            "--params-file",
            str(run.dir / "vehicles.yaml"),
        ]
        proc = subprocess.Popen(
            argv, env=self.env, stdin=subprocess.DEVNULL, start_new_session=True, preexec_fn=die_with_parent
        )
        run.procs[proc.pid], run.ids[proc.pid] = proc, req.vehicle_ids
        run.heard = time.monotonic()
        self.log(f"run {req.run}: vehicle(s) {list(req.vehicle_ids)} started as pid {proc.pid}")
        return proc.pid

    def kill(self, run: RunOnHost, pid: int) -> int | None:
        """SIGKILL one process of ``run`` (its group) and reap it: its exit status, or None if it is
        still there after ``KILL_WAIT_S``. Only the run's own children: any other pid is refused."""
        proc = run.procs.get(pid)
        if proc is None:
            raise proto.Refused(f"run {run.run!r}: pid {pid} is not one of its processes on host {self.name}")
        _kill(proc, signal.SIGKILL)
        try:
            proc.wait(timeout=KILL_WAIT_S)
        except subprocess.TimeoutExpired:
            return None
        self.log(f"run {run.run}: vehicle(s) {list(run.ids[pid])} (pid {pid}) killed on request: {proc.returncode}")
        return proc.returncode

    def reap(self) -> None:
        """Log each child that exited since the last look (the requester reads it with ``status``)."""
        for run in self.runs.values():
            for pid, p in run.procs.items():
                if p.returncode is None and p.poll() is not None:
                    self.log(f"run {run.run}: vehicle(s) {list(run.ids[pid])} (pid {pid}) exited with {p.returncode}")

    def expire(self) -> None:
        """Stop the runs whose requester vanished (not heard for ``lease_s``)."""
        now = time.monotonic()
        for run in list(self.runs.values()):
            if now - run.heard > self.lease_s:
                self.stop_run(run, f"its requester was not heard for {self.lease_s:g} s")

    def stop_run(self, run: RunOnHost, why: str) -> dict[int, int]:
        """Every process of ``run``: SIGTERM, a grace period, SIGKILL; all reaped; its files removed."""
        alive = [p for p in run.procs.values() if p.poll() is None]
        for p in alive:
            _kill(p, signal.SIGTERM)
            _kill(p, signal.SIGCONT)
        deadline = time.monotonic() + STOP_GRACE_S
        for p in alive:
            try:
                p.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                _kill(p, signal.SIGKILL)
                p.wait()
        for p in run.procs.values():
            _kill(p, signal.SIGKILL)  # anything left in its group
        shutil.rmtree(run.dir, ignore_errors=True)
        self.runs.pop(run.run, None)
        codes = {pid: p.returncode for pid, p in run.procs.items()}
        self.log(f"run {run.run} stopped ({why}): exit statuses {codes}")
        return codes

    def close(self) -> None:
        for run in list(self.runs.values()):
            self.stop_run(run, "the agent stops")
        shutil.rmtree(self.tmp, ignore_errors=True)


def _kill(proc: subprocess.Popen, sig: int) -> None:
    try:
        os.killpg(proc.pid, sig)
    except ProcessLookupError:
        pass


def serve(name: str, launch_prefix: str = "", lease_s: float = LEASE_S) -> int:
    """Serve until SIGINT/SIGTERM; returns the exit status (0)."""
    service = proto.service_name(name)
    try:
        prefix = shlex.split(launch_prefix)
    except ValueError as err:
        raise proto.Refused(f"--launch-prefix {launch_prefix!r}: {err}") from None
    env = dict(os.environ)
    env[PARENT_ENV] = str(os.getpid())
    stop = StopFlag().install()
    if not init_rclpy([], "platoon host"):
        return 2
    import rclpy
    from rcl_interfaces.msg import ParameterType, ParameterValue
    from rcl_interfaces.srv import GetParameters

    agent = Agent(name, prefix, env, lease_s)
    node = rclpy.create_node(f"platoon_host_{name}")

    def on_request(request, response):
        text = request.names[0] if len(request.names) == 1 else None
        answer = agent.handle(text)
        response.values = [ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=proto.encode(answer))]
        return response

    node.create_service(GetParameters, service, on_request)
    agent.log(f"serving {service} on ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')}")
    try:
        while not stop.stopped:
            rclpy.spin_once(node, timeout_sec=0.2)
            agent.reap()
            agent.expire()
    finally:
        agent.close()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0
