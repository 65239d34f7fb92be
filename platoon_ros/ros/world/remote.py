"""The world's side of a run placed with ``platoon run --hosts``: its ``kill_vehicle`` faults of
vehicles that run on another machine, asked of the ``platoon host`` agent that started them.

The launcher writes ``host_protocol.REMOTE_FILE`` beside its pids file ({vehicle id: [host, pid]}
and the run id); :func:`read_remote` reads it (a file of our own launcher, still checked: a bad
one gives no remote vehicles). :class:`HostClient` is a node of its own in the world's context
with its own executor, so a call never takes a message meant for the step loop.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from platoon_ros.ros import host_protocol as proto

CALL_MARGIN_S = 5.0  # the agent answers once the process is reaped (host_agent.KILL_WAIT_S at most)


def read_remote(pids_file: str) -> tuple[str, dict[int, tuple[str, int]]]:
    """(run id, {vehicle id: (host, pid)}) from the file beside ``pids_file``; ("", {}) without one."""
    try:
        doc = json.loads(Path(pids_file).with_name(proto.REMOTE_FILE).read_text())
        run, placed = doc["run"], doc["placed"]
        out = {int(vid): (str(host), int(pid)) for vid, (host, pid) in placed.items()}
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return "", {}
    return (run, out) if isinstance(run, str) and proto.RUN_ID.fullmatch(run) else ("", {})


class HostClient:
    """Calls to the agents of one run (``kill`` only)."""

    def __init__(self, context: Any, run: str):
        import rclpy
        from rcl_interfaces.srv import GetParameters
        from rclpy.executors import SingleThreadedExecutor

        self.run = run
        self.srv_type = GetParameters
        self.node = rclpy.create_node(f"world_host_client_{os.getpid()}", context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.clients: dict[str, Any] = {}
        self.ids = proto.RequestIds()

    def client(self, host: str) -> Any:
        """The client of ``host``'s agent, created early so that discovery is done by the fault's step."""
        if host not in self.clients:
            self.clients[host] = self.node.create_client(self.srv_type, proto.service_name(host))
        return self.clients[host]

    def kill(self, host: str, pid: int, wait_s: float) -> tuple[bool, str]:
        """Ask ``host``'s agent to SIGKILL ``pid`` and reap it: (gone, how, for the event's detail)."""
        client = self.client(host)
        if not client.wait_for_service(timeout_sec=wait_s):
            return False, f"host {host}'s agent did not answer within {wait_s:g} s"
        request = self.srv_type.Request()
        request.names = [proto.encode({"op": "kill", "id": self.ids.next(), "run": self.run, "pid": pid})]
        response = proto.call(client, self.executor, request, wait_s + CALL_MARGIN_S)
        if response is None:
            return False, f"host {host}'s agent did not answer the kill within {wait_s + CALL_MARGIN_S:g} s"
        try:
            answer = json.loads(response.values[0].string_value)
        except (ValueError, IndexError, AttributeError, TypeError):
            answer = None
        if not isinstance(answer, dict) or not answer.get("ok"):
            why = answer.get("error") if isinstance(answer, dict) else "a malformed answer"
            return False, f"host {host}'s agent refused: {str(why)[:200]}"
        status = answer.get("status")
        if type(status) is not int:
            return False, f"process {pid} on host {host} sent SIGKILL by its agent but still there"
        return True, f"process {pid} on host {host} killed by its agent (exit status {status})"

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
