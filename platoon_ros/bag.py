"""rosbag2 bags: a directory with ``metadata.yaml`` (format version 9) and one MCAP file.

:class:`BagWriter` takes already-serialized CDR messages and writes them as they are
(never deserializing), in chunks, optionally zstd-compressed. Every complete chunk of
an MCAP file is readable even if the writer dies before ``close``. :func:`read_run`
reads a run's ``/world/states`` and ``/world/scenario`` back into arrays.
"""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from mcap.writer import CompressionType, Writer

from platoon_ros.msgdefs import message_definition

STATES_TOPIC = "/world/states"
SCENARIO_TOPIC = "/world/scenario"
EVENTS_TOPIC = "/world/events"
CLOCK_TOPIC = "/clock"

PLATOON_STATE = "platoon_msgs/msg/PlatoonState"
VEHICLE_STATE = "platoon_msgs/msg/VehicleState"
ACCELERATION_COMMAND = "platoon_msgs/msg/AccelerationCommand"
WORLD_EVENT = "platoon_msgs/msg/WorldEvent"
STRING = "std_msgs/msg/String"
CLOCK = "rosgraph_msgs/msg/Clock"


class BagError(Exception):
    """A bag could not be written or read; ``str(err)`` is a one-line explanation."""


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
            "history": self.history, "depth": self.depth, "reliability": self.reliability,
            "durability": self.durability, "deadline": zero, "lifespan": zero,
            "liveliness": "automatic", "liveliness_lease_duration": zero,
            "avoid_ros_namespace_conventions": False,
        }


TRANSIENT_LOCAL = Qos(durability="transient_local", depth=1)


class BagWriter:
    """Write a rosbag2 (MCAP) bag into ``directory``, which must not exist or be empty."""

    def __init__(self, directory: str | Path, compression: str | None = None, chunk_size: int = 1 << 20):
        self.directory = Path(directory)
        if self.directory.exists() and (not self.directory.is_dir() or any(self.directory.iterdir())):
            raise BagError(f"output {str(self.directory)!r} exists and is not an empty directory")
        if compression not in (None, "none", "zstd", "lz4"):
            raise BagError(f"compression {compression!r}: must be none, zstd or lz4")
        self.directory.mkdir(parents=True, exist_ok=True)
        self.file_name = f"{self.directory.name}_0.mcap"
        self._file = open(self.directory / self.file_name, "wb")
        kind = {None: CompressionType.NONE, "none": CompressionType.NONE, "zstd": CompressionType.ZSTD,
                "lz4": CompressionType.LZ4}[compression]
        self.compression = "" if kind == CompressionType.NONE else compression
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=kind)
        self._writer.start(profile="ros2", library="platoon_ros")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._topics: dict[str, dict] = {}
        self._counts: dict[str, int] = {}
        self._first: int | None = None
        self._last: int | None = None
        self._sequence = 0
        self.closed = False

    def add_topic(self, topic: str, msgtype: str, qos: Qos = Qos()) -> None:
        if topic in self._channels:
            return
        if msgtype not in self._schemas:
            self._schemas[msgtype] = self._writer.register_schema(
                name=msgtype, encoding="ros2msg", data=message_definition(msgtype).encode())
        qos_text = yaml.safe_dump([qos.as_dict()], sort_keys=False)
        self._channels[topic] = self._writer.register_channel(
            topic=topic, message_encoding="cdr", schema_id=self._schemas[msgtype],
            metadata={"offered_qos_profiles": qos_text})
        self._topics[topic] = {"name": topic, "type": msgtype, "serialization_format": "cdr",
                               "offered_qos_profiles": [qos.as_dict()], "type_description_hash": ""}
        self._counts[topic] = 0

    def write(self, topic: str, timestamp_ns: int, data: bytes, publish_time_ns: int | None = None) -> None:
        self._writer.add_message(channel_id=self._channels[topic], log_time=timestamp_ns, data=data,
                                 publish_time=timestamp_ns if publish_time_ns is None else publish_time_ns,
                                 sequence=self._sequence)
        self._sequence += 1
        self._counts[topic] += 1
        if self._first is None or timestamp_ns < self._first:
            self._first = timestamp_ns
        if self._last is None or timestamp_ns > self._last:
            self._last = timestamp_ns

    def counts(self) -> dict[str, int]:
        return dict(self._counts)

    def flush(self) -> None:
        """End the open chunk (if it holds messages) and push the file to the OS.

        After this, everything written so far is in complete chunks on disk, so a writer
        killed hard loses only what came later. Uses mcap 1.6's chunk finaliser (pinned).
        """
        finalize = getattr(self._writer, "_Writer__finalize_chunk", None)
        if finalize is not None and not self.closed:
            finalize()
        if not self.closed:
            self._file.flush()

    def close(self, custom_data: dict[str, str] | None = None) -> Path:
        """Finish the MCAP file (summary, index) and write metadata.yaml. Idempotent."""
        if self.closed:
            return self.directory
        self._writer.finish()
        self._file.flush()
        os.fsync(self._file.fileno())
        self._file.close()
        self.closed = True
        start = self._first or 0
        duration = (self._last or 0) - start
        total = sum(self._counts.values())
        info = {
            "version": 9,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": total,
            "topics_with_message_count": [
                {"topic_metadata": self._topics[t], "message_count": self._counts[t]} for t in self._topics
            ],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [self.file_name],
            "files": [{"path": self.file_name, "starting_time": {"nanoseconds_since_epoch": start},
                       "duration": {"nanoseconds": duration}, "message_count": total}],
            "custom_data": dict(custom_data or {}),
            "ros_distro": "kilted",
        }
        text = yaml.safe_dump({"rosbag2_bagfile_information": info}, sort_keys=False)
        tmp = self.directory / "metadata.yaml.tmp"
        tmp.write_text(text)
        tmp.replace(self.directory / "metadata.yaml")
        return self.directory


@dataclass
class RecordedRun:
    """A run read back from a bag. Arrays have shape (states, count)."""

    path: Path
    scenario: dict
    step: np.ndarray
    time: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    events: list[dict] = field(default_factory=list)
    complete: bool = True


def mcap_file(path: str | Path) -> Path:
    """The MCAP file of a bag directory (or the file itself): a regular file, never a FIFO or
    device (opening one would block or read forever); metadata.yaml is read within
    ``platoon_ros.untrusted``'s bounds."""
    from platoon_ros.errors import InputError
    from platoon_ros.untrusted import load_yaml_file, show, show_path

    path = Path(path)
    kind = _file_kind(path)
    if kind == "file":
        return path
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
        if not isinstance(files, list) or not files or not isinstance(files[0], str) \
                or _file_kind(path / files[0]) != "file":
            raise BagError(f"bag {show_path(path)}: metadata.yaml names {show(files)}, which is not a regular "
                           f"file in the directory")
        return path / files[0]
    found = sorted(path.glob("*.mcap"))
    if not found:
        raise BagError(f"bag {show_path(path)}: no metadata.yaml and no .mcap file")
    if _file_kind(found[0]) != "file":
        raise BagError(f"bag {show_path(path)}: {show(found[0].name)} is not a regular file (a FIFO, socket or "
                       f"device)")
    return found[0]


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


def iter_raw(path: str | Path, topics: set[str] | None = None):
    """Yield (topic, msgtype, log_time_ns, data) in file order, streaming.

    A file cut short (a writer killed hard, a truncated copy) yields every message of its
    complete chunks and then stops; ``iter_raw.last_complete`` tells which happened.
    """
    from mcap.exceptions import McapError
    from mcap.records import Channel, Footer, Message, Schema
    from mcap.stream_reader import StreamReader

    f = mcap_file(path)
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, str]] = {}
    complete = False
    with open(f, "rb") as stream:
        try:
            # CRCs checked: a chunk with damaged bytes ends the read like a cut (complete = False);
            # no record is larger than the file, so a damaged length cannot ask for gigabytes
            for record in StreamReader(_BoundedFile(stream), skip_magic=False, validate_crcs=True,
                                       record_size_limit=f.stat().st_size).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record.name
                elif isinstance(record, Channel):
                    channels[record.id] = (record.topic, schemas.get(record.schema_id, ""))
                elif isinstance(record, Message):
                    topic, msgtype = channels[record.channel_id]
                    if topics is None or topic in topics:
                        yield topic, msgtype, record.log_time, record.data
                elif isinstance(record, Footer):
                    complete = True
        except (McapError, EOFError, ValueError, KeyError, OSError, struct.error) as err:
            if not channels and not schemas:
                raise BagError(f"bag {str(path)!r}: not a readable MCAP file ({type(err).__name__})") from None
            complete = False
    iter_raw.last_complete = complete


iter_raw.last_complete = True


def read_run(path: str | Path) -> RecordedRun:
    """A run's scenario and ``/world/states`` as arrays.

    Partial (``complete`` False) if the bag was cut short or damaged: then the arrays hold the
    consecutive steps read before the first missing one, never a run with a hole in it.
    """
    from platoon_ros import cdr

    scenario_text = None
    steps, stamps, xs, vs, accs = [], [], [], [], []
    events: list[dict] = []
    expected = {STATES_TOPIC: PLATOON_STATE, SCENARIO_TOPIC: STRING, EVENTS_TOPIC: WORLD_EVENT}
    for n, (topic, msgtype, _t, data) in enumerate(iter_raw(path, set(expected))):
        if msgtype != expected[topic]:
            raise BagError(f"bag {str(path)!r}: {topic} has type {msgtype!r}, not {expected[topic]}")
        try:
            if topic == STATES_TOPIC:
                stamp, step, x, v, a = cdr.decode_platoon_state(data)
                steps.append(step)
                stamps.append(stamp)
                xs.append(x)
                vs.append(v)
                accs.append(a)
            elif topic == SCENARIO_TOPIC and scenario_text is None:
                scenario_text = _decode_string(data)
            elif topic == EVENTS_TOPIC:
                events.append(_decode_event(data))
        except Exception as err:  # any decoding failure of bytes that are not what the schema says
            raise BagError(f"bag {str(path)!r}: message {n} on {topic} is not valid CDR "
                           f"({type(err).__name__})") from None
    complete = iter_raw.last_complete
    if scenario_text is None:
        raise BagError(f"bag {str(path)!r}: no {SCENARIO_TOPIC} message (not a platoon_ros run?)")
    if not xs:
        raise BagError(f"bag {str(path)!r}: no {STATES_TOPIC} messages")
    try:
        scenario = yaml.safe_load(scenario_text)
    except yaml.YAMLError:
        scenario = None
    if not isinstance(scenario, dict):
        raise BagError(f"bag {str(path)!r}: {SCENARIO_TOPIC} does not hold a scenario mapping")
    if len({len(x) for x in xs}) != 1:
        raise BagError(f"bag {str(path)!r}: {STATES_TOPIC} messages disagree on the number of vehicles")
    order = np.argsort(np.asarray(steps), kind="stable")
    gaps = np.flatnonzero(np.diff(np.asarray(steps)[order]) != 1)
    if gaps.size:  # a skipped (damaged) chunk: keep the consecutive prefix and say it is partial
        order = order[:gaps[0] + 1]
        complete = False
    return RecordedRun(
        path=Path(path), scenario=scenario, step=np.asarray(steps)[order],
        time=np.asarray(stamps, dtype=np.int64)[order] / 1e9,
        position=np.vstack(xs)[order], velocity=np.vstack(vs)[order], acceleration=np.vstack(accs)[order],
        events=events, complete=complete,
    )


def _decode_string(data: bytes) -> str:
    import struct

    (n,) = struct.unpack_from("<I", data, 4)
    return bytes(data[8:8 + n - 1]).decode()


def _decode_event(data: bytes) -> dict:
    from platoon_ros.msgdefs import decode

    msg = decode(WORLD_EVENT, data)
    return {"step": msg.step, "category": msg.category, "kind": msg.kind, "vehicle_id": msg.vehicle_id,
            "value": msg.value, "detail": msg.detail}


def write_run(result, directory: str | Path, compression: str | None = None, run: int = 0,
              clock: bool = False) -> Path:
    """Write an in-process run (``engine.RunResult``) as the ROS runtime records it.

    ``/world/scenario`` first (stamp 0), then ``/world/states`` for steps 0..steps, with
    collisions on ``/world/events`` at the step they happen.
    """
    from platoon_ros import cdr
    from platoon_ros.scenario import dump

    s = result.scenario
    dt_ns = int(round(s["simulation"]["dt"] * 1e9))
    w = BagWriter(directory, compression)
    try:
        w.add_topic(SCENARIO_TOPIC, STRING, TRANSIENT_LOCAL)
        w.add_topic(STATES_TOPIC, PLATOON_STATE)
        w.add_topic(EVENTS_TOPIC, WORLD_EVENT)
        if clock:
            w.add_topic(CLOCK_TOPIC, CLOCK)
        w.write(SCENARIO_TOPIC, 0, cdr.string(dump(s)))
        pos, vel, acc = result.position[:, run], result.velocity[:, run], result.acceleration[:, run]
        collisions: dict[int, list] = {}
        for r, step, k, h in result.collisions:
            if r == run:
                collisions.setdefault(step, []).append((k, h))
        faults: dict[int, list] = {}  # injected faults and the reactions to them, as the world records them
        if s.get("faults"):
            from platoon_ros.model.faults import FaultPlan

            for step, category, kind, k, value, detail in FaultPlan.from_scenario(s).timeline():
                faults.setdefault(step, []).append((category, kind, k, value, detail))
        for j in range(pos.shape[0]):
            t = j * dt_ns
            if clock:
                w.write(CLOCK_TOPIC, t, cdr.clock(t))
            w.write(STATES_TOPIC, t, cdr.platoon_state(t, j, pos[j], vel[j], acc[j]))
            for k, h in collisions.get(j, ()):
                w.write(EVENTS_TOPIC, t, cdr.world_event(
                    t, j, 0, "collision", k, h, f"vehicle {k} headway {h:.3f} m < vehicle length"))
            for category, kind, k, value, detail in faults.get(j, ()):
                w.write(EVENTS_TOPIC, t, cdr.world_event(t, j, category, kind, k, value, detail))
    finally:
        w.close({"backend": "inprocess"})
    return Path(directory)


@dataclass
class TopicInfo:
    name: str
    msgtype: str
    count: int


@dataclass
class BagInfo:
    """What ``platoon bag info`` prints. ``source`` is "summary" (read from the MCAP summary
    section) or "stream" (every record read, for a file without a usable summary)."""

    path: Path
    size: int
    topics: list[TopicInfo]
    start_ns: int
    end_ns: int
    complete: bool
    source: str

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics)

    @property
    def duration_ns(self) -> int:
        return self.end_ns - self.start_ns


def bag_info(path: str | Path) -> BagInfo:
    """Topics (with zero-message ones), types, counts and time range of a bag.

    Counts come from the MCAP summary's statistics when the file has them; a file cut
    short (no footer or summary) is streamed instead, and ``complete`` is False.
    """
    from mcap.reader import SeekingReader

    f = mcap_file(path)
    size = f.stat().st_size
    try:
        with open(f, "rb") as stream:
            summary = SeekingReader(_BoundedFile(stream), record_size_limit=size).get_summary()
    except Exception:  # no footer or summary (cut short, not MCAP): stream it instead
        summary = None
    if summary is not None and summary.statistics is not None:
        st = summary.statistics
        schemas = {sid: s.name for sid, s in summary.schemas.items()}
        topics = [TopicInfo(c.topic, schemas.get(c.schema_id, ""), st.channel_message_counts.get(cid, 0))
                  for cid, c in sorted(summary.channels.items())]
        start, end = (st.message_start_time, st.message_end_time) if st.message_count else (0, 0)
        return BagInfo(f, size, topics, start, end, True, "summary")
    return _streamed_info(path, f, size)


def _streamed_info(path, f: Path, size: int) -> BagInfo:
    from mcap.exceptions import McapError
    from mcap.records import Channel, Footer, Message, Schema
    from mcap.stream_reader import StreamReader

    schemas: dict[int, str] = {}
    channels: dict[int, TopicInfo] = {}
    start = end = None
    complete = False
    with open(f, "rb") as stream:
        try:
            for record in StreamReader(_BoundedFile(stream), skip_magic=False, validate_crcs=True,
                                       record_size_limit=size).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record.name
                elif isinstance(record, Channel):
                    channels.setdefault(record.id, TopicInfo(record.topic, schemas.get(record.schema_id, ""), 0))
                elif isinstance(record, Message):
                    channels[record.channel_id].count += 1
                    start = record.log_time if start is None else min(start, record.log_time)
                    end = record.log_time if end is None else max(end, record.log_time)
                elif isinstance(record, Footer):
                    complete = True
        except (McapError, EOFError, ValueError, KeyError, OSError, struct.error):
            if not channels and not schemas:
                raise BagError(f"bag {str(path)!r}: not an MCAP file, or cut short before its first "
                               f"complete chunk") from None
    return BagInfo(f, size, list(channels.values()), start or 0, end or 0, complete, "stream")


def read_topic(path: str | Path, topic: str) -> list[tuple[int, bytes]]:
    """Every (log_time_ns, data) of one topic, in file order (partial if the file was cut short)."""
    return [(t, data) for _topic, _type, t, data in iter_raw(path, {topic})]
