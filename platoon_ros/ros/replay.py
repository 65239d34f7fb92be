"""Replay a bag into a live ROS 2 graph, like ``ros2 bag play``: raw bytes, recorded timing.

Each recorded message is published as its serialized bytes (``Publisher.publish(bytes)``),
never deserialized, when the playback clock (:class:`platoon_ros.ros.replay_control.PlayClock`:
bag time from the first message, or from ``start_offset`` seconds after it, at ``rate``, frozen
while paused) reaches its log time. Topics that were recorded transient-local are republished
transient-local, so a late subscriber still gets ``/world/scenario``; with ``start_offset``, the
last message of each such topic before the offset is published at the start. ``remap`` renames
topics (exact names). ``clock_hz`` publishes ``/clock`` (rosgraph_msgs/Clock) with the playback
clock's bag time at that rate, for nodes on ``use_sim_time``; a bag that has ``/clock`` (every
run bag) has its recorded ``/clock`` replayed instead.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from platoon_ros import codec
from platoon_ros.bag import CLOCK_TOPIC, BagError, iter_raw, mcap_files
from platoon_ros.errors import InputError
from platoon_ros.ros.replay_control import Keyboard, PauseServices, PlayClock
from platoon_ros.untrusted import load_yaml

PUBLISHER_DEPTH = 1000


@dataclass
class ReplayOptions:
    bag: Path
    rate: float = 1.0
    topics: list[str] | None = None
    loop: bool = False
    clock_hz: float | None = None  # publish /clock at this rate (None: not)
    remap: dict[str, str] = field(default_factory=dict)  # recorded topic -> published topic
    start_offset: float = 0.0  # seconds of bag time skipped at the start
    wait_subscribers: int = 0  # before the first message, wait until every publisher has this many
    wait_timeout: float = 30.0
    log: TextIO = field(default=sys.stdout)


@dataclass(frozen=True)
class RecordedTopic:
    name: str
    msgtype: str
    latched: bool
    best_effort: bool


def recorded_topics(bag: Path) -> dict[str, RecordedTopic]:
    """The bag's topics with their type and the QoS they were recorded with (from the MCAP channels
    of every file of a split bag)."""
    schemas: dict[int, str] = {}
    out: dict[str, RecordedTopic] = {}
    for file in mcap_files(bag):
        _channels_of(file, schemas, out)
    return out


def _channels_of(file: Path, schemas: dict[int, str], out: dict[str, RecordedTopic]) -> None:
    from mcap.records import Channel, Schema
    from mcap.stream_reader import StreamReader

    schemas.clear()  # a split bag's files number their schemas each on their own
    with open(file, "rb") as stream:
        try:
            for record in StreamReader(stream, skip_magic=False).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record.name
                elif isinstance(record, Channel) and record.topic not in out:
                    try:  # a bag's metadata is input: bounded parsing, and a bad one means "defaults"
                        qos = load_yaml(
                            record.metadata.get("offered_qos_profiles", "") or "[]",
                            "offered_qos_profiles",
                            max_bytes=65536,
                        ) or [{}]
                    except InputError:
                        qos = [{}]
                    first = qos[0] if isinstance(qos, list) and qos and isinstance(qos[0], dict) else {}
                    out[record.topic] = RecordedTopic(
                        record.topic,
                        schemas.get(record.schema_id, ""),
                        first.get("durability") == "transient_local",
                        first.get("reliability") == "best_effort",
                    )
        except Exception:  # a file cut short: the channels seen so far
            pass


def _message_class(msgtype: str):
    import importlib

    pkg, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


def _profile(topic: RecordedTopic):
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=1 if topic.latched else PUBLISHER_DEPTH,
        reliability=ReliabilityPolicy.BEST_EFFORT if topic.best_effort else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if topic.latched else DurabilityPolicy.VOLATILE,
    )


class Player:
    """Publishers for a bag's topics and the loop that publishes them on time."""

    def __init__(self, node, options: ReplayOptions):
        self.node = node
        self.options = options
        self.stopping = False
        topics = recorded_topics(options.bag)
        if not topics:
            raise BagError(f"bag {str(options.bag)!r}: no topics")
        unknown = [t for t in [*(options.topics or ()), *options.remap] if t not in topics]
        if unknown:
            raise BagError(f"{', '.join(unknown)} not in the bag (it has {', '.join(topics)})")
        self.recorded_clock = options.clock_hz is not None and CLOCK_TOPIC in topics
        if options.topics:
            chosen = set(options.topics) | ({CLOCK_TOPIC} if self.recorded_clock else set())
            topics = {t: topics[t] for t in topics if t in chosen}
        self.topics = topics
        self.publishers = {}
        for t in topics.values():
            try:
                cls = _message_class(t.msgtype)
            except (ImportError, AttributeError, ValueError):
                raise BagError(f"topic {t.name}: message type {t.msgtype!r} is not installed here") from None
            self.publishers[t.name] = node.create_publisher(cls, options.remap.get(t.name, t.name), _profile(t))
        self.clock_publisher: Any = None  # an rclpy publisher of /clock, with --clock
        self._next_tick = 0.0  # monotonic time of the next /clock tick
        if options.clock_hz is not None and not self.recorded_clock:
            from rosgraph_msgs.msg import Clock

            self.clock_publisher = node.create_publisher(Clock, CLOCK_TOPIC, 10)
        self.clock = PlayClock(options.rate)
        self.services = PauseServices(node, self.clock, options.log)
        self.keyboard = Keyboard(self.clock, options.log)
        self.published = 0
        self.truncated_noted = False

    def wait_for_subscribers(self, executor) -> bool:
        want = self.options.wait_subscribers
        if want <= 0:
            return True
        deadline = time.monotonic() + self.options.wait_timeout
        while not self.stopping and time.monotonic() < deadline:
            if all(p.get_subscription_count() >= want for p in self.publishers.values()):
                return True
            executor.spin_once(timeout_sec=0.05)
        return False

    def _wait_until(self, executor, bag_ns: int) -> None:
        """Spin (services, keys, /clock ticks) until the playback clock reaches ``bag_ns``."""
        clock_publisher, hz = self.clock_publisher, self.options.clock_hz
        period = None if clock_publisher is None or hz is None else 1.0 / hz
        while not self.stopping:
            self.keyboard.poll()
            now = time.monotonic()
            if period is not None and clock_publisher is not None and now >= self._next_tick:
                # never past the message about to go: a node on /clock never sees it late
                clock_publisher.publish(codec.encode_clock(min(self.clock.now(), bag_ns)))
                self._next_tick = max(self._next_tick + period, now)
            wait = self.clock.wall_until(bag_ns)
            if wait <= 0:
                return
            if period is not None:
                wait = min(wait, self._next_tick - now)
            executor.spin_once(timeout_sec=max(0.0, min(wait, 0.05)))

    def play_once(self, executor) -> None:
        offset_ns = int(round(self.options.start_offset * 1e9))
        begin = None
        held: dict[str, bytes] = {}  # latched topics' last message before the offset
        self._next_tick = time.monotonic()
        for topic, _msgtype, t, data in iter_raw(self.options.bag, set(self.topics)):
            if self.stopping:
                return
            if begin is None:
                begin = t + offset_ns
                self.clock.start(begin)
            if t < begin:
                if self.topics[topic].latched:
                    held[topic] = bytes(data)
                continue
            for name, latched in held.items():
                self.publishers[name].publish(latched)
                self.published += 1
            held.clear()
            self._wait_until(executor, t)
            if self.stopping:
                return
            self.publishers[topic].publish(bytes(data))
            self.published += 1
        if not iter_raw.last_complete and not self.truncated_noted:
            self.truncated_noted = True
            print(
                f"note: {self.options.bag} is TRUNCATED (cut short): replaying the messages of its complete chunks",
                file=self.options.log,
                flush=True,
            )

    def wait_acked(self, timeout: float) -> None:
        """Before the publishers go: every reliable sample acknowledged by its readers (or timeout)."""
        from rclpy.duration import Duration

        for topic, publisher in self.publishers.items():
            if not self.topics[topic].best_effort:
                publisher.wait_for_all_acked(Duration(seconds=timeout))

    def play(self, executor) -> None:
        with self.keyboard:
            while not self.stopping:
                self.play_once(executor)
                if not self.options.loop:
                    break


def replay(options: ReplayOptions, domain_id: int | None = None, ack_timeout: float = 5.0) -> int:
    """Publish the bag (again and again with ``loop``) until done or a signal. Returns an exit status."""
    from platoon_ros.ros.runtime import stop_on_signals, tool_node

    with tool_node("platoon_replay", domain_id) as (node, executor):
        player = Player(node, options)
        stop_on_signals(player)
        if player.recorded_clock:
            print(f"note: --clock: the bag has {CLOCK_TOPIC}; replaying the recorded one", file=options.log, flush=True)
        print(
            f"replaying {options.bag} at rate {options.rate:g} ({len(player.publishers)} topics"
            f"{', looping' if options.loop else ''})",
            file=options.log,
            flush=True,
        )
        if not player.wait_for_subscribers(executor) and not player.stopping:
            print(
                f"warning: not every topic had {options.wait_subscribers} subscriber(s) after "
                f"{options.wait_timeout:g} s; playing anyway",
                file=options.log,
                flush=True,
            )
        player.play(executor)
        if not player.stopping:
            player.wait_acked(ack_timeout)
        print(f"replay done: {player.published} messages published", file=options.log, flush=True)
    return 0
