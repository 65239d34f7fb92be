"""A recorder node: any topics of a ROS 2 domain into a rosbag2 (MCAP) bag, without deserializing.

For machines without ``ros2 bag`` (it is not on PyPI). It discovers topics and their types
on the domain (all, or the chosen ones) and keeps discovering while it runs, subscribes
with raw subscriptions (the callback gets the serialized CDR bytes) and hands the bytes to
:class:`platoon_ros.bag.BagWriter` as they are. The subscription QoS follows the
publishers': transient-local when every publisher offers it (so latched topics such as
``/world/scenario`` arrive), best-effort when any publisher is best-effort.

Selection (as ``ros2 bag record``): every topic (``all``), or the named ``topics`` plus those a
``regex`` matches (``re.search``); ``exclude`` (a regex) removes topics from either. ``/rosout``
and ``/parameter_events`` are recorded only when named. ``max_bytes`` / ``max_duration`` split
the bag into several MCAP files (:mod:`platoon_ros.bag_split`).

Stamps: when ``/clock`` has a publisher by the time the first message is written, every message
is stamped with the ``/clock`` sent last before it (:class:`SimStamps`; 0 before the first, as a
``use_sim_time`` node sees it), so a run's recording is in sim time from 0 like the run's own
bag; otherwise (or with ``wall_time``) with the receive time.

Durability: chunks are small, end after one second of log (wall) time, and the open chunk
is closed and flushed every ``flush_period`` seconds (mcap's public ``Writer.flush``), so a
recorder killed hard (SIGKILL) leaves every message up to the last flush in complete,
readable chunks. SIGINT and SIGTERM end it with a finalized bag (summary, index,
metadata.yaml). A failed write (a full disk) stops the recording with one line and exit
status 1; the bag keeps its complete chunks.
"""

from __future__ import annotations

import bisect
import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from platoon_ros import codec
from platoon_ros.bag import CLOCK_TOPIC, BagWriteFailed, Qos
from platoon_ros.bag_split import SplitBagWriter
from platoon_ros.msgdefs import MessageDefinitionError, message_definition

# ros2 bag record -a leaves these out too: they are the graph's own chatter.
SKIPPED_BY_DEFAULT = frozenset({"/rosout", "/parameter_events"})
SUBSCRIPTION_DEPTH = 1000


@dataclass
class RecorderOptions:
    out: Path
    topics: list[str] | None = None  # None and no regex: every topic on the domain
    regex: str | None = None  # also the topics this matches (re.search)
    exclude: str | None = None  # never the topics this matches
    max_bytes: int | None = None  # split: a new MCAP file after this many bytes
    max_duration: float | None = None  # split: a new MCAP file after this many seconds of log time
    wall_time: bool = False  # stamp the receive time even when /clock is present
    compression: str | None = None
    duration: float | None = None  # seconds of wall time, None: until a signal
    discovery_period: float = 0.25
    flush_period: float = 0.5
    chunk_size: int = 64 * 1024
    node_name: str = "platoon_recorder"
    log: TextIO = field(default=sys.stdout)


def _message_class(msgtype: str):
    import importlib

    pkg, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


def _qos_for(node, topic: str):
    """(rclpy QoSProfile, bag Qos) matching the publishers of ``topic``."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    infos = node.get_publishers_info_by_topic(topic)
    latched = bool(infos) and all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
    best_effort = any(i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for i in infos)
    profile = QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=SUBSCRIPTION_DEPTH,
        reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )
    offered = Qos(
        reliability="best_effort" if best_effort else "reliable",
        durability="transient_local" if latched else "volatile",
        depth=1 if latched else 100,
    )
    return profile, offered


class SimStamps:
    """Sim time by send time: the /clock values received, by their DDS source timestamps (wall).

    A message is stamped with the last /clock *sent* before it, not the last one taken: DDS keeps
    no order across topics, and a recorder that is behind takes them in any order. Exact for
    publishers that share the recorder's machine clock; the latest ``keep`` clocks are kept.
    """

    def __init__(self, keep: int = 4096):
        self.keep = keep
        self.sources: list[int] = []
        self.values: list[int] = []
        self.trimmed = False

    def add(self, source_ns: int, value_ns: int) -> None:
        i = bisect.bisect_right(self.sources, source_ns)  # nearly always the end
        self.sources.insert(i, source_ns)
        self.values.insert(i, value_ns)
        if len(self.sources) > 2 * self.keep:
            del self.sources[: self.keep], self.values[: self.keep]
            self.trimmed = True

    def at(self, source_ns: int, latest: int) -> int:
        """The clock sent last before ``source_ns``; 0 for a message sent before the first /clock
        (``latest`` if no /clock has come yet, the oldest kept one if older ones were dropped)."""
        i = bisect.bisect_right(self.sources, source_ns) - 1
        if i < 0:
            return self.values[0] if self.trimmed else 0 if self.values else latest
        return self.values[i]


# Samples written after a stop, at most (what DDS already holds; a live stream is not followed)
DRAIN_MAX = 100_000


class Recorder:
    """Subscribe to the domain's topics and write what arrives. Single-threaded: call :meth:`spin`."""

    def __init__(self, node, options: RecorderOptions):
        self.node = node
        self.options = options
        self.writer = SplitBagWriter(
            options.out,
            options.compression,
            chunk_size=options.chunk_size,
            max_bytes=options.max_bytes,
            max_duration_ns=None if options.max_duration is None else int(round(options.max_duration * 1e9)),
        )
        self.subscriptions: dict[str, Any] = {}
        self.skipped: set[str] = set()
        self.stopping = False
        self.failed: str | None = None
        self._wanted = set(options.topics or ())
        self._regex = re.compile(options.regex) if options.regex else None
        self._exclude = re.compile(options.exclude) if options.exclude else None
        self._all = not options.topics and self._regex is None
        self.clock_sub: Any = None  # rclpy subscription of /clock, once the bag has one
        self.sim_now = 0  # the latest /clock received, ns
        self.clocks = SimStamps()
        self.sim_time: bool | None = None  # decided at the first message written
        self.discover()
        node.create_timer(options.discovery_period, self.discover)
        node.create_timer(options.flush_period, lambda: self._guarded(self.writer.flush))

    def _log(self, text: str) -> None:
        print(text, file=self.options.log, flush=True)

    def discover(self) -> None:
        """Subscribe to every new wanted topic whose type we can record."""
        # /clock first (it stamps what follows), then the world's topics: a run waiting for an
        # observer (--wait-observers) waits for its /world/states and /world/scenario reader, and
        # each subscription takes a while under load
        topics = sorted(
            self.node.get_topic_names_and_types(), key=lambda tt: (tt[0] != CLOCK_TOPIC, "/world/" not in tt[0])
        )
        for topic, types in topics:
            if topic in self.subscriptions or topic in self.skipped:
                continue
            if topic == CLOCK_TOPIC and self.clock_sub is None and not self.options.wall_time:
                if self.node.get_publishers_info_by_topic(topic):
                    self._subscribe_clock()
            if not self.wanted(topic):
                continue
            if not self.node.get_publishers_info_by_topic(topic):
                continue  # only subscribers so far: wait for a publisher to learn its QoS
            msgtype = types[0]
            try:
                message_definition(msgtype)
                cls = _message_class(msgtype)
            except (MessageDefinitionError, ImportError, AttributeError, ValueError):
                self._log(f"skipping {topic}: type {msgtype} is not installed here")
                self.skipped.add(topic)
                continue
            profile, offered = _qos_for(self.node, topic)
            self.writer.add_topic(topic, msgtype, offered)
            self.subscriptions[topic] = self.node.create_subscription(
                cls, topic, self._callback(topic), profile, raw=True
            )
            self._log(f"subscribed to {topic} ({msgtype})")

    def wanted(self, topic: str) -> bool:
        if self._exclude is not None and self._exclude.search(topic):
            return False
        if topic in self._wanted or (self._regex is not None and self._regex.search(topic)):
            return True
        return self._all and topic not in SKIPPED_BY_DEFAULT

    def _subscribe_clock(self) -> None:
        """Follow /clock for the stamps (its own subscription, recorded or not)."""
        from rosgraph_msgs.msg import Clock

        def on_clock(data: bytes, info) -> None:
            try:
                self.sim_now = codec.decode_clock(data)
            except codec.Malformed:
                return  # not a clock: keep the last one
            self.clocks.add(info["source_timestamp"], self.sim_now)

        self._on_clock = on_clock
        profile, _offered = _qos_for(self.node, CLOCK_TOPIC)  # reliable when the publishers are
        self.clock_sub = self.node.create_subscription(Clock, CLOCK_TOPIC, on_clock, profile, raw=True)

    def stamp(self, source_ns: int) -> int:
        """The log time of a message the DDS writer stamped ``source_ns`` (wall time when sent)."""
        if self.sim_time is None:
            self.sim_time = self.clock_sub is not None
            self._log(f"stamping {'sim time (/clock)' if self.sim_time else 'receive (wall) time'}")
        if not self.sim_time:
            return time.time_ns()
        if not self.clocks.sources or source_ns > self.clocks.sources[-1]:
            self._drain_clock()  # the /clock sent just before it may be waiting, not yet taken
        return self.clocks.at(source_ns, self.sim_now)

    def _drain_clock(self) -> None:
        if self.clock_sub is None:
            return
        handle, msg_type = self.clock_sub.handle, self.clock_sub.msg_type
        while (got := handle.take_message(msg_type, True)) is not None:
            self._on_clock(*got)

    def _guarded(self, write) -> None:
        """A write; a failed one stops the recording (the reason is kept for the exit line)."""
        if self.stopping:
            return
        try:
            write()
        except BagWriteFailed as err:
            self.failed, self.stopping = str(err), True

    def _callback(self, topic: str):
        def on_message(data: bytes, info) -> None:
            stamp = self.stamp(info["source_timestamp"])
            if topic == CLOCK_TOPIC and self.sim_time:
                try:  # the clock message carries its own time
                    stamp = codec.decode_clock(data)
                except codec.Malformed:
                    pass
            self._guarded(lambda: self.writer.write(topic, stamp, data))

        return on_message

    def spin(self, executor) -> None:
        deadline = None if self.options.duration is None else time.monotonic() + self.options.duration
        while not self.stopping:
            executor.spin_once(timeout_sec=0.05)
            if deadline is not None and time.monotonic() >= deadline:
                break
        if self.failed is None:
            self.drain()

    def drain(self, most: int = DRAIN_MAX) -> None:
        """After a stop: the samples DDS already holds are written too, at most ``most`` of them. Their
        writers may have gone, having seen them acknowledged (a run's world waits for that before it
        exits); seen under load: a recorder stopped right after the run lost its last 9 states."""
        self.stopping = False  # _guarded writes again; a failed write sets it (and ends this)
        for sub in list(self.subscriptions.values()):
            handle, msg_type = sub.handle, sub.msg_type
            while not self.stopping and most > 0 and (got := handle.take_message(msg_type, sub.raw)) is not None:
                most -= 1
                sub.callback(*got)
        self.stopping = True

    def close(self) -> Path:
        self.stopping = True
        return self.writer.close({"recorder": "platoon record"})


def _selection(options: RecorderOptions) -> str:
    chosen = list(options.topics or ()) + ([f"regex {options.regex}"] if options.regex else [])
    text = ", ".join(chosen) if chosen else "all"
    return text + (f", excluding regex {options.exclude}" if options.exclude else "")


def record(options: RecorderOptions, domain_id: int | None = None) -> int:
    """Record until a signal (or ``duration``); the bag is finalized either way. Returns an exit status."""
    from platoon_ros.ros.runtime import stop_on_signals, tool_node

    with tool_node(options.node_name, domain_id) as (node, executor):
        recorder = Recorder(node, options)
        try:
            stop_on_signals(recorder)
            recorder._log(f"recording to {options.out} (topics: {_selection(options)})")
            recorder.spin(executor)
        finally:
            path = recorder.close()
            if recorder.failed is None and recorder.writer.failed is not None:
                recorder.failed = recorder.writer.failed
            counts = recorder.writer.durable if recorder.failed else recorder.writer.counts()
            # after a failed write the OS may still have taken a later chunk whole: "at least"
            least = "at least " if recorder.failed else ""
            recorder._log(f"bag closed: {path} ({least}{sum(counts.values())} messages on {len(counts)} topics)")
    if recorder.failed:
        print(f"platoon record: failed: {recorder.failed}", file=sys.stderr)
        return 1
    return 0
