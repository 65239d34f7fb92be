"""What a vehicle node takes from the network, and from whom (docs/design/network-input.md).

Every input of a vehicle (its ego state, the broadcasts it listens to) is published by the
world node: the world *is* the channel. :func:`bind_world` finds, in the ROS graph, the one
participant that publishes all of a vehicle's input topics from a node named ``world`` and
binds each topic to that publisher's gid; a copy from any other writer is refused.

:class:`SenderBook` keeps, per sender gid, a token bucket over the copies the vehicle refuses
from it: while it has tokens, a refusal is reported one by one; beyond it, refusals are only
counted and reported once per window as ``flood``. Its memory is bounded (``MAX_SENDERS``).

:class:`GuardedInputs` is the controller's intake (``vehicle_node.VehicleController``): it
takes at most ``MAX_TAKE`` copies of one subscription per wake-up, refuses what is not the
world's before decoding it, and reports refusals; :func:`scenario_from_world` takes the
scenario only from the world, through the bounded YAML loader.
"""

from __future__ import annotations

import re
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from platoon_ros.model.faults import FAULT, REACTION
from platoon_ros.ros import qos, wire
from platoon_ros.ros.interface import (  # noqa: F401 (vehicle_node re-exports)
    SCENARIO_TOPIC,
    UNKNOWN_NODE,
    WORLD_NODE,
    ego_topic,
    position_topic,
    sensed_topic,
    world_name,
)
from platoon_ros.ros.runtime import POLL_NS, Waiter
from platoon_ros.untrusted import show

PREFIX = 12  # bytes of a Fast DDS gid naming its participant (the rest names the endpoint)
# Copies taken from one subscription per wake-up: an attacker filling one topic cannot keep
# the loop from the ego state and the other links for longer than this many takes.
MAX_TAKE = 64
# Per sender: refused copies reported one by one, at most RATE per second after a burst of BURST;
# beyond, counted and reported as 'flood' once per WINDOW_S.
RATE, BURST, WINDOW_S = 50.0, 100.0, 1.0
MAX_SENDERS = 64  # tracked gids; any further ones share one entry (b"")
NAME_WAIT_S = 1.0  # a foreign sender's report waits this long for discovery to name its node
# The vehicle's readers keep every sample until taken (KEEP_ALL; history is not matched
# against the writers'): when forged copies fill a reader, DDS refuses further samples and the
# world's reliable writer resends its own, instead of the reader dropping its oldest sample,
# which may be the world's (a lost slot would stall lockstep).
INPUT_EGO = QoSProfile(
    history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)
INPUT_BROADCAST = INPUT_EGO
MAX_PARKED = 64  # lockstep copies one slot ahead kept per sender (a slot of a faulty channel has few)
TICK_S = 0.1  # how often the loop reports floods and foreign senders whose name discovery gave late


@dataclass
class Sender:
    gid: bytes
    topic: str
    t: float
    tokens: float = BURST
    refused: int = 0
    flooded: int = 0  # refused beyond the rate, since the last 'flood' report
    window_end: float = 0.0
    foreign_reported: bool = False
    first: str = ""  # what its first refused copy was
    first_seen: float = 0.0
    name: str = UNKNOWN_NODE


@dataclass
class SenderBook:
    senders: dict = field(default_factory=dict)

    def get(self, gid: bytes, topic: str, now: float) -> Sender:
        s = self.senders.get(gid)
        if s is None:
            if len(self.senders) >= MAX_SENDERS:
                gid = b""  # bounded bookkeeping: the rest are pooled
                s = self.senders.get(gid)
            if s is None:
                s = self.senders[gid] = Sender(gid, topic, now, window_end=now + WINDOW_S, first_seen=now)
        return s

    @staticmethod
    def admit(s: Sender, now: float) -> bool:
        """One refused copy of sender s: True if it may be reported on its own (a token), else
        it is counted as flood."""
        s.refused += 1
        s.tokens = min(BURST, s.tokens + (now - s.t) * RATE)
        s.t = now
        if s.tokens >= 1.0:
            s.tokens -= 1.0
            return True
        s.flooded += 1
        return False

    def due(self, now: float) -> list[tuple[Sender, int]]:
        """Senders whose window ended with copies over the rate: (sender, count), counts reset."""
        out = []
        for s in self.senders.values():
            if now >= s.window_end:
                if s.flooded:
                    out.append((s, s.flooded))
                    s.flooded = 0
                s.window_end = now + WINDOW_S
        return out

    def pending_foreign(self, now: float, final: bool) -> list[Sender]:
        """Foreign senders not reported yet whose node name is known, or that waited NAME_WAIT_S
        (``final``: all of them, the vehicle is finishing)."""
        out = [
            s
            for s in self.senders.values()
            if s.refused
            and not s.foreign_reported
            and (final or s.name != UNKNOWN_NODE or now - s.first_seen >= NAME_WAIT_S)
        ]
        for s in out:
            s.foreign_reported = True
        return out


def endpoints(node: Any, topic: str) -> list[tuple[bytes, str]]:
    """(gid, node name with namespace) of every publisher the graph knows on ``topic``."""
    out = []
    for e in node.get_publishers_info_by_topic(topic):
        name = e.node_name
        if name != UNKNOWN_NODE:
            name = f"{e.node_namespace.rstrip('/')}/{name}"
        out.append((bytes(e.endpoint_gid), name))
    return out


def bind_world(node: Any, topics: dict[int, str]) -> tuple[bytes | None, dict[int, bytes]]:
    """(the world's participant prefix, {key: the world's publisher gid on topics[key]}), or
    (None, {}) while no single participant publishes every topic from a node named
    ``/world`` (not yet discovered, or two candidates: then the vehicle never starts and the
    world's graph timeout names it)."""
    found = {k: endpoints(node, t) for k, t in topics.items()}
    world = world_name(node.get_namespace())
    prefixes = None
    for eps in found.values():
        mine = {g[:PREFIX] for g, name in eps if name == world}
        prefixes = mine if prefixes is None else prefixes & mine
    if not prefixes or len(prefixes) != 1:
        return None, {}
    (prefix,) = prefixes
    gids = {}
    for k, eps in found.items():
        own = [g for g, name in eps if name == world and g[:PREFIX] == prefix]
        if len(own) != 1:
            return None, {}
        gids[k] = own[0]
    return prefix, gids


def describe(data: Any) -> str:
    """A short, safe description of a copy's content for a report."""
    got = wire.read_vehicle_state(data)
    if got is None:
        return f"{len(data)} bytes that are not a VehicleState ({show(bytes(data[:16]))})"
    stamp_ns, vid, x, v, _a, _u, step, _last = got
    return f"vehicle_id {vid}, step {show(step)}, stamp {stamp_ns / 1e9:.6g} s, x {x:.6g}, v {v:.6g}"


def _sender_of(topic: str) -> int:
    """k of [/namespace]/vehicle_<k>/position; 0 for an ego state topic."""
    m = re.fullmatch(r"(?:.*/)?vehicle_(\d+)/position", topic)
    return int(m.group(1)) if m else 0


class GuardedInputs:
    """The intake half of ``vehicle_node.VehicleController``: who may publish its inputs, what
    is refused, and how refusals are reported (it uses the controller's node, ids, receivers)."""

    # set up by VehicleController (annotations only, for the type checker)
    node: Any  # rclpy.node.Node (no type information)
    vehicle_id: int
    input_subs: dict[int, Any]
    book: SenderBook
    refused: Counter[str]
    next_step: int
    next_tick: float
    world_prefix: bytes | None
    world_gid: dict[int, bytes]
    _take_plans: dict[int, tuple[Any, bytes | None, list[int] | None, Any, Any, Any]]
    on_input: Callable[[int, Any], None]
    on_ego: Callable[[Any], None]
    on_sensed: Callable[[Any], None]
    report: Callable[[int, int, str, float, str], None]
    log: Any  # the node's rclpy logger
    parked: dict[int, list[Any]]  # sender -> lockstep copies one slot ahead (_park)

    def topic_of(self, k: int) -> str:
        """The resolved name (in the node's namespace) of input k (0: the ego state, -1: sensed)."""
        return self.node.resolve_topic_name(self._relative(k))

    def _relative(self, k: int) -> str:
        if k > 0:
            return position_topic(k)
        return ego_topic(self.vehicle_id) if k == 0 else sensed_topic(self.vehicle_id)

    def bind(self) -> bool:
        """Bind every input topic to the world's publisher; False while the graph cannot tell it."""
        topics = {0: ego_topic(self.vehicle_id), **{k: position_topic(k) for k in self.input_subs}}
        if getattr(self, "sensor", None) is not None:  # world.engine sumo with traffic
            topics[-1] = self._relative(-1)
        self.world_prefix, self.world_gid = bind_world(self.node, topics)
        return self.world_prefix is not None

    def take(self, sub: Any, k: int) -> bool:
        """Up to ``MAX_TAKE`` copies of one input (k: sender k, 0: the ego state), each
        checked for its publisher first; True if more may be waiting."""
        # what a take needs, looked up once per subscription and binding: the world's gid as
        # rclpy hands it (a list, so a copy's is compared without a copy), the bound take
        world = self.world_gid.get(k)
        plan = self._take_plans.get(k)
        if plan is None or plan[0] is not sub or plan[1] is not world:
            use = self.on_input if k > 0 else self.on_ego if k == 0 else self.on_sensed
            raw_gid = None if world is None else list(world)
            plan = self._take_plans[k] = (sub, world, raw_gid, sub.handle.take_message, sub.msg_type, use)
        _sub, world, world_raw, take_message, msg_type, use = plan
        for _ in range(MAX_TAKE):
            got = take_message(msg_type, True)
            if got is None:
                return False
            data, info = got
            raw = info["publisher_gid"]["data"]
            if raw != world_raw and (gid := bytes(raw)) != world:
                if not self._late_bind(k, gid):
                    self.foreign(k, gid, data)
                    continue
                world, world_raw = gid, list(gid)
            if k > 0:
                use(k, data)  # type: ignore[call-arg]
            else:
                use(data)  # type: ignore[call-arg]
        return True

    def _late_bind(self, k: int, gid: bytes) -> bool:
        """A topic subscribed mid-run (a degraded follower's predecessor): bound at its first copy
        from the world's participant that the graph names /world."""
        if k in self.world_gid or gid[:PREFIX] != self.world_prefix:
            return False
        if (gid, world_name(self.node.get_namespace())) not in endpoints(self.node, self.topic_of(k)):
            return False
        self.world_gid[k] = gid
        return True

    def foreign(self, k: int, gid: bytes, data: Any) -> None:
        """A copy from a publisher that is not the world's: refused; reported once per sender
        (when discovery names its node, or after NAME_WAIT_S), floods counted."""
        now = time.monotonic()
        self.refused["foreign"] += 1
        s = self.book.get(gid, self.topic_of(k), now)
        if not s.refused:
            s.first = describe(data)
        if self.book.admit(s, now) and not s.foreign_reported and s.name == UNKNOWN_NODE:
            s.name = next((name for g, name in endpoints(self.node, s.topic) if g == gid), s.name)
            if s.name != UNKNOWN_NODE:
                s.foreign_reported = True
                self._report_foreign(s)

    def _report_foreign(self, s: Sender) -> None:
        who = "unknown node" if s.name == UNKNOWN_NODE else s.name
        detail = (
            f"vehicle {self.vehicle_id} refuses copies on {s.topic} from a publisher that is not the "
            f"world's ({who}, gid {s.gid.hex()}); its first: {s.first}"
        )
        self.log.warning(detail)
        self.report(self.next_step, FAULT, "foreign_broadcast", float(_sender_of(s.topic)), detail)

    def _park(self, k: int, data: Any) -> bool:
        """Keep a lockstep copy one slot past :meth:`slot_limit` until the limit reaches it. Only a
        (re)started vehicle sees one: the ego topic's history hands it the step before the world's
        current one, the broadcast history already holds the current slot, and its ego state comes
        next. Refused, that copy was lost, the vehicle never answered the step and was killed for a
        stall (the rejected x6 of the supervise tests). At most MAX_PARKED a sender."""
        copies = self.parked.setdefault(k, [])
        if len(copies) >= MAX_PARKED:
            return False
        copies.append(data)
        return True

    def _unpark(self) -> None:
        """The parked copies, judged again in the order they came (the limit has grown)."""
        parked, self.parked = self.parked, {}
        for k, copies in parked.items():
            for data in copies:
                self.on_input(k, data)

    def refuse(self, k: int, reason: str, what: str) -> None:
        """A copy from the world's publisher that cannot be used (it does not decode, names another
        vehicle, or a slot the run cannot be at): it changes nothing; reported (rate-limited)."""
        self.refused[reason] += 1
        self.rejected_report(k, f"vehicle {self.vehicle_id} refused a copy on {self.topic_of(k)}: {reason} ({what})")

    def rejected_report(self, k: int, detail: str, slot: int | None = None) -> None:
        now = time.monotonic()
        s = self.book.get(self.world_gid.get(k, b"world"), self.topic_of(k), now)
        s.name, s.foreign_reported = world_name(self.node.get_namespace()), True  # the world's: not foreign
        if self.book.admit(s, now):
            self.log.warning(detail)
            self.report(self.next_step if slot is None else slot, REACTION, "rejected", float(k), detail)

    def tick(self, final: bool = False) -> None:
        """Floods over the last window and foreign senders named late, as events."""
        now = time.monotonic()
        if now < self.next_tick and not final:
            return
        self.next_tick = now + TICK_S
        for s in self.book.pending_foreign(now, final):
            if s.name == UNKNOWN_NODE:  # one more look: discovery may know it by now
                s.name = next((name for g, name in endpoints(self.node, s.topic) if g == s.gid), s.name)
            self._report_foreign(s)
        for s, count in self.book.due(now + (WINDOW_S if final else 0.0)):
            who = "unknown node" if s.name == UNKNOWN_NODE else s.name
            detail = (
                f"vehicle {self.vehicle_id}: {count} refused copies on {s.topic} from {who} (gid "
                f"{s.gid.hex() or 'pooled senders'}) over {RATE:g}/s, not reported one by one"
            )
            self.log.warning(detail)
            self.report(self.next_step, FAULT, "flood", float(count), detail)


def _publisher_name(node: Any, topic: str, gid: bytes, deadline: float) -> str:
    """The node name of publisher gid on topic, once discovery has named it (until deadline)."""
    while True:
        name = next((n for g, n in endpoints(node, topic) if g == gid), UNKNOWN_NODE)
        if name != UNKNOWN_NODE or time.monotonic() > deadline:
            return name
        time.sleep(0.01)  # discovery names it within milliseconds; nothing to wait on instead


def scenario_from_world(node: Any, stop: Any, usage_error: Any, timeout_s: float = 30.0) -> dict[str, Any]:
    """The resolved scenario the world latches on world/scenario: only from the node named
    world in this node's namespace, parsed with the bounded YAML loader (anything else is bad input)."""
    from std_msgs.msg import String

    from platoon_ros.errors import InputError
    from platoon_ros.untrusted import load_yaml

    sub = node.create_subscription(String, SCENARIO_TOPIC, lambda _m: None, qos.LATCHED)
    topic, world = sub.topic_name, world_name(node.get_namespace())
    waiter = Waiter(node.context, [sub])
    deadline = time.monotonic() + timeout_s
    try:
        while not stop.stopped and time.monotonic() < deadline:
            for s in waiter.wait(POLL_NS):
                while (got := s.handle.take_message(s.msg_type, False)) is not None:
                    msg, info = got
                    gid = bytes(info["publisher_gid"]["data"])
                    if _publisher_name(node, topic, gid, deadline) != world:
                        continue  # not the world's
                    try:
                        scenario = load_yaml(msg.data, topic)
                    except InputError as err:
                        raise usage_error(str(err)) from None
                    if not isinstance(scenario, dict):
                        raise usage_error(f"{topic}: not a scenario mapping")
                    return scenario
        raise usage_error(f"no scenario_file given and none on {topic} within {timeout_s:.0f} s")
    finally:
        node.destroy_subscription(sub)
