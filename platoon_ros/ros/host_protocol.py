"""The request language between ``platoon run --hosts`` and a ``platoon host`` agent.

A request is one JSON object carried as the single string of an ``rcl_interfaces/srv/GetParameters``
request (``names[0]``); the answer is one JSON object in ``values[0].string_value``. That service
type ships with rclpy's wheels, so the agent needs no interface package of its own.

A request comes from the network: :func:`parse` is total (any text gives a request or a
:class:`Refused`, one line) and strict (known operations and keys only, bounded sizes, exact
types). Nothing in a request names a program, a path or an argument the agent passes through: the
agent starts only ``python -m platoon_ros.ros.vehicle_node`` with vehicle ids and a namespace that
passed these checks, and the scenario as a file it writes itself.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass

from platoon_ros.errors import InputError, show

# The agent's service: /platoon_host/<name>, a name of letters, digits and '_' (a ROS name token).
SERVICE_PREFIX = "/platoon_host/"
NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]{0,62}")
RUN_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")  # also a directory name: never "." or ".."
MAX_REQUEST_CHARS = 1 << 20  # a scenario is at most untrusted.MAX_FILE_BYTES; this bounds the envelope
MAX_SCENARIO_CHARS = (1 << 20) - 4096
MAX_VEHICLE_ID = 1000  # scenario.MAX_VEHICLES
OPS = {
    "spawn": {"op", "run", "vehicle_ids", "namespace", "scenario"},
    "status": {"op", "run"},
    "stop": {"op", "run"},
    "kill": {"op", "run", "pid"},  # a kill_vehicle fault: the world asks for one of the run's processes
}
MAX_PID = 1 << 22  # the kernel's pid_max limit
# Beside the launcher's pids file: {"run": RUN_ID, "placed": {VEHICLE_ID: [HOST, PID]}}, written by
# ``hosts.start_remote`` before the pids file, read by the world (its kill_vehicle faults of remote vehicles).
REMOTE_FILE = "remote.json"


class Refused(InputError):
    """A request the agent refuses; ``str(err)`` is one line (sent back, counted, logged)."""


@dataclass(frozen=True)
class Request:
    op: str
    run: str
    vehicle_ids: tuple[int, ...] = ()
    namespace: str = "/"
    scenario: str = ""
    pid: int = 0


def service_name(host: str) -> str:
    """The agent ``host``'s service, or InputError if the name is not a valid host name."""
    if not isinstance(host, str) or not NAME.fullmatch(host):
        raise InputError(
            f"host name {show(host)}: must be a letter then up to 62 letters, digits or '_' (e.g. car_pc_1)"
        )
    return SERVICE_PREFIX + host


def encode(request: dict) -> str:
    return json.dumps(request, separators=(",", ":"))


def parse(text: object) -> Request:
    """One request from the wire, checked; :class:`Refused` (one line) if it is not one."""
    from platoon_ros.ros.interface import namespace_of, namespace_problem

    if not isinstance(text, str):
        raise Refused("the request is not a string")
    if len(text) > MAX_REQUEST_CHARS:
        raise Refused(f"the request has {len(text)} characters, over the limit of {MAX_REQUEST_CHARS}")
    try:
        obj = json.loads(text)
    except (ValueError, RecursionError):
        raise Refused(f"the request is not JSON: {show(text)}") from None
    if not isinstance(obj, dict):
        raise Refused(f"the request is not a JSON object: {show(text)}")
    op = obj.get("op")
    if not isinstance(op, str) or op not in OPS:
        raise Refused(f"op {show(op)}: must be one of {', '.join(OPS)}")
    extra = sorted(set(obj) - OPS[op])
    missing = sorted(OPS[op] - set(obj))
    if extra or missing:
        raise Refused(f"op {op}: " + (f"unknown key(s) {show(extra)}" if extra else f"missing key(s) {missing}"))
    run = obj["run"]
    if not isinstance(run, str) or not RUN_ID.fullmatch(run):
        raise Refused(f"run {show(run)}: must be a letter or digit, then up to 63 letters, digits, '_', '.' or '-'")
    if op == "kill":
        pid = obj["pid"]
        if type(pid) is not int or not 1 <= pid <= MAX_PID:
            raise Refused(f"pid {show(pid)}: must be an integer in 1..{MAX_PID}")
        return Request(op, run, pid=pid)
    if op != "spawn":
        return Request(op, run)
    ids = obj["vehicle_ids"]
    if (
        not isinstance(ids, list)
        or not 1 <= len(ids) <= MAX_VEHICLE_ID
        or not all(type(i) is int and 1 <= i <= MAX_VEHICLE_ID for i in ids)
        or len(set(ids)) != len(ids)
    ):
        raise Refused(f"vehicle_ids {show(ids)}: must be a non-empty list of distinct integers in 1..{MAX_VEHICLE_ID}")
    ns = obj["namespace"]
    if not isinstance(ns, str) or len(ns) > 256:
        raise Refused(f"namespace {show(ns)}: bad")
    if problem := namespace_problem(ns):
        raise Refused(f"namespace {show(ns)}: {problem}")
    scenario = obj["scenario"]
    if not isinstance(scenario, str) or not 0 < len(scenario) <= MAX_SCENARIO_CHARS:
        raise Refused(f"scenario: must be the resolved scenario's YAML text, 1..{MAX_SCENARIO_CHARS} characters")
    from platoon_ros.untrusted import load_yaml

    try:
        loaded = load_yaml(scenario, "scenario")
    except InputError as err:
        raise Refused(str(err)) from None
    if not isinstance(loaded, dict):
        raise Refused("scenario: not a YAML mapping")
    return Request(op, run, tuple(ids), namespace_of(ns), scenario)
