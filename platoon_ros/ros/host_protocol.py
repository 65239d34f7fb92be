"""The request language between ``platoon run --hosts`` and a ``platoon host`` agent.

A request is one JSON object carried as the single string of an ``rcl_interfaces/srv/GetParameters``
request (``names[0]``); the answer is one JSON object in ``values[0].string_value``. That service
type ships with rclpy's wheels, so the agent needs no interface package of its own.

A request comes from the network: :func:`parse` is total (any text gives a request or a
:class:`Refused`, one line) and strict (known operations and keys only, bounded sizes, exact
types). Nothing in a request names a program, a path or an argument the agent passes through: the
agent starts only ``python -m platoon_ros.ros.vehicle_node`` with vehicle ids and a namespace that
passed these checks, and the scenario as a file it writes itself.

Every request carries an ``id`` of the requester's choosing. A ROS 2 service may answer before it
has matched the client's response reader, and that answer is lost; so :func:`call` sends the same
request again every ``RESEND_S`` until one is answered or its deadline passes, and the agent
answers a repeated id from its cache of answers, without doing the request again (a resent
``spawn`` starts no second process, a resent refusal is counted once).
"""

from __future__ import annotations

import itertools
import json
import re
import secrets
import time
from dataclasses import dataclass
from typing import Any

from platoon_ros.errors import InputError, show

# The agent's service: /platoon_host/<name>, a name of letters, digits and '_' (a ROS name token).
SERVICE_PREFIX = "/platoon_host/"
NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]{0,62}")
RUN_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")  # also a directory name: never "." or ".."
MAX_REQUEST_CHARS = 1 << 20  # a scenario is at most untrusted.MAX_FILE_BYTES; this bounds the envelope
MAX_SCENARIO_CHARS = (1 << 20) - 4096
MAX_VEHICLE_ID = 1000  # scenario.MAX_VEHICLES
REQUEST_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.:-]{0,63}")
OPS = {
    "ping": {"op", "id"},  # answered {"ok": true, "host": NAME}: the service answers this client
    "spawn": {"op", "id", "run", "vehicle_ids", "namespace", "scenario"},
    "status": {"op", "id", "run"},
    "stop": {"op", "id", "run"},
    "kill": {"op", "id", "run", "pid"},  # a kill_vehicle fault: the world asks for one of the run's processes
}
RESEND_S = 1.0  # a request not answered within this is sent again (same id)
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
    id: str = ""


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
    rid = obj["id"]
    if not isinstance(rid, str) or not REQUEST_ID.fullmatch(rid):
        raise Refused(f"id {show(rid)}: must be a letter or digit, then up to 63 letters, digits, '_', '.', ':' or '-'")
    if op == "ping":
        return Request(op, "", id=rid)
    run = obj["run"]
    if not isinstance(run, str) or not RUN_ID.fullmatch(run):
        raise Refused(f"run {show(run)}: must be a letter or digit, then up to 63 letters, digits, '_', '.' or '-'")
    if op == "kill":
        pid = obj["pid"]
        if type(pid) is not int or not 1 <= pid <= MAX_PID:
            raise Refused(f"pid {show(pid)}: must be an integer in 1..{MAX_PID}")
        return Request(op, run, pid=pid, id=rid)
    if op != "spawn":
        return Request(op, run, id=rid)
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
    return Request(op, run, tuple(ids), namespace_of(ns), scenario, id=rid)


def request_id(text: object) -> str | None:
    """The id of a request, read leniently (also from a request :func:`parse` refuses), or None
    if it has no valid one: the key of the agent's cache of answers."""
    if not isinstance(text, str) or len(text) > MAX_REQUEST_CHARS:
        return None
    try:
        obj = json.loads(text)
    except (ValueError, RecursionError):
        return None
    rid = obj.get("id") if isinstance(obj, dict) else None
    return rid if isinstance(rid, str) and REQUEST_ID.fullmatch(rid) else None


class RequestIds:
    """Request ids unique to one requester: a random prefix and a counter."""

    def __init__(self) -> None:
        self.prefix = secrets.token_hex(8)
        self.count = itertools.count(1)

    def next(self) -> str:
        return f"{self.prefix}-{next(self.count)}"


def call(client: Any, executor: Any, request: Any, timeout_s: float, resend_s: float = RESEND_S) -> Any:
    """The response to ``request`` (an rclpy service request with an id), sent again every
    ``resend_s`` until one of the copies is answered; None after ``timeout_s``. ``client``: an
    rclpy Client, ``executor``: the executor spinning its node."""
    deadline = time.monotonic() + timeout_s
    futures: list[Any] = []
    try:
        while True:
            futures.append(client.call_async(request))
            resend = min(deadline, time.monotonic() + resend_s)
            while (now := time.monotonic()) < resend:
                done = next((f for f in futures if f.done()), None)
                if done is not None:
                    return done.result()
                executor.spin_once(timeout_sec=min(0.05, resend - now))
            done = next((f for f in futures if f.done()), None)
            if done is not None:
                return done.result()
            if time.monotonic() >= deadline:
                return None
    finally:
        for f in futures:
            if not f.done():
                client.remove_pending_request(f)
