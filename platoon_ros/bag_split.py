"""A bag split into several MCAP files, as ``ros2 bag record --max-bag-size/--max-bag-duration`` does.

One rosbag2 directory, files ``<name>_0.mcap``, ``<name>_1.mcap``, ... each a whole MCAP file
(its own schemas, channels, summary), all listed in one ``metadata.yaml`` (``relative_file_paths``
and ``files`` with each file's start, duration and count). A file ends before the first message
that would make it longer than ``max_duration_ns`` of log time, or after it has reached
``max_bytes`` (checked as chunks end, so a file is ``max_bytes`` plus at most one chunk). The run
bag writer (:func:`platoon_ros.bag.write_run`) never splits.
"""

from __future__ import annotations

from pathlib import Path

import yaml

from platoon_ros.bag.mcap_writer import McapWriter
from platoon_ros.bag.writer import BagWriter, _CountingFile
from platoon_ros.msgdefs import message_definition


class SplitBagWriter(BagWriter):
    """:class:`platoon_ros.bag.BagWriter` that starts a new MCAP file at a size or duration."""

    def __init__(
        self,
        directory: str | Path,
        compression: str | None = None,
        chunk_size: int = 1 << 20,
        max_bytes: int | None = None,
        max_duration_ns: int | None = None,
        **kw,
    ):
        super().__init__(directory, compression, chunk_size=chunk_size, **kw)
        self.max_bytes = max_bytes
        self.max_duration_ns = max_duration_ns
        self._chunk_size = chunk_size
        self._files: list[dict] = []  # the finished files: path, start, end, count
        self._file_first: int | None = None
        self._file_last: int | None = None
        self._file_count = 0

    def _full(self, timestamp_ns: int) -> bool:
        if self._file_count == 0:
            return False
        first = timestamp_ns if self._file_first is None else self._file_first
        if self.max_duration_ns is not None and timestamp_ns - first >= self.max_duration_ns:
            return True
        return self.max_bytes is not None and self._out.written >= self.max_bytes

    def write(self, topic: str, timestamp_ns: int, data: bytes, publish_time_ns: int | None = None) -> None:
        if self.failed is None and self._full(timestamp_ns):
            self._guard(self._roll)
        super().write(topic, timestamp_ns, data, publish_time_ns)
        if self._file_first is None or timestamp_ns < self._file_first:
            self._file_first = timestamp_ns
        if self._file_last is None or timestamp_ns > self._file_last:
            self._file_last = timestamp_ns
        self._file_count += 1

    def _file_entry(self) -> dict:
        start = self._file_first or 0
        return {
            "path": self.file_name,
            "starting_time": {"nanoseconds_since_epoch": start},
            "duration": {"nanoseconds": (self._file_last or 0) - start},
            "message_count": self._file_count,
        }

    def _roll(self) -> None:
        """Finish the open file (summary, fsync) and start the next with every schema and channel."""
        self._finish()  # BagWriter's: summary, fsync, close; every message so far is durable
        self._files.append(self._file_entry())
        self.file_name = f"{self.directory.name}_{len(self._files)}.mcap"
        self._file = open(self.directory / self.file_name, "wb")
        self._out = _CountingFile(self._file)
        self._writer = McapWriter(self._out, chunk_size=self._chunk_size, compression=self.compression)
        self._writer.start(profile="ros2", library="platoon_ros")
        self._schemas = {}
        for topic, meta in self._topics.items():
            msgtype = meta["type"]
            if msgtype not in self._schemas:
                self._schemas[msgtype] = self._writer.register_schema(
                    name=msgtype, encoding="ros2msg", data=message_definition(msgtype).encode()
                )
            self._channels[topic] = self._writer.register_channel(
                topic=topic,
                message_encoding="cdr",
                schema_id=self._schemas[msgtype],
                metadata={"offered_qos_profiles": yaml.safe_dump(meta["offered_qos_profiles"], sort_keys=False)},
            )
        self._pos = self._out.written
        self._chunk_start = None
        self._file_first = self._file_last = None
        self._file_count = 0

    def _write_metadata(self, counts: dict[str, int], custom_data: dict[str, str]) -> None:
        super()._write_metadata(counts, custom_data)
        files = [*self._files, self._file_entry()]
        meta = self.directory / "metadata.yaml"
        text = yaml.safe_load(meta.read_text())  # our own file, just written
        info = text["rosbag2_bagfile_information"]
        info["relative_file_paths"] = [f["path"] for f in files]
        info["files"] = files
        tmp = self.directory / "metadata.yaml.tmp"
        try:
            tmp.write_text(yaml.safe_dump(text, sort_keys=False))
            tmp.replace(meta)
        except OSError:
            tmp.unlink(missing_ok=True)  # ours, half written
            raise
