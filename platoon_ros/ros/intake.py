"""What a vehicle node takes from the network, and from whom (docs/design/network-input.md).

Every input of a vehicle (its ego state, the broadcasts it listens to) is published by the
world node: the world *is* the channel. :func:`bind_world` finds, in the ROS graph, the one
participant that publishes all of a vehicle's input topics from a node named ``world`` and
binds each topic to that publisher's gid; a copy from any other writer is refused.

:class:`SenderBook` keeps, per sender gid, a token bucket over the copies the vehicle refuses
from it: while it has tokens, a refusal is reported one by one; beyond it, refusals are only
counted and reported once per window as ``flood``. Its memory is bounded (``MAX_SENDERS``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from platoon_ros.ros import wire
from platoon_ros.untrusted import show

WORLD_NODE = "world"
UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"  # rmw's name for an endpoint whose node discovery has not named yet
PREFIX = 12  # bytes of a Fast DDS gid naming its participant (the rest names the endpoint)
# Copies taken from one subscription per wake-up: an attacker filling one topic cannot keep
# the loop from the ego state and the other links for longer than this many takes.
MAX_TAKE = 64
# Per sender: refused copies reported one by one, at most RATE per second after a burst of BURST;
# beyond, counted and reported as 'flood' once per WINDOW_S.
RATE, BURST, WINDOW_S = 50.0, 100.0, 1.0
MAX_SENDERS = 64  # tracked gids; any further ones share one entry (b"")
NAME_WAIT_S = 1.0  # a foreign sender's report waits this long for discovery to name its node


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
        out = [s for s in self.senders.values() if s.refused and not s.foreign_reported
               and (final or s.name != UNKNOWN_NODE or now - s.first_seen >= NAME_WAIT_S)]
        for s in out:
            s.foreign_reported = True
        return out


def endpoints(node, topic: str) -> list[tuple[bytes, str]]:
    """(gid, node name with namespace) of every publisher the graph knows on ``topic``."""
    out = []
    for e in node.get_publishers_info_by_topic(topic):
        name = e.node_name
        if name != UNKNOWN_NODE:
            name = f"{e.node_namespace.rstrip('/')}/{name}"
        out.append((bytes(e.endpoint_gid), name))
    return out


def bind_world(node, topics: dict[int, str]) -> tuple[bytes | None, dict[int, bytes]]:
    """(the world's participant prefix, {key: the world's publisher gid on topics[key]}), or
    (None, {}) while no single participant publishes every topic from a node named
    ``/world`` (not yet discovered, or two candidates: then the vehicle never starts and the
    world's graph timeout names it)."""
    found = {k: endpoints(node, t) for k, t in topics.items()}
    world = "/" + WORLD_NODE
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


def describe(data) -> str:
    """A short, safe description of a copy's content for a report."""
    got = wire.read_vehicle_state(data)
    if got is None:
        return f"{len(data)} bytes that are not a VehicleState ({show(bytes(data[:16]))})"
    stamp_ns, vid, x, v, _a, step, _last = got
    return f"vehicle_id {vid}, step {show(step)}, stamp {stamp_ns / 1e9:.6g} s, x {x:.6g}, v {v:.6g}"
