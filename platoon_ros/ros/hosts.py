"""``platoon run --hosts``: the vehicle processes placed on ``platoon host`` agents.

The launcher keeps the world (and its bag) local and calls :class:`RemoteVehicles` from its wait
loop. Each agent is asked to ``spawn`` its share of the vehicle processes, is polled with
``status`` twice a second (which is also the requester's heartbeat: an agent stops a run it has
not heard from for its lease), and is told to ``stop`` on every exit path. A vehicle process that
exits with an error status fails the run as a local one does; an agent that stops answering is a
host that vanished: its vehicles no longer answer, and the world's step timeout and fault policy
decide the outcome, as for a dead vehicle.
"""

from __future__ import annotations

import json
import os
import sys
import time
from typing import Any

from platoon_ros.errors import InputError, PlatoonError, show
from platoon_ros.ros import host_protocol as proto

POLL_S = 0.5
READY_TIMEOUT_S = 30.0  # discovery of every agent's service
CALL_TIMEOUT_S = 10.0
VANISHED_S = 5.0  # no answer to status for this long: the host vanished
STOP_TIMEOUT_S = 20.0  # an agent answers 'stop' once it reaped the run's processes (10 s grace at most)
MAX_HOSTS = 64
DDS_KEYS = ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_STATIC_PEERS", "FASTDDS_BUILTIN_TRANSPORTS")


class HostsError(InputError):
    """A bad ``--hosts`` or ``--hosts-file``; one line (exit status 2)."""


class HostUnavailable(PlatoonError):
    """An agent that does not answer, or refuses to start a vehicle process (exit status 1)."""


def parse_hosts(text: str) -> list[str]:
    """``--hosts A,B,...``: distinct valid host names."""
    names = [h.strip() for h in text.split(",")] if isinstance(text, str) else []
    if not names or len(names) > MAX_HOSTS or len(set(names)) != len(names):
        raise HostsError(f"--hosts {show(text)}: must be 1..{MAX_HOSTS} distinct host names, comma-separated")
    for h in names:
        try:
            proto.service_name(h)
        except InputError as err:
            raise HostsError(f"--hosts: {err}") from None
    return names


def read_hosts_file(path: str, count: int) -> dict[str, list[int]]:
    """``--hosts-file``: a YAML mapping of host name -> the vehicle ids it runs; every vehicle
    1..count exactly once."""
    from platoon_ros.untrusted import load_yaml_file

    doc = load_yaml_file(path, "--hosts-file")
    if not isinstance(doc, dict) or not 1 <= len(doc) <= MAX_HOSTS:
        raise HostsError(f"--hosts-file {path}: must be a mapping of 1..{MAX_HOSTS} host names to lists of vehicle ids")
    placed: dict[str, list[int]] = {}
    for host, ids in doc.items():
        try:
            proto.service_name(host)
        except InputError as err:
            raise HostsError(f"--hosts-file {path}: {err}") from None
        if not isinstance(ids, list) or not ids or not all(type(i) is int and 1 <= i <= count for i in ids):
            raise HostsError(
                f"--hosts-file {path}: host {host}: {show(ids)} must be a list of vehicle ids in 1..{count}"
            )
        placed[host] = ids
    every = sorted(i for ids in placed.values() for i in ids)
    if every != list(range(1, count + 1)):
        raise HostsError(f"--hosts-file {path}: must place each of the vehicles 1..{count} exactly once")
    return placed


def place(groups: list[list[int]], hosts: list[str] | dict[str, list[int]]) -> list[tuple[str, list[int]]]:
    """(host, vehicle ids) per vehicle process: round robin over a list, or as a hosts file says
    (its vehicles cut into processes of at most the groups' size)."""
    if isinstance(hosts, list):
        return [(hosts[n % len(hosts)], ids) for n, ids in enumerate(groups)]
    per = max(len(g) for g in groups)
    return [(h, ids[n : n + per]) for h, ids in hosts.items() for n in range(0, len(ids), per)]


class RemoteVehicles:
    """The vehicle processes of one run on agents, seen from the launcher."""

    def __init__(self, env: dict[str, str], run_id: str):
        import rclpy
        from rcl_interfaces.srv import GetParameters
        from rclpy.signals import SignalHandlerOptions

        self.run_id = run_id
        self.context = rclpy.Context()
        # rcl reads these from the process environment when the context and its node start; restored
        # right after, so that nothing (a second client, a later run in this process) inherits them
        saved = {key: os.environ.get(key) for key in DDS_KEYS}
        try:
            for key in DDS_KEYS:
                if key in env:
                    os.environ[key] = env[key]
            # no rclpy signal handlers: SIGINT/SIGTERM stay the launcher's, which passes them on
            rclpy.init(
                context=self.context,
                domain_id=int(env["ROS_DOMAIN_ID"]),
                signal_handler_options=SignalHandlerOptions.NO,
            )
            self.node = rclpy.create_node(f"platoon_run_{os.getpid()}", context=self.context)
        finally:
            for key, value in saved.items():
                if value is None:
                    os.environ.pop(key, None)
                else:
                    os.environ[key] = value
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.srv_type = GetParameters
        self.ids = proto.RequestIds()
        self.clients: dict[str, Any] = {}  # rclpy clients (no type information)
        self.procs: dict[tuple[str, int], list[int]] = {}  # (host, pid) -> vehicle ids
        self.exited: dict[tuple[str, int], int] = {}
        self.reported: set[tuple[str, int]] = set()
        self.vanished: dict[str, str] = {}  # host -> why
        self.heard: dict[str, float] = {}
        self.pending: dict[str, Any] = {}  # host -> rclpy Future of its status poll
        self.next_poll = 0.0

    def _client(self, host: str):
        if host not in self.clients:
            self.clients[host] = self.node.create_client(self.srv_type, proto.service_name(host))
        return self.clients[host]

    def _request(self, request: dict) -> Any:
        req = self.srv_type.Request()
        req.names = [proto.encode({**request, "id": self.ids.next()})]
        return req

    def _future(self, host: str, request: dict):
        return self._client(host).call_async(self._request(request))

    @staticmethod
    def _answer(response) -> dict:
        """The agent's answer in a response (or a done future's)."""
        if hasattr(response, "result"):
            response = response.result()
        try:
            answer = json.loads(response.values[0].string_value)
        except (ValueError, IndexError, AttributeError, TypeError):
            answer = None
        if not isinstance(answer, dict):
            return {"ok": False, "error": "a malformed answer"}
        return answer

    def call(self, host: str, request: dict, timeout_s: float = CALL_TIMEOUT_S) -> dict | None:
        """The agent's answer, or None if it gave none within ``timeout_s`` (resent meanwhile)."""
        response = proto.call(self._client(host), self.executor, self._request(request), timeout_s)
        return None if response is None else self._answer(response)

    def wait_ready(self, hosts: list[str], timeout_s: float = READY_TIMEOUT_S) -> None:
        deadline = time.monotonic() + timeout_s
        for host in hosts:
            if not self._client(host).wait_for_service(timeout_sec=max(0.0, deadline - time.monotonic())):
                domain = os.environ.get("ROS_DOMAIN_ID")
                raise HostUnavailable(
                    f"host {host}: no 'platoon host --name {host}' answered on ROS_DOMAIN_ID={domain} "
                    f"within {timeout_s:g} s"
                )
            # discovered is not yet answered: a ping, resent until its answer comes back
            answer = self.call(host, {"op": "ping"}, max(0.0, deadline - time.monotonic()))
            if answer is None or not answer.get("ok"):
                why = "no answer to 'ping'" if answer is None else show(answer.get("error", answer))
                raise HostUnavailable(f"host {host}: its agent was discovered but {why} within {timeout_s:g} s")

    def spawn(self, host: str, ids: list[int], namespace: str, scenario_text: str) -> int:
        request = {"op": "spawn", "run": self.run_id, "vehicle_ids": ids, "namespace": namespace}
        answer = self.call(host, {**request, "scenario": scenario_text})
        if answer is None or not answer.get("ok") or type(answer.get("pid")) is not int:
            why = "no answer" if answer is None else show(answer.get("error", answer))
            raise HostUnavailable(f"host {host}: could not start vehicle(s) {ids}: {why}")
        self.procs[(host, answer["pid"])] = ids
        self.heard[host] = time.monotonic()
        return answer["pid"]

    def hosts(self) -> list[str]:
        return sorted({h for h, _ in self.procs})

    def poll(self) -> tuple[tuple[str, int], int] | None:
        """Collect answers, send the next status polls; the first vehicle process that exited with
        an error status since the last call, if any. A host silent for ``VANISHED_S`` is marked vanished."""
        self.executor.spin_once(timeout_sec=0)
        now = time.monotonic()
        for host in self.hosts():
            if host in self.vanished:
                continue
            future = self.pending.get(host)
            if future is not None and future.done():
                del self.pending[host]
                answer = self._answer(future)
                if answer.get("ok") and isinstance(answer.get("processes"), dict):
                    self.heard[host] = now
                    self._note_exits(host, answer["processes"])
            if now - self.heard[host] > VANISHED_S:
                self._vanish(host, f"no answer for {VANISHED_S:g} s")
            elif host not in self.pending and now >= self.next_poll:
                self.pending[host] = self._future(host, {"op": "status", "run": self.run_id})
        if now >= self.next_poll:
            self.next_poll = now + POLL_S
        for key, code in self.exited.items():
            if code > 0 and key not in self.reported:
                self.reported.add(key)
                return key, code
        return None

    def _vanish(self, host: str, why: str) -> None:
        self.vanished[host] = why
        ids = sorted(i for (h, _), v in self.procs.items() if h == host for i in v)
        print(
            f"[launcher] host {host} vanished ({why}): vehicle(s) {ids} fall under the fault policy",
            file=sys.stderr,
            flush=True,
        )

    def _note_exits(self, host: str, processes: dict) -> None:
        for pid_text, code in processes.items():
            try:
                key = (host, int(pid_text))
            except ValueError:
                continue
            if key in self.procs and type(code) is int and key not in self.exited:
                self.exited[key] = code

    def failure(self, key: tuple[str, int], code: int) -> str:
        host, pid = key
        ids = self.procs[key]
        return f"the process of vehicle(s) {ids} (pid {pid} on host {host}) exited with status {code} during the run"

    def stop(self) -> list[str]:
        """Tell every reachable agent to stop this run (it reaps its children); the hosts that did not confirm."""
        unconfirmed = []
        for host in self.hosts():
            if host in self.vanished:
                unconfirmed.append(host)
                continue
            # a live agent answers each poll within ms; a silent one gets a short wait
            quiet = time.monotonic() - self.heard[host] > 2 * POLL_S + 1.0
            answer = self.call(host, {"op": "stop", "run": self.run_id}, 3.0 if quiet else STOP_TIMEOUT_S)
            if answer is None:
                self._vanish(host, "no answer to 'stop'")
            if answer is None or not answer.get("ok"):
                unconfirmed.append(host)
            else:
                self._note_exits(host, answer.get("processes", {}))
        return unconfirmed

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        self.context.try_shutdown()


def start_remote(
    launch, hosts: list[str] | dict[str, list[int]], groups: list[list[int]], ns: str, text: str, progress: bool
) -> None:
    """The launcher's hook: the vehicle processes of ``groups`` started on the agents (``launch``: its ``Run``)."""
    import socket
    import uuid

    run_id = f"run-{socket.gethostname()[:20]}-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    run_id = "".join(c if c.isalnum() or c in "_.-" else "_" for c in run_id)
    launch.remote = remote = RemoteVehicles(launch.env, run_id)
    placed = place(groups, hosts)
    remote.wait_ready(sorted({h for h, _ in placed}))
    for host, ids in placed:
        if launch.signal is not None:
            return
        pid = remote.spawn(host, ids, ns, text)
        if progress:
            print(f"[launcher] vehicle(s) {ids} on host {host} (pid {pid} there)", file=sys.stderr, flush=True)
    if launch.pids_file is not None:  # for the world's kill_vehicle faults, before the pids file it waits for
        where = {vid: [host, pid] for (host, pid), ids in remote.procs.items() for vid in ids}
        target = launch.pids_file.with_name(proto.REMOTE_FILE)
        target.with_suffix(".tmp").write_text(json.dumps({"run": run_id, "placed": where}))
        target.with_suffix(".tmp").replace(target)


def stop_remote(launch) -> None:
    """Every agent told to stop the run's processes; the hosts that did not confirm are named."""
    remote = launch.remote
    try:
        unconfirmed = remote.stop()
        for host in unconfirmed:
            print(
                f"[launcher] host {host} did not confirm that its vehicle processes stopped "
                f"({remote.vanished.get(host, 'no answer')}); an agent still there stops them when the run's lease "
                f"runs out, and they die with a killed agent",
                file=sys.stderr,
                flush=True,
            )
    finally:
        remote.close()
