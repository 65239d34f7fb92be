"""rosbag2 bags: a directory with ``metadata.yaml`` (format version 9) and one MCAP file.

:class:`BagWriter` takes already-serialized CDR messages and writes them as they are
(never deserializing), in chunks, optionally zstd-compressed. Every complete chunk of
an MCAP file is readable even if the writer dies before ``close``. :func:`read_run`
reads a run's ``/world/states`` and ``/world/scenario`` back into arrays.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Container, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from platoon_ros.errors import InputError, PlatoonError
from platoon_ros.model.spec import Scenario
from platoon_ros.msgdefs import message_definition
from platoon_ros.ros import interface
from platoon_ros.ros.interface import (  # noqa: F401
    ACCELERATION_COMMAND,
    CLOCK,
    CLOCK_TOPIC,
    PLATOON_STATE,
    STRING,
    VEHICLE_STATE,
    WORLD_EVENT,
    namespace_of,
    resolve,
)
from platoon_ros.scenario import ScenarioError, dump, recorded

# The names a run in the root namespace records (a run under --namespace NS: /NS/world/states ...).
SCENARIO_TOPIC = resolve(interface.SCENARIO_TOPIC)
STATES_TOPIC = resolve(interface.STATES_TOPIC)
EVENTS_TOPIC = resolve(interface.EVENTS_TOPIC)


class BagError(InputError):
    """A bag that cannot be read, or an output a bag cannot be written to as asked (bad input: exit 2);
    ``str(err)`` is a one-line explanation."""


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


class BagWriteFailed(PlatoonError):
    """Writing the bag failed (a full disk, an I/O error; not bad input: exit 1); the complete chunks
    stay readable."""


class _CountingFile:
    """The bag file as mcap's Writer sees it: counts the bytes written, so that the writer can
    tell (without a syscall per message) that mcap ended a chunk."""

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
    OS at once (mcap's public ``Writer.flush``). A write that fails (ENOSPC, EIO) marks the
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
        kind = {
            None: CompressionType.NONE,
            "none": CompressionType.NONE,
            "zstd": CompressionType.ZSTD,
            "lz4": CompressionType.LZ4,
        }[compression]
        self.compression = "" if kind == CompressionType.NONE else compression
        self.chunk_ns = chunk_ns
        self._out = _CountingFile(self._file)
        # mcap annotates IO; it calls only write() and tell(), which _CountingFile has
        self._writer = Writer(self._out, chunk_size=chunk_size, compression=kind)  # type: ignore[arg-type]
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
        self._pos = self._out.written  # a change means mcap wrote a chunk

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
                channel_id=self._channels[topic],
                log_time=timestamp_ns,
                data=data,
                publish_time=timestamp_ns if publish_time_ns is None else publish_time_ns,
                sequence=self._sequence,
            )
        except OSError as err:
            failure = err  # bound for the lambda, which _guard calls at once
            self._guard(lambda: _raise(failure))
        self._sequence += 1
        self._counts[topic] += 1
        if self._out.written != self._pos:  # mcap ended a chunk by size (this message is in it)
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


@dataclass
class RecordedRun:
    """A run read back from a bag. Arrays have shape (states, count)."""

    path: Path
    scenario: Scenario
    step: np.ndarray
    time: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    events: list[dict] = field(default_factory=list)
    complete: bool = True
    namespace: str = "/"  # the platoon's namespace: its topics are under it


MAX_BAG_FILES = 100_000  # a split bag's metadata.yaml may list at most this many files


def mcap_file(path: str | Path) -> Path:
    """The (first) MCAP file of a bag directory (or the file itself): see :func:`mcap_files`."""
    return mcap_files(path)[0]


def mcap_files(path: str | Path) -> list[Path]:
    """The MCAP files of a bag directory, in order (several for a split bag, as metadata.yaml's
    ``relative_file_paths`` lists them), or ``[path]`` for a file: regular files, never a FIFO or
    device (opening one would block or read forever); metadata.yaml is read within
    ``platoon_ros.untrusted``'s bounds."""
    from platoon_ros.errors import InputError
    from platoon_ros.untrusted import load_yaml_file, show, show_path

    path = Path(path)
    kind = _file_kind(path)
    if kind == "file":
        return [path]
    if kind is None:
        raise BagError(f"bag {show_path(path)}: no such file or directory")
    if kind != "dir":
        raise BagError(f"bag {show_path(path)}: is not a regular file or a directory (a FIFO, socket or device)")
    meta = path / "metadata.yaml"
    if _file_kind(meta) is not None:
        try:
            info = load_yaml_file(meta, "metadata.yaml")["rosbag2_bagfile_information"]
            files = info["relative_file_paths"]
        except InputError as err:
            raise BagError(f"bag {show_path(path)}: {err}") from None
        except Exception:
            raise BagError(f"bag {show_path(path)}: metadata.yaml is not rosbag2 metadata") from None
        if not isinstance(info, dict) or info.get("storage_identifier") != "mcap":
            storage = info.get("storage_identifier") if isinstance(info, dict) else None
            raise BagError(f"bag {show_path(path)}: storage {show(storage)} is not mcap")
        if not isinstance(files, list) or not files or len(files) > MAX_BAG_FILES:
            raise BagError(f"bag {show_path(path)}: metadata.yaml names {show(files)}, not a list of files")
        for name in files:
            # a file of the directory itself: a name, never a path that leaves it
            if not isinstance(name, str) or Path(name).name != name or _file_kind(path / name) != "file":
                raise BagError(
                    f"bag {show_path(path)}: metadata.yaml names {show(name)}, which is not a regular "
                    f"file in the directory"
                )
        return [path / name for name in files]
    found = sorted(path.glob("*.mcap"))
    if not found:
        raise BagError(f"bag {show_path(path)}: no metadata.yaml and no .mcap file")
    if _file_kind(found[0]) != "file":
        raise BagError(f"bag {show_path(path)}: {show(found[0].name)} is not a regular file (a FIFO, socket or device)")
    # a split recording killed hard (no metadata.yaml yet): NAME_0.mcap, NAME_1.mcap, ... in order
    split = [path / f"{path.name}_{k}.mcap" for k in range(len(found))]
    if sorted(split) == found and all(_file_kind(f) == "file" for f in split):
        return split
    return found[:1]


def _file_kind(path: Path) -> str | None:
    """'file', 'dir', 'other' (FIFO, socket, device) or None (absent), following symbolic links."""
    import stat

    try:
        mode = os.stat(path).st_mode
    except (FileNotFoundError, NotADirectoryError):
        return None
    except OSError:
        return "other"
    return "file" if stat.S_ISREG(mode) else "dir" if stat.S_ISDIR(mode) else "other"


class _BoundedFile:
    """A read-only file whose reads never ask for more bytes than are left in it, so that a
    damaged length field inside a record cannot make the MCAP reader allocate gigabytes."""

    def __init__(self, f):
        self._f = f
        self._size = os.fstat(f.fileno()).st_size

    def read(self, n: int = -1) -> bytes:
        left = max(0, self._size - self._f.tell())
        return self._f.read(left if n is None or n < 0 else min(n, left))

    def seek(self, offset: int, whence: int = 0) -> int:
        return self._f.seek(offset, whence)

    def tell(self) -> int:
        return self._f.tell()

    def seekable(self) -> bool:
        return True


class _Scan:
    """One streaming pass over an MCAP file, every CRC checked: the one definition of a
    *complete* bag, used by :func:`read_run` (``analyze``), :func:`bag_info` and replay.

    Complete means: the stream reaches the footer and the closing magic without an error
    (so every chunk and the data section passed their CRCs), and, if the file has summary
    statistics, they agree with the messages read. Anything else (a cut at any byte, a
    damaged or skipped chunk) is incomplete; ``problem`` says what, in a few words.
    """

    def __init__(self, path: str | Path):
        self.path = path
        self.files = mcap_files(path)
        self.file = self.files[0]
        self.size = sum(f.stat().st_size for f in self.files)
        self.schemas: dict[int, str] = {}
        self.channels: dict[int, tuple[str, str]] = {}  # id -> (topic, type), in order of appearance
        self.counts: dict[int, int] = {}
        self.start: int | None = None
        self.end: int | None = None
        self.complete = False
        self.problem = "not read yet"

    def messages(self, topics: Container[str] | None = None, data: bool = True) -> Iterator[tuple[str, str, int, Any]]:
        """Yield (topic, msgtype, log_time_ns, data) of ``topics`` (None: all) in file order,
        file after file; a split bag is complete when every file is, and reading stops at the
        first file that is not (the messages after a hole are not the run's)."""
        ids: dict[str, int] = {}  # topic -> channel id of the whole bag (a split bag's files number their own)
        self.problem = ""
        for n, file in enumerate(self.files):
            yield from self._file_messages(file, n == 0, ids, topics, data)
            if not self.complete:
                if len(self.files) > 1:
                    self.problem = f"{file.name}: {self.problem}"
                return

    def _file_messages(
        self, file: Path, first: bool, ids: dict[str, int], topics: Container[str] | None, data: bool
    ) -> Iterator[tuple[str, str, int, Any]]:
        from mcap.exceptions import McapError
        from mcap.records import Channel, Footer, Message, Schema, Statistics

        stats = None
        footer = False
        schemas: dict[int, str] = {}
        local: dict[int, int] = {}  # this file's channel id -> the bag's
        counts: dict[int, int] = {}  # this file's, by the bag's id
        size = file.stat().st_size
        with open(file, "rb") as stream:
            try:
                # no record is larger than the file, so a damaged length cannot ask for gigabytes
                for record in StreamReader(  # mcap annotates IO; it calls only read(), which _BoundedFile has
                    _BoundedFile(stream),  # type: ignore[arg-type]
                    skip_magic=False,
                    validate_crcs=True,
                    record_size_limit=size,
                ).records:
                    if isinstance(record, Message):
                        cid = local[record.channel_id]
                        topic, msgtype = self.channels[cid]
                        self.counts[cid] += 1
                        counts[cid] = counts.get(cid, 0) + 1
                        t = record.log_time
                        self.start = t if self.start is None or t < self.start else self.start
                        self.end = t if self.end is None or t > self.end else self.end
                        if data and (topics is None or topic in topics):
                            yield topic, msgtype, t, record.data
                    elif isinstance(record, Schema):
                        schemas[record.id] = record.name
                        self.schemas.setdefault(record.id, record.name)
                    elif isinstance(record, Channel):
                        if record.id not in local:
                            if record.topic not in ids:
                                cid = record.id if first else max(self.channels, default=-1) + 1
                                ids[record.topic] = cid
                                self.channels[cid] = (record.topic, schemas.get(record.schema_id, ""))
                                self.counts[cid] = 0
                            local[record.id] = ids[record.topic]
                    elif isinstance(record, Statistics):
                        stats = record
                    elif isinstance(record, Footer):
                        footer = True
            except (McapError, EOFError, ValueError, KeyError, OSError, struct.error) as err:
                if first and not self.channels and not self.schemas:
                    raise BagError(
                        f"bag {str(self.path)!r}: not a readable MCAP file, or cut short before its "
                        f"first complete chunk ({type(err).__name__})"
                    ) from None
                footer = False
                self.problem = f"unreadable from byte {stream.tell()} of {size} ({type(err).__name__})"
        if footer and stats is not None:
            by_local = {c: counts.get(g, 0) for c, g in local.items()}
            if stats.message_count != sum(counts.values()) or any(
                stats.channel_message_counts.get(c, 0) != n for c, n in by_local.items()
            ):
                footer = False
                self.problem = (
                    f"the summary counts {stats.message_count} messages, the chunks hold {sum(counts.values())}"
                )
        self.complete = footer
        if not footer and not self.problem:
            self.problem = "no footer"


def is_complete(path: str | Path) -> bool:
    """True if the bag's MCAP file is whole and undamaged (see :class:`_Scan`)."""
    scan = _Scan(path)
    for _ in scan.messages(data=False):
        pass
    return scan.complete


class _IterRaw:
    """``iter_raw(path, topics=None)``: yield (topic, msgtype, log_time_ns, data) in file order, streaming.

    A file cut short (a writer killed hard, a truncated copy) or damaged yields every message
    of its complete chunks and then stops; ``iter_raw.last_complete`` tells which happened.
    """

    last_complete: bool = True

    def __call__(self, path: str | Path, topics: set[str] | None = None) -> Iterator[tuple[str, str, int, Any]]:
        scan = _Scan(path)
        self.last_complete = False
        yield from scan.messages(topics)
        self.last_complete = scan.complete


iter_raw = _IterRaw()


class _RunTopics:
    """The topics :func:`read_run` reads, as a set ``_Scan.messages`` tests each topic against:
    ``world/scenario``, ``world/states``, ``world/events`` under ``namespace``, or under any
    namespace (None); ``seen`` collects the namespaces whose states it met."""

    RELATIVE = {
        interface.STATES_TOPIC: PLATOON_STATE,
        interface.SCENARIO_TOPIC: STRING,
        interface.EVENTS_TOPIC: WORLD_EVENT,
    }

    def __init__(self, namespace: str | None):
        self.namespace = namespace
        self.seen: list[str] = []

    def split(self, topic: str) -> tuple[str, str] | None:
        """(namespace, relative name) of a run topic, or None."""
        for rel in self.RELATIVE:
            if topic.endswith("/" + rel):
                ns = topic[: -len(rel) - 1] or "/"
                if self.namespace is None or ns == self.namespace:
                    return ns, rel
        return None

    def __contains__(self, topic: object) -> bool:
        got = self.split(topic) if isinstance(topic, str) else None
        if got is not None and got[1] == interface.STATES_TOPIC and got[0] not in self.seen:
            self.seen.append(got[0])
        return got is not None


def read_run(path: str | Path, namespace: str | None = None) -> RecordedRun:
    """A run's scenario and ``world/states`` as arrays.

    ``namespace``: the platoon's (a run with ``--namespace NS`` records ``/NS/world/states``);
    None finds it, and refuses a bag that holds more than one platoon (a recording of a domain
    with several namespaced runs) without it. Partial (``complete`` False) if the bag was cut
    short or damaged: then the arrays hold the consecutive steps read before the first missing
    one, never a run with a hole in it.
    """
    from platoon_ros import codec

    if namespace is not None:
        if problem := interface.namespace_problem(namespace):
            raise BagError(f"--namespace: {problem}")
        namespace = namespace_of(namespace)
    scenario_text: dict[str, str] = {}
    steps: dict[str, list[int]] = {}
    stamps: dict[str, list[int]] = {}
    xs: dict[str, list[Any]] = {}
    vs: dict[str, list[Any]] = {}
    accs: dict[str, list[Any]] = {}
    events: dict[str, list[dict]] = {}
    wanted = _RunTopics(namespace)
    scan = _Scan(path)
    for n, (topic, msgtype, _t, data) in enumerate(scan.messages(wanted)):
        where = wanted.split(topic)
        assert where is not None  # messages() yields only the topics ``wanted`` contains
        ns, rel = where
        if msgtype != wanted.RELATIVE[rel]:
            raise BagError(f"bag {str(path)!r}: {topic} has type {msgtype!r}, not {wanted.RELATIVE[rel]}")
        try:
            if rel == interface.STATES_TOPIC:
                stamp, step, x, v, a = codec.decode_platoon_state(data)
                steps.setdefault(ns, []).append(step)
                stamps.setdefault(ns, []).append(stamp)
                xs.setdefault(ns, []).append(x)
                vs.setdefault(ns, []).append(v)
                accs.setdefault(ns, []).append(a)
            elif rel == interface.SCENARIO_TOPIC and ns not in scenario_text:
                scenario_text[ns] = _decode_string(data)
            elif rel == interface.EVENTS_TOPIC:
                events.setdefault(ns, []).append(_decode_event(data))
        except codec.Malformed as err:  # bytes that are not what the schema says
            raise BagError(f"bag {str(path)!r}: message {n} on {topic} is not valid CDR ({err})") from None
    platoons = sorted(set(wanted.seen) | set(scenario_text))
    if len(platoons) > 1:
        raise BagError(
            f"bag {str(path)!r} holds the runs of namespaces {', '.join(platoons)}: choose one with --namespace"
        )
    ns = platoons[0] if platoons else (namespace or "/")
    return _run_arrays(
        path,
        ns,
        scan.complete,
        scenario_text.get(ns),
        steps.get(ns, []),
        stamps.get(ns, []),
        xs.get(ns, []),
        vs.get(ns, []),
        accs.get(ns, []),
        events.get(ns, []),
    )


def _run_arrays(path, ns, complete, scenario_text, steps, stamps, xs, vs, accs, events) -> RecordedRun:
    """One platoon's messages checked and stacked (:func:`read_run`)."""
    scenario_topic, states_topic = resolve(interface.SCENARIO_TOPIC, ns), resolve(interface.STATES_TOPIC, ns)
    if scenario_text is None:
        raise BagError(f"bag {str(path)!r}: no {scenario_topic} message (not a platoon_ros run?)")
    if not xs:
        raise BagError(f"bag {str(path)!r}: no {states_topic} messages")
    from platoon_ros.errors import InputError
    from platoon_ros.untrusted import load_yaml

    try:  # a bag's contents are input too: bounded parsing
        scenario = load_yaml(scenario_text, f"bag {str(path)!r}: {scenario_topic}")
    except InputError as err:
        raise BagError(str(err)) from None
    if not isinstance(scenario, dict):
        raise BagError(f"bag {str(path)!r}: {scenario_topic} does not hold a scenario mapping")
    try:  # validated again: the typed scenario of a bag is as trustworthy as a file's
        typed = recorded(scenario)
    except ScenarioError as err:
        raise BagError(f"bag {str(path)!r}: {scenario_topic}: {err}") from None
    if len({len(x) for x in xs}) != 1:
        raise BagError(f"bag {str(path)!r}: {states_topic} messages disagree on the number of vehicles")
    order = np.argsort(np.asarray(steps), kind="stable")
    gaps = np.flatnonzero(np.diff(np.asarray(steps)[order]) != 1)
    if gaps.size:
        if complete:  # a whole, undamaged file with a hole: not a run this tool can analyse
            at = np.asarray(steps)[order]
            raise BagError(
                f"bag {str(path)!r}: {states_topic} goes from step {at[gaps[0]]} to step "
                f"{at[gaps[0] + 1]} (states missing, though the file is complete)"
            )
        order = order[: gaps[0] + 1]  # a damaged file: the consecutive prefix (it is partial anyway)
    return RecordedRun(
        path=Path(path),
        scenario=typed,
        step=np.asarray(steps)[order],
        time=np.asarray(stamps, dtype=np.int64)[order] / 1e9,
        position=np.vstack(xs)[order],
        velocity=np.vstack(vs)[order],
        acceleration=np.vstack(accs)[order],
        events=events,
        complete=complete,
        namespace=ns,
    )


def _decode_string(data: bytes) -> str:
    """Old name: ``codec.decode_string`` (raises ``codec.Malformed``)."""
    from platoon_ros import codec

    return codec.decode_string(data)


def _decode_event(data: bytes) -> dict:
    """A WorldEvent's fields as a dict (``codec.decode_event``; raises ``codec.Malformed``)."""
    from platoon_ros import codec

    _stamp, step, category, kind, vid, value, detail = codec.decode_event(data)
    return {"step": step, "category": category, "kind": kind, "vehicle_id": vid, "value": value, "detail": detail}


def write_run(result, directory: str | Path, compression: str | None = None, run: int = 0, clock: bool = False) -> Path:
    """Write an in-process run (``engine.RunResult``) as the ROS runtime records it.

    ``/world/scenario`` first (stamp 0), then ``/world/states`` for steps 0..steps, with
    collisions on ``/world/events`` at the step they happen.
    """
    from platoon_ros import codec

    s = result.scenario
    dt_ns = int(round(s.simulation.dt * 1e9))
    w = BagWriter(directory, compression)
    try:
        w.add_topic(SCENARIO_TOPIC, STRING, TRANSIENT_LOCAL)
        w.add_topic(STATES_TOPIC, PLATOON_STATE)
        w.add_topic(EVENTS_TOPIC, WORLD_EVENT)
        if clock:
            w.add_topic(CLOCK_TOPIC, CLOCK)
        sumo: dict[int, list] = {}  # world.engine sumo: traffic and cut-ins (platoon_ros.sumo.record)
        if getattr(result, "world", None) is not None:
            from platoon_ros.sumo import record

            sumo = record.by_step(result.world, dt_ns)
            if result.world.record_traffic and result.world.flow > 0:
                w.add_topic(record.RECORDED_TOPIC, record.TRAFFIC_STATE)
        w.write(SCENARIO_TOPIC, 0, codec.encode_string(dump(s)))
        pos, vel, acc = result.position[:, run], result.velocity[:, run], result.acceleration[:, run]
        collisions: dict[int, list] = {}
        for r, step, k, h in result.collisions:
            if r == run:
                collisions.setdefault(step, []).append((k, h))
        faults: dict[int, list] = {}  # injected faults and the reactions to them, as the world records them
        from platoon_ros.model import schedule
        from platoon_ros.model.platoon import Platoon

        for step, category, kind, k, value, detail in schedule.events(Platoon.from_scenario(s)):
            faults.setdefault(step, []).append((category, kind, k, value, detail))  # controller_switched
        if s.faults:
            from platoon_ros.model.degradation import Degradation
            from platoon_ros.model.faults import FaultPlan

            fp = FaultPlan.from_scenario(s)
            events = fp.timeline() + Degradation(s, fp).events()  # (sorted: timeline first within a step)
            for step, category, kind, k, value, detail in sorted(events, key=lambda e: (e[0], e[1])):
                faults.setdefault(step, []).append((category, kind, k, value, detail))
        for j in range(pos.shape[0]):
            t = j * dt_ns
            if clock:
                w.write(CLOCK_TOPIC, t, codec.encode_clock(t))
            w.write(STATES_TOPIC, t, codec.encode_platoon_state(t, j, pos[j], vel[j], acc[j]))
            for k, h in collisions.get(j, ()):
                w.write(
                    EVENTS_TOPIC,
                    t,
                    codec.encode_event(t, j, 0, "collision", k, h, f"vehicle {k} headway {h:.3f} m < vehicle length"),
                )
            for category, kind, k, value, detail in faults.get(j, ()):
                w.write(EVENTS_TOPIC, t, codec.encode_event(t, j, category, kind, k, value, detail))
            for topic, data in sumo.get(j, ()):
                w.write(topic, t, data)
    finally:
        w.close({"backend": "inprocess", "status": "ok"})
    if w.failed is not None:  # a failure during close (a failure while writing raised already)
        raise BagWriteFailed(w.failed)
    return Path(directory)


@dataclass
class TopicInfo:
    name: str
    msgtype: str
    count: int


@dataclass
class BagInfo:
    """What ``platoon bag info`` prints. Counts are always of the messages read (CRCs checked);
    ``source`` is "summary" when they are the summary's (complete), else "stream" (counted up
    to the first unreadable byte)."""

    path: Path
    size: int
    topics: list[TopicInfo]
    start_ns: int
    end_ns: int
    complete: bool
    source: str
    problem: str = ""  # why it is not complete
    files: list[Path] = field(default_factory=list)  # every MCAP file, in order (several: a split bag)

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics)

    @property
    def duration_ns(self) -> int:
        return self.end_ns - self.start_ns


def bag_info(path: str | Path) -> BagInfo:
    """Topics (with zero-message ones), types, counts and time range of a bag.

    Every record is read (CRCs checked), so ``complete`` is exactly ``read_run``'s: a file
    cut short or damaged is counted up to its first unreadable byte and ``complete`` is False.
    """
    scan = _Scan(path)
    for _ in scan.messages(data=False):
        pass
    topics = [TopicInfo(topic, msgtype, scan.counts[cid]) for cid, (topic, msgtype) in scan.channels.items()]
    return BagInfo(
        scan.file,
        scan.size,
        topics,
        scan.start or 0,
        scan.end or 0,
        scan.complete,
        "summary" if scan.complete else "stream",
        "" if scan.complete else scan.problem,
        scan.files,
    )


def run_status(path: str | Path) -> tuple[str, str]:
    """(``custom_data.status``, ``custom_data.reason``) from a bag directory's metadata.yaml.

    ("", "") for a bare .mcap file, a bag whose writer left no metadata.yaml (killed hard:
    the file is then incomplete too) or metadata without these keys (another recorder).
    """
    from platoon_ros.errors import PlatoonError
    from platoon_ros.untrusted import load_yaml_file

    meta = Path(path) / "metadata.yaml"
    if not meta.is_file():
        return "", ""
    try:
        custom = load_yaml_file(meta, "metadata")["rosbag2_bagfile_information"]["custom_data"]
    except (PlatoonError, KeyError, TypeError):
        return "", ""
    if not isinstance(custom, dict):
        return "", ""
    return _one_line(custom.get("status")), _one_line(custom.get("reason"))


def _one_line(value) -> str:
    from platoon_ros.untrusted import show

    if value is None or value == "":
        return ""
    if not isinstance(value, str):
        return show(value, 300)
    line = value.splitlines()[0] if value.strip() else ""
    return line if len(line) <= 300 else line[:297] + "..."


def read_topic(path: str | Path, topic: str) -> list[tuple[int, bytes]]:
    """Every (log_time_ns, data) of one topic, in file order (partial if the file was cut short)."""
    return [(t, data) for _topic, _type, t, data in iter_raw(path, {topic})]


BROADCAST_FIELDS = ("slot", "stamp_ns", "position", "velocity", "acceleration", "command")


def read_broadcasts(path: str | Path, topic: str) -> dict[str, np.ndarray]:
    """The last copy of each slot of one VehicleState topic (a ``/vehicle_<k>/position`` broadcast
    as the channel delivered it): field of ``BROADCAST_FIELDS`` -> array over slots, in slot order."""
    from platoon_ros import codec

    last: dict[int, tuple] = {}
    for _t, data in read_topic(path, topic):
        stamp, _vid, x, v, a, u, slot, frame_id = codec.decode_vehicle_state(data)
        if not frame_id:  # the slot's last copy (the others carry frame_id "more")
            last[slot] = (slot, stamp, x, v, a, u)
    rows = [last[s] for s in sorted(last)]
    cols = list(zip(*rows)) if rows else [()] * len(BROADCAST_FIELDS)
    return {
        name: np.array(col, dtype=np.int64 if i < 2 else float)
        for i, (name, col) in enumerate(zip(BROADCAST_FIELDS, cols))
    }
