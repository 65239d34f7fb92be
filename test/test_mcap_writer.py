"""bag.mcap_writer.McapWriter against the reference, mcap's own Writer (mcap 1.6, default options):
the same calls give the same bytes, for random call sequences with every compression, chunks
ended by size and by flush, messages out of time order, empty and large payloads."""

from __future__ import annotations

import io
import random

import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from platoon_ros.bag.mcap_writer import McapWriter

KINDS = {"": CompressionType.NONE, "zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4}


def _script(seed: int) -> list[tuple]:
    """A random sequence of writer calls: schemas and channels first and between messages,
    messages of random size and time (sometimes earlier than the one before), flushes."""
    rng = random.Random(seed)
    calls: list[tuple] = [("start", "ros2", "platoon_ros")]
    schemas = channels = 0
    t = 10**9
    for _ in range(rng.randint(1, 3)):
        schemas += 1
        calls.append(
            ("schema", f"pkg/msg/T{schemas}", "ros2msg", bytes(rng.randrange(256) for _ in range(rng.randint(0, 300))))
        )
    for _ in range(rng.randint(1, 6)):
        channels += 1
        calls.append(
            ("channel", f"/topic_{channels}", "cdr", rng.randint(1, schemas), {"offered_qos_profiles": "- depth: 1\n"})
        )
    for seq in range(rng.randint(0, 3000)):
        roll = rng.random()
        if roll < 0.01:
            calls.append(("flush",))
        elif roll < 0.012:
            channels += 1
            calls.append(("channel", f"/late_{channels}", "cdr", rng.randint(1, schemas), {}))
        else:
            t += rng.choice((0, 1, 100_000_000, 100_000_000, -50_000_000))
            size = rng.choice((0, 8, 40, 64, 400, rng.randint(0, 5000)))
            data = bytes(rng.randrange(256) for _ in range(size))
            calls.append(("message", rng.randint(1, channels), max(t, 0), data, max(t, 0) + rng.randint(0, 9), seq))
    calls.append(("finish",))
    return calls


def _play(writer, calls: list[tuple]) -> None:
    for call in calls:
        kind, args = call[0], call[1:]
        if kind == "start":
            writer.start(profile=args[0], library=args[1])
        elif kind == "schema":
            writer.register_schema(name=args[0], encoding=args[1], data=args[2])
        elif kind == "channel":
            writer.register_channel(topic=args[0], message_encoding=args[1], schema_id=args[2], metadata=args[3])
        elif kind == "message":
            writer.add_message(args[0], args[1], args[2], args[3], args[4])
        elif kind == "flush":
            writer.flush()
        else:
            writer.finish()


def _both(calls: list[tuple], compression: str, chunk_size: int) -> tuple[bytes, bytes]:
    ref, ours = io.BytesIO(), io.BytesIO()
    _play(Writer(ref, chunk_size=chunk_size, compression=KINDS[compression]), calls)
    _play(McapWriter(ours, chunk_size=chunk_size, compression=compression), calls)
    return ref.getvalue(), ours.getvalue()


@pytest.mark.parametrize("compression", ["", "zstd", "lz4"])
@pytest.mark.parametrize("seed", range(6))
def test_the_same_bytes_as_mcaps_writer(seed: int, compression: str) -> None:
    chunk_size = (1 << 20, 4096, 200, 1)[seed % 4]  # one big chunk, many, one per message or two
    ref, ours = _both(_script(seed), compression, chunk_size)
    assert ours == ref


def test_a_file_with_no_message_and_a_flush_before_any() -> None:
    calls = [("start", "ros2", "x"), ("flush",), ("schema", "a/msg/B", "ros2msg", b"int32 x"), ("flush",), ("finish",)]
    ref, ours = _both(calls, "", 1 << 20)
    assert ours == ref


def test_what_it_writes_reads_back_in_mcaps_reader() -> None:
    """Not only equal bytes: the file is whole (every CRC checked by mcap's reader, the summary's
    counts) and holds the messages it was given, by time."""
    calls = _script(11)
    out = io.BytesIO()
    _play(McapWriter(out, chunk_size=4096, compression="zstd"), calls)
    sent = sorted((c[2], c[5], c[3]) for c in calls if c[0] == "message")
    out.seek(0)
    reader = make_reader(out, validate_crcs=True)
    got = sorted((m.log_time, m.sequence, m.data) for _s, _c, m in reader.iter_messages())
    assert got == sent
    stats = reader.get_summary().statistics
    assert stats.message_count == len(sent)
    assert stats.chunk_count >= 2
