"""rosbag2 bags: a directory with ``metadata.yaml`` (format version 9) and one MCAP file.

:class:`BagWriter` takes already-serialized CDR messages and writes them as they are
(never deserializing), in chunks, optionally zstd-compressed. Every complete chunk of
an MCAP file is readable even if the writer dies before ``close``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import yaml

from platoon_ros.bag.errors import BagError, BagWriteFailed
from platoon_ros.bag.mcap_writer import McapWriter
from platoon_ros.msgdefs import message_definition

# libyaml's dumper where PyYAML has it: the same YAML (long strings fold at other places) in about
# a seventh of the time; the metadata of a 1000-vehicle run (3005 topics) took 5 s with the pure one
_DUMPER = getattr(yaml, "CSafeDumper", yaml.SafeDumper)


def _dump_yaml(value: object) -> str:
    return yaml.dump(value, Dumper=_DUMPER, sort_keys=False)


@dataclass(frozen=True)
class Qos:
    """The offered QoS recorded for a topic (rosbag2 metadata v9 fields)."""

    reliability: str = "reliable"
    durability: str = "volatile"
    history: str = "keep_last"
    depth: int = 100

    def as_dict(self) -> dict:
        zero = {"sec": 0, "nsec": 0}  # rosbag2's way of saying "default"
        return {
            "history": self.history,
            "depth": self.depth,
            "reliability": self.reliability,
            "durability": self.durability,
            "deadline": zero,
            "lifespan": zero,
            "liveliness": "automatic",
            "liveliness_lease_duration": zero,
            "avoid_ros_namespace_conventions": False,
        }


TRANSIENT_LOCAL = Qos(durability="transient_local", depth=1)


# A chunk spans at most this much log time (simulated time for a run, wall time for
# ``platoon record``): what a writer killed hard or a full disk can lose.
CHUNK_NS = 1_000_000_000


class _CountingFile:
    """The bag file as the MCAP writer sees it: counts the bytes written, so that the bag writer
    can tell (without a syscall per message) that a chunk ended."""

    def __init__(self, f):
        self._f = f
        self.written = 0

    def write(self, data) -> int:
        n = self._f.write(data)
        self.written += len(data)
        return n

    def tell(self) -> int:
        return self._f.tell()

    def flush(self) -> None:
        self._f.flush()


def _raise(err: BaseException):
    raise err


class BagWriter:
    """Write a rosbag2 (MCAP) bag into ``directory``, which must not exist or be empty.

    Chunks end at ``chunk_size`` bytes or when a message's log time is ``chunk_ns`` past the
    first message of the open chunk, whichever comes first; each ended chunk is handed to the
    OS at once. A write that fails (ENOSPC, EIO) marks the
    writer failed (``failed`` holds the one-line reason, ``durable`` the per-topic counts of
    the complete chunks) and raises :class:`BagWriteFailed`; nothing is written after that.
    """

    def __init__(
        self, directory: str | Path, compression: str | None = None, chunk_size: int = 1 << 20, chunk_ns: int = CHUNK_NS
    ):
        self.directory = Path(directory)
        if self.directory.exists() and (not self.directory.is_dir() or any(self.directory.iterdir())):
            raise BagError(f"output {str(self.directory)!r} exists and is not an empty directory")
        if compression not in (None, "none", "zstd", "lz4"):
            raise BagError(f"compression {compression!r}: must be none, zstd or lz4")
        self.directory.mkdir(parents=True, exist_ok=True)
        self.file_name = f"{self.directory.name}_0.mcap"
        self._file = open(self.directory / self.file_name, "wb")
        self.compression = "" if compression in (None, "none") else compression
        self.chunk_ns = chunk_ns
        self._out = _CountingFile(self._file)
        self._writer = McapWriter(self._out, chunk_size=chunk_size, compression=self.compression)
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._qos_text: dict[Qos, str] = {}
        self._topics: dict[str, dict] = {}
        self._counts: dict[str, int] = {}
        self.durable: dict[str, int] = {}  # per topic: messages in chunks handed to the OS
        self._chunk_start: int | None = None  # log time of the open chunk's first message
        self._first: int | None = None
        self._last: int | None = None
        self._sequence = 0
        self.failed: str | None = None
        self.closed = False
        self._guard(lambda: self._writer.start(profile="ros2", library="platoon_ros"))
        self._pos = self._out.written  # a change means a chunk was written

    def _guard(self, action):
        """Run a write; an OSError fails the writer for good (one-line reason)."""
        if self.failed is not None:
            raise BagWriteFailed(self.failed)
        try:
            return action()
        except OSError as err:
            import errno

            name = errno.errorcode.get(err.errno, "") if err.errno else ""
            self.failed = (
                f"writing {str(self.directory / self.file_name)!r} failed: "
                f"{err.strerror or type(err).__name__}" + (f" ({name})" if name else "")
            )
            raise BagWriteFailed(self.failed) from None

    def add_topic(self, topic: str, msgtype: str, qos: Qos = Qos()) -> None:
        if topic in self._channels:
            return
        if msgtype not in self._schemas:
            self._schemas[msgtype] = self._guard(
                lambda: self._writer.register_schema(
                    name=msgtype, encoding="ros2msg", data=message_definition(msgtype).encode()
                )
            )
        qos_text = self._qos_text.get(qos)
        if qos_text is None:  # one YAML text per profile: a run has 3N + 5 topics and 3 profiles
            qos_text = self._qos_text[qos] = _dump_yaml([qos.as_dict()])
        self._channels[topic] = self._guard(
            lambda: self._writer.register_channel(
                topic=topic,
                message_encoding="cdr",
                schema_id=self._schemas[msgtype],
                metadata={"offered_qos_profiles": qos_text},
            )
        )
        self._topics[topic] = {
            "name": topic,
            "type": msgtype,
            "serialization_format": "cdr",
            "offered_qos_profiles": [qos.as_dict()],
            "type_description_hash": "",
        }
        self._counts[topic] = 0
        self.durable[topic] = 0

    def write(self, topic: str, timestamp_ns: int, data: bytes, publish_time_ns: int | None = None) -> None:
        if self._chunk_start is None:
            self._chunk_start = timestamp_ns
        elif timestamp_ns - self._chunk_start >= self.chunk_ns:
            self.flush()
            self._chunk_start = timestamp_ns
        if self.failed is not None:
            raise BagWriteFailed(self.failed)
        try:  # inline, not _guard: this is the hot path
            self._writer.add_message(
                self._channels[topic],
                timestamp_ns,
                data,
                timestamp_ns if publish_time_ns is None else publish_time_ns,
                self._sequence,
            )
        except OSError as err:
            failure = err  # bound for the lambda, which _guard calls at once
            self._guard(lambda: _raise(failure))
        self._sequence += 1
        self._counts[topic] += 1
        if self._out.written != self._pos:  # a chunk ended by size (this message is in it)
            self._guard(self._file.flush)
            self._pos = self._out.written
            self._chunk_start = None
            self.durable = dict(self._counts)
        if self._first is None or timestamp_ns < self._first:
            self._first = timestamp_ns
        if self._last is None or timestamp_ns > self._last:
            self._last = timestamp_ns

    def counts(self) -> dict[str, int]:
        return dict(self._counts)

    def flush(self) -> None:
        """End the open chunk (if it holds messages) and push the file to the OS.

        After this, everything written so far is in complete chunks the OS holds, so a writer
        killed hard loses only what came later (a machine that loses power may lose more).
        """
        if self.closed:
            return
        self._guard(self._writer.flush)
        self._pos = self._out.written
        self._chunk_start = None
        self.durable = dict(self._counts)

    def close(self, custom_data: dict[str, str] | None = None) -> Path:
        """Finish the MCAP file (summary, index) and write metadata.yaml. Idempotent.

        Never raises for a failed write: a writer that failed (before or now) gets no summary,
        its metadata.yaml (if the disk takes it) counts the complete chunks and its
        ``custom_data`` says ``status: failed`` with the ``reason``; check :attr:`failed`.
        """
        if self.closed:
            return self.directory
        if self.failed is None:
            try:
                self._guard(self._finish)
            except BagWriteFailed:
                pass
        self.closed = True
        if self.failed is not None:
            try:
                self._file.close()  # may push part of a chunk: readers stop before it
            except OSError:
                pass
        counts = dict(self.durable if self.failed is not None else self._counts)
        custom = dict(custom_data or {})
        if self.failed is not None and custom.get("status") != "failed":  # keep a caller's fuller reason
            custom.update(status="failed", reason=self.failed)
        try:
            self._write_metadata(counts, custom)
        except OSError:
            if self.failed is None:
                self.failed = f"writing {str(self.directory / 'metadata.yaml')!r} failed"
        return self.directory

    def _finish(self) -> None:
        self._writer.finish()
        self._file.flush()
        os.fsync(self._file.fileno())
        self._file.close()
        self.durable = dict(self._counts)

    def _write_metadata(self, counts: dict[str, int], custom_data: dict[str, str]) -> None:
        start = self._first or 0
        duration = (self._last or 0) - start
        total = sum(counts.values())
        info = {
            "version": 9,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": total,
            "topics_with_message_count": [
                {"topic_metadata": self._topics[t], "message_count": counts[t]} for t in self._topics
            ],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [self.file_name],
            "files": [
                {
                    "path": self.file_name,
                    "starting_time": {"nanoseconds_since_epoch": start},
                    "duration": {"nanoseconds": duration},
                    "message_count": total,
                }
            ],
            "custom_data": custom_data,
            "ros_distro": "kilted",
        }
        text = _dump_yaml({"rosbag2_bagfile_information": info})
        tmp = self.directory / "metadata.yaml.tmp"
        try:
            tmp.write_text(text)
            tmp.replace(self.directory / "metadata.yaml")
        except OSError:
            tmp.unlink(missing_ok=True)  # ours, half written
            raise
