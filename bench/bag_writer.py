"""The bag's MCAP writer against mcap's own, in one run: the world's recording pattern (one
PlatoonState, N VehicleState broadcasts and N commands a step, chunks ended every 10 steps as a
run's one-second chunks are), written by ``platoon_ros.bag.mcap_writer.McapWriter`` and by
``mcap.writer.Writer`` into memory, alternated; CPU microseconds per step (medians) and the ratio.

    .venv/bin/python bench/bag_writer.py [--steps 3000] [--vehicles 12] [--repeats 7] [--compression zstd]

Both write the same bytes (test/test_mcap_writer.py); this measures only what that costs.
"""

from __future__ import annotations

import argparse
import io
import os
import statistics
import time

from mcap.writer import CompressionType, Writer

from platoon_ros.bag.mcap_writer import McapWriter

KINDS = {"": CompressionType.NONE, "zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4}


def one(make, steps: int, vehicles: int) -> float:
    """CPU us per step of writing ``steps`` steps with the writer ``make(stream)`` builds."""
    out = io.BytesIO()
    w = make(out)
    w.start(profile="ros2", library="bench")
    schema = w.register_schema(name="platoon_msgs/msg/VehicleState", encoding="ros2msg", data=b"float64 x")
    states = w.register_channel(topic="/world/states", message_encoding="cdr", schema_id=schema, metadata={})
    pos = [w.register_channel(f"/vehicle_{k}/position", "cdr", schema, {}) for k in range(1, vehicles + 1)]
    cmd = [w.register_channel(f"/vehicle_{k}/cmd", "cdr", schema, {}) for k in range(1, vehicles + 1)]
    state, broadcast, command = bytes(40 + 24 * vehicles), bytes(72), bytes(48)
    seq = 0
    t0 = time.process_time()
    for j in range(steps):
        t = j * 100_000_000
        for c in pos:
            w.add_message(c, t, broadcast, t, seq)
            seq += 1
        for c in cmd:
            w.add_message(c, t, command, t, seq)
            seq += 1
        w.add_message(states, t, state, t, seq)
        seq += 1
        if j % 10 == 9:
            w.flush()
    w.finish()
    return (time.process_time() - t0) / steps * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--vehicles", type=int, default=12)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--compression", choices=sorted(KINDS), default="")
    args = ap.parse_args()
    ours, ref = [], []
    for _ in range(args.repeats):
        ours.append(one(lambda s: McapWriter(s, compression=args.compression), args.steps, args.vehicles))
        ref.append(one(lambda s: Writer(s, compression=KINDS[args.compression]), args.steps, args.vehicles))
    mo, mr = statistics.median(ours), statistics.median(ref)
    print(
        f"bag_writer: N={args.vehicles}, {2 * args.vehicles + 1} messages a step, compression "
        f"{args.compression or 'none'}: McapWriter {mo:.1f} us/step, mcap Writer {mr:.1f} us/step, "
        f"ratio {mo / mr:.3f}; load {os.getloadavg()[0]:.1f}"
    )


if __name__ == "__main__":
    main()
