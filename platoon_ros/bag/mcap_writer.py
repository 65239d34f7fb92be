"""An MCAP writer whose message path is one ``struct.pack``: the file it writes is byte for byte
the one ``mcap.writer.Writer`` (mcap 1.6, its default options) writes for the same calls.

Why: the bag is written on the world's step path, ~25 messages a step, and mcap's ``Writer``
spends ~3.7 us on each (a ``Message`` dataclass and seven small writes into a ``BytesIO``):
~90 us of a ~750 us lockstep step of 12 vehicles (bench/FINDINGS.md, "Wave 6"). Here a message
is one pack and two list appends. The rare records (header, schemas, channels, chunks, indexes,
summary) are mcap's own public record classes (``mcap.records``), written with its
``RecordBuilder``, so only the message and message-index layouts are spelled out here, from the
MCAP specification (https://mcap.dev/spec). ``test/test_mcap_writer.py`` holds the two writers
to the same bytes for random call sequences, every compression, chunk ends by size and by flush.

Supported: what :class:`platoon_ros.bag.BagWriter` calls (``start``, ``register_schema``,
``register_channel``, ``add_message``, ``flush``, ``finish``) with chunking, every index, the
repeated schemas and channels, statistics, summary offsets and CRCs (mcap's defaults; no data
section CRC, as mcap's default). The stream must be new (written from its start).
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Callable
from typing import IO, Any

from mcap.data_stream import RecordBuilder
from mcap.exceptions import UnsupportedCompressionError
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.writer import MCAP0_MAGIC

# Message record: opcode, record length, channel id, sequence, log time, publish time (then the data)
_MESSAGE = struct.Struct("<BQHIQQ")
_MESSAGE_FIELDS = 22  # the message record's bytes before its data
_FOOTER_PREFIX = struct.Struct("<BQQQ")  # what the footer's CRC covers after the summary


def _compressor(compression: str) -> Callable[[bytes], bytes] | None:
    """The chunk compressor mcap uses for ``compression`` ("", "zstd", "lz4")."""
    if compression == "zstd":
        try:
            import zstandard
        except ImportError:
            raise UnsupportedCompressionError("zstandard") from None
        return zstandard.compress
    if compression == "lz4":
        try:
            import lz4.frame  # type: ignore[import-untyped]
        except ImportError:
            raise UnsupportedCompressionError("lz4") from None
        return lz4.frame.compress
    return None


class McapWriter:
    """Write an MCAP file to ``stream``: chunks of at most about ``chunk_size`` bytes (a chunk
    ends after the message that takes it past ``chunk_size``, or at :meth:`flush`), compressed
    with ``compression`` ("", "zstd" or "lz4")."""

    def __init__(self, stream: IO[bytes] | Any, chunk_size: int = 1 << 20, compression: str = ""):
        self._stream = stream
        self._chunk_size = chunk_size
        self._compression = compression
        self._compress = _compressor(compression)
        self._offset = 0  # bytes written to the stream
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._chunk_indexes: list[ChunkIndex] = []
        # the open chunk: its records, their length, per channel (log time, offset) pairs flat
        self._chunk: list[bytes] = []
        self._chunk_len = 0
        self._chunk_messages = 0
        self._chunk_start_time = 0
        self._chunk_end_time = 0
        self._index: dict[int, list[int]] = {}
        # the statistics record's figures (its per-channel counts in first-message order)
        self._message_count = 0
        self._start_time = 0
        self._end_time = 0
        self._channel_counts: dict[int, int] = {}
        self.chunk_count = 0

    def _write(self, data: bytes) -> None:
        self._stream.write(data)
        self._offset += len(data)

    def start(self, profile: str = "", library: str = "") -> None:
        builder = RecordBuilder()
        Header(profile, library).write(builder)
        self._write(MCAP0_MAGIC + builder.end())

    def _add_record(self, record: Schema | Channel) -> None:
        builder = RecordBuilder()
        record.write(builder)
        data = builder.end()
        self._chunk.append(data)
        self._chunk_len += len(data)
        if self._chunk_len > self._chunk_size:
            self._end_chunk()

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        schema_id = len(self._schemas) + 1
        self._schemas[schema_id] = schema = Schema(id=schema_id, data=data, encoding=encoding, name=name)
        self._add_record(schema)
        return schema_id

    def register_channel(
        self, topic: str, message_encoding: str, schema_id: int, metadata: dict[str, str] | None = None
    ) -> int:
        channel_id = len(self._channels) + 1
        self._channels[channel_id] = channel = Channel(
            id=channel_id, topic=topic, message_encoding=message_encoding, schema_id=schema_id, metadata=metadata or {}
        )
        self._add_record(channel)
        return channel_id

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0) -> None:
        record = _MESSAGE.pack(0x05, _MESSAGE_FIELDS + len(data), channel_id, sequence, log_time, publish_time)
        # the file's, then the open chunk's, time range: spelled out, since min()/max() here cost
        # half this method's time (bench/bag_writer.py: 17.5 -> 26.7 us a step)
        if self._message_count:
            if log_time < self._start_time:
                self._start_time = log_time
        else:
            self._start_time = log_time
        if log_time > self._end_time:
            self._end_time = log_time
        self._message_count += 1
        counts = self._channel_counts
        counts[channel_id] = counts.get(channel_id, 0) + 1
        if self._chunk_messages:
            if log_time < self._chunk_start_time:
                self._chunk_start_time = log_time
        else:
            self._chunk_start_time = log_time
        if log_time > self._chunk_end_time:
            self._chunk_end_time = log_time
        pairs = self._index.get(channel_id)
        if pairs is None:
            pairs = self._index[channel_id] = []
        pairs += (log_time, self._chunk_len)
        self._chunk_messages += 1
        self._chunk.append(record)
        self._chunk.append(data)
        self._chunk_len += _MESSAGE_FIELDS + 9 + len(data)
        if self._chunk_len > self._chunk_size:
            self._end_chunk()

    def _end_chunk(self) -> None:
        """Write the open chunk and its message indexes (a chunk without messages stays open)."""
        if not self._chunk_messages:
            return
        self.chunk_count += 1
        chunk_data = b"".join(self._chunk)
        data = chunk_data if self._compress is None else self._compress(chunk_data)
        builder = RecordBuilder()
        Chunk(
            compression=self._compression,
            data=data,
            message_start_time=self._chunk_start_time,
            message_end_time=self._chunk_end_time,
            uncompressed_crc=zlib.crc32(chunk_data),
            uncompressed_size=len(chunk_data),
        ).write(builder)
        chunk_record = builder.end()
        chunk_start = self._offset
        index_start = chunk_start + len(chunk_record)
        offsets = {}
        parts = [chunk_record]
        index_len = 0
        for channel_id, pairs in self._index.items():
            offsets[channel_id] = index_start + index_len
            n = len(pairs)
            parts.append(struct.pack(f"<BQHI{n}Q", Opcode.MESSAGE_INDEX, 6 + 8 * n, channel_id, 8 * n, *pairs))
            index_len += 15 + 8 * n
        self._write(b"".join(parts))
        self._chunk_indexes.append(
            ChunkIndex(
                message_start_time=self._chunk_start_time,
                message_end_time=self._chunk_end_time,
                chunk_start_offset=chunk_start,
                chunk_length=len(chunk_record),
                message_index_offsets=offsets,
                message_index_length=index_len,
                compression=self._compression,
                compressed_size=len(data),
                uncompressed_size=len(chunk_data),
            )
        )
        self._chunk = []
        self._chunk_len = 0
        self._chunk_messages = 0
        self._chunk_start_time = self._chunk_end_time = 0
        self._index = {}

    def flush(self) -> None:
        """End the open chunk (if it holds a message) and flush the stream (no fsync)."""
        self._end_chunk()
        self._stream.flush()

    def finish(self) -> None:
        """The data end, the summary (schemas, channels, statistics, chunk, attachment and
        metadata indexes, summary offsets), the footer and the closing magic. The stream stays open."""
        self._end_chunk()
        builder = RecordBuilder()
        DataEnd(0).write(builder)
        self._write(builder.end())
        summary_start = self._offset
        summary = RecordBuilder()
        offsets = []

        def group(opcode: Opcode, records: list[Any]) -> None:
            start = summary.count
            for record in records:
                record.write(summary)
            offsets.append(
                SummaryOffset(
                    group_opcode=opcode, group_start=summary_start + start, group_length=summary.count - start
                )
            )

        group(Opcode.SCHEMA, list(self._schemas.values()))
        group(Opcode.CHANNEL, list(self._channels.values()))
        statistics = Statistics(
            message_count=self._message_count,
            schema_count=len(self._schemas),
            channel_count=len(self._channels),
            attachment_count=0,
            metadata_count=0,
            chunk_count=self.chunk_count,
            message_start_time=self._start_time,
            message_end_time=self._end_time,
            channel_message_counts=dict(self._channel_counts),
        )
        group(Opcode.STATISTICS, [statistics])
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        group(Opcode.ATTACHMENT_INDEX, [])
        group(Opcode.METADATA_INDEX, [])
        offset_start = summary_start + summary.count
        for offset in offsets:
            offset.write(summary)
        summary_data = summary.end()
        crc = zlib.crc32(summary_data)
        crc = zlib.crc32(_FOOTER_PREFIX.pack(Opcode.FOOTER, 20, summary_start, offset_start), crc)
        footer = RecordBuilder()
        Footer(summary_start=summary_start, summary_offset_start=offset_start, summary_crc=crc).write(footer)
        self._write(summary_data + footer.end() + MCAP0_MAGIC)
