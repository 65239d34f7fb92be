"""Reading a bag's MCAP files: which files (a split bag's in order), one checked streaming pass
(:class:`_Scan`, the one definition of a *complete* bag) and :data:`iter_raw` over it."""

from __future__ import annotations

import os
import struct
from collections.abc import Container, Iterator
from pathlib import Path
from typing import Any

from mcap.stream_reader import StreamReader

from platoon_ros.bag.errors import BagError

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
    from platoon_ros.untrusted import MAX_METADATA_BYTES, load_yaml_file, show, show_path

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
            info = load_yaml_file(meta, "metadata.yaml", max_bytes=MAX_METADATA_BYTES)["rosbag2_bagfile_information"]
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
