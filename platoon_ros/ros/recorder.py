"""A recorder node: any topics of a ROS 2 domain into a rosbag2 (MCAP) bag, without deserializing.

For machines without ``ros2 bag`` (it is not on PyPI). It discovers topics and their types
on the domain (all, or the chosen ones) and keeps discovering while it runs, subscribes
with raw subscriptions (the callback gets the serialized CDR bytes) and hands the bytes to
:class:`platoon_ros.bag.BagWriter` as they are. The subscription QoS follows the
publishers': transient-local when every publisher offers it (so latched topics such as
``/world/scenario`` arrive), best-effort when any publisher is best-effort.

Durability: chunks are small, end after one second of log (wall) time, and the open chunk
is closed and flushed every ``flush_period`` seconds (mcap's public ``Writer.flush``), so a
recorder killed hard (SIGKILL) leaves every message up to the last flush in complete,
readable chunks. SIGINT and SIGTERM end it with a finalized bag (summary, index,
metadata.yaml). A failed write (a full disk) stops the recording with one line and exit
status 1; the bag keeps its complete chunks.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

from platoon_ros.bag import BagWriteFailed, BagWriter, Qos
from platoon_ros.msgdefs import MessageDefinitionError, message_definition

# ros2 bag record -a leaves these out too: they are the graph's own chatter.
SKIPPED_BY_DEFAULT = frozenset({"/rosout", "/parameter_events"})
SUBSCRIPTION_DEPTH = 1000


@dataclass
class RecorderOptions:
    out: Path
    topics: list[str] | None = None  # None: every topic on the domain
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


class Recorder:
    """Subscribe to the domain's topics and write what arrives. Single-threaded: call :meth:`spin`."""

    def __init__(self, node, options: RecorderOptions):
        self.node = node
        self.options = options
        self.writer = BagWriter(options.out, options.compression, chunk_size=options.chunk_size)
        self.subscriptions: dict[str, object] = {}
        self.skipped: set[str] = set()
        self.stopping = False
        self.failed: str | None = None
        self._wanted = set(options.topics) if options.topics else None
        self.discover()
        node.create_timer(options.discovery_period, self.discover)
        node.create_timer(options.flush_period, lambda: self._guarded(self.writer.flush))

    def _log(self, text: str) -> None:
        print(text, file=self.options.log, flush=True)

    def discover(self) -> None:
        """Subscribe to every new wanted topic whose type we can record."""
        for topic, types in self.node.get_topic_names_and_types():
            if topic in self.subscriptions or topic in self.skipped:
                continue
            if self._wanted is None:
                if topic in SKIPPED_BY_DEFAULT:
                    continue
            elif topic not in self._wanted:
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

    def _guarded(self, write) -> None:
        """A write; a failed one stops the recording (the reason is kept for the exit line)."""
        if self.stopping:
            return
        try:
            write()
        except BagWriteFailed as err:
            self.failed, self.stopping = str(err), True

    def _callback(self, topic: str):
        def on_message(data: bytes) -> None:
            self._guarded(lambda: self.writer.write(topic, time.time_ns(), data))

        return on_message

    def spin(self, executor) -> None:
        deadline = None if self.options.duration is None else time.monotonic() + self.options.duration
        while not self.stopping:
            executor.spin_once(timeout_sec=0.05)
            if deadline is not None and time.monotonic() >= deadline:
                break

    def close(self) -> Path:
        self.stopping = True
        return self.writer.close({"recorder": "platoon record"})


def record(options: RecorderOptions, domain_id: int | None = None) -> int:
    """Record until a signal (or ``duration``); the bag is finalized either way. Returns an exit status."""
    from platoon_ros.ros.runtime import stop_on_signals, tool_node

    with tool_node(options.node_name, domain_id) as (node, executor):
        recorder = Recorder(node, options)
        try:
            stop_on_signals(recorder)
            recorder._log(
                f"recording to {options.out} (topics: {', '.join(options.topics) if options.topics else 'all'})"
            )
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
