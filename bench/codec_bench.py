"""Does a hand-written encoder or decoder of :mod:`platoon_ros.codec` pay? Each against the public one.

For every message type: the cost of one encode and one decode through the codec (hand-written
for VehicleState, AccelerationCommand and PlatoonState; rosbags' ``serialize_cdr`` for the
others), through rosbags' public ``serialize_cdr`` / ``deserialize_cdr`` (message objects
built per call, as a caller would), and through rclpy's ``serialize_message`` /
``deserialize_message`` where rclpy is importable. Plus the decode of a 1-hour bag's states
(36 000 PlatoonStates of 12 vehicles) both ways. Medians of repeats, in microseconds per
message (seconds for the bag). Not a test: nothing here asserts a speed.

    .venv/bin/python bench/codec_bench.py [--quick]     # prints the table
"""

from __future__ import annotations

import statistics
import sys
import time

NS = 1_000_000_000


def _per_call_us(fn, n: int, repeats: int) -> list[float]:
    fn()  # warm (rosbags compiles its serializers on first use)
    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(n):
            fn()
        out.append((time.perf_counter() - t) / n * 1e6)
    return out


def _cases():
    """(type, codec encode, codec decode, rosbags encode, rosbags decode, rclpy encode, rclpy decode)."""
    from platoon_ros import codec

    ts = codec.typestore()  # rosbags' Kilted store with our types (public API only)
    T, H = ts.types["builtin_interfaces/msg/Time"], ts.types["std_msgs/msg/Header"]

    def header(stamp_ns):
        sec, nsec = divmod(stamp_ns, NS)
        return H(stamp=T(sec=sec, nanosec=nsec), frame_id="")

    import numpy as np

    pos, vel, acc = np.linspace(0, 230, 12), np.full(12, 7.5), np.zeros(12)
    made = {
        "VehicleState": (
            lambda: codec.encode_vehicle_state(12_300_000_000, 7, 101.5, 7.25, -0.125, -0.25, 123),
            codec.decode_vehicle_state,
            lambda: ts.types[codec.VEHICLE_STATE](
                header=header(12_300_000_000),
                vehicle_id=7,
                position=101.5,
                velocity=7.25,
                acceleration=-0.125,
                command=-0.25,
                step=123,
            ),
            codec.VEHICLE_STATE,
        ),
        "AccelerationCommand": (
            lambda: codec.encode_command(12_300_000_000, 7, 123, -0.125, b"povm"),
            codec.decode_command,
            lambda: ts.types[codec.ACCELERATION_COMMAND](
                header=header(12_300_000_000), vehicle_id=7, step=123, acceleration=-0.125, mode="povm"
            ),
            codec.ACCELERATION_COMMAND,
        ),
        "PlatoonState (N = 12)": (
            lambda: codec.encode_platoon_state(12_300_000_000, 123, pos, vel, acc),
            codec.decode_platoon_state,
            lambda: ts.types[codec.PLATOON_STATE](
                header=header(12_300_000_000),
                step=123,
                vehicle_id=np.arange(1, 13, dtype=np.uint32),
                position=pos,
                velocity=vel,
                acceleration=acc,
            ),
            codec.PLATOON_STATE,
        ),
        "WorldEvent": (
            lambda: codec.encode_event(12_300_000_000, 123, 0, "collision", 4, 0.25, "vehicle 4 headway 0.250 m"),
            codec.decode_event,
            lambda: ts.types[codec.WORLD_EVENT](
                header=header(12_300_000_000),
                step=123,
                category=0,
                kind="collision",
                vehicle_id=4,
                value=0.25,
                detail="vehicle 4 headway 0.250 m",
            ),
            codec.WORLD_EVENT,
        ),
        "String (scenario, 1 kB)": (
            lambda: codec.encode_string("x" * 1000),
            codec.decode_string,
            lambda: ts.types[codec.STRING](data="x" * 1000),
            codec.STRING,
        ),
        "Clock": (
            lambda: codec.encode_clock(12_300_000_000),
            codec.decode_clock,
            lambda: ts.types[codec.CLOCK](clock=T(sec=12, nanosec=300_000_000)),
            codec.CLOCK,
        ),
    }
    rclpy = _rclpy_cases()
    for name, (enc, dec, rb_msg, msgtype) in made.items():
        data = enc()
        yield (
            name,
            enc,
            lambda d=data, f=dec: f(d),
            lambda m=rb_msg, t=msgtype: bytes(ts.serialize_cdr(m(), t)),
            lambda d=data, t=msgtype: ts.deserialize_cdr(d, t),
            *rclpy.get(name, (None, None)),
            data,
        )


def _rclpy_cases() -> dict:
    try:
        from platoon_msgs.msg import AccelerationCommand, PlatoonState, VehicleState, WorldEvent
        from rclpy.serialization import deserialize_message, serialize_message
        from rosgraph_msgs.msg import Clock
        from std_msgs.msg import String
    except ImportError:
        return {}

    def state():
        m = VehicleState(vehicle_id=7, position=101.5, velocity=7.25, acceleration=-0.125, step=123)
        m.header.stamp.sec, m.header.stamp.nanosec = 12, 300_000_000
        return m

    def command():
        m = AccelerationCommand(vehicle_id=7, step=123, acceleration=-0.125, mode="povm")
        m.header.stamp.sec, m.header.stamp.nanosec = 12, 300_000_000
        return m

    def platoon():
        m = PlatoonState(
            step=123,
            vehicle_id=list(range(1, 13)),
            position=[i * 20.9 for i in range(12)],
            velocity=[7.5] * 12,
            acceleration=[0.0] * 12,
        )
        m.header.stamp.sec, m.header.stamp.nanosec = 12, 300_000_000
        return m

    def event():
        m = WorldEvent(
            step=123, category=0, kind="collision", vehicle_id=4, value=0.25, detail="vehicle 4 headway 0.250 m"
        )
        m.header.stamp.sec, m.header.stamp.nanosec = 12, 300_000_000
        return m

    def clock():
        m = Clock()
        m.clock.sec, m.clock.nanosec = 12, 300_000_000
        return m

    out = {}
    for name, make, cls in (
        ("VehicleState", state, VehicleState),
        ("AccelerationCommand", command, AccelerationCommand),
        ("PlatoonState (N = 12)", platoon, PlatoonState),
        ("WorldEvent", event, WorldEvent),
        ("String (scenario, 1 kB)", lambda: String(data="x" * 1000), String),
        ("Clock", clock, Clock),
    ):
        data = serialize_message(make())
        out[name] = (lambda mk=make: serialize_message(mk()), lambda d=data, c=cls: deserialize_message(d, c))
    return out


def per_message(n: int, repeats: int) -> list[dict]:
    """Per type: median us per encode / decode for the codec, rosbags and rclpy (None: not available)."""
    rows = []
    for name, enc, dec, rb_enc, rb_dec, rc_enc, rc_dec, data in _cases():
        row = {"type": name, "bytes": len(data)}
        for key, fn in (
            ("codec_encode", enc),
            ("codec_decode", dec),
            ("rosbags_encode", rb_enc),
            ("rosbags_decode", rb_dec),
            ("rclpy_encode", rc_enc),
            ("rclpy_decode", rc_dec),
        ):
            row[key] = None if fn is None else _per_call_us(fn, n, repeats)
        rows.append(row)
    return rows


def hour_bag_decode(states: int, repeats: int) -> dict:
    """Seconds to decode ``states`` PlatoonStates of 12 vehicles (a 1-hour run at dt = 0.1 s):
    the codec's hand decoder against rosbags' ``deserialize_cdr``."""
    import numpy as np

    from platoon_ros import codec

    ts = codec.typestore()
    rng = np.random.default_rng(1)
    msgs = [codec.encode_platoon_state(j * 100_000_000, j, *rng.normal(size=(3, 12))) for j in range(states)]
    out = {"states": states, "codec_s": [], "rosbags_s": []}
    for _ in range(repeats):
        t = time.perf_counter()
        for d in msgs:
            codec.decode_platoon_state(d)
        out["codec_s"].append(time.perf_counter() - t)
        t = time.perf_counter()
        for d in msgs:
            ts.deserialize_cdr(d, codec.PLATOON_STATE)
        out["rosbags_s"].append(time.perf_counter() - t)
    return out


def first_event_cpu_s(encoder: str) -> float:
    """CPU seconds of a fresh process's first WorldEvent through ``encoder`` (``codec`` or
    ``codec.public``, rosbags): what a vehicle process pays at its first report."""
    import subprocess

    code = (
        "import time\nfrom platoon_ros import codec\nfrom platoon_ros.codec import public\n"
        f"t = time.process_time()\n{encoder}.encode_event(0, 0, 0, 'x', 1, 0.0, '')\n"
        "print(time.process_time() - t)\n"
    )
    root = str(__import__("pathlib").Path(__file__).resolve().parent.parent)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=root)
    return float(out.stdout)


def main(argv: list[str]) -> int:
    n, repeats, states = (500, 2, 300) if "--quick" in argv else (20_000, 5, 36_000)
    med = statistics.median
    print(
        f"{'type':26} {'bytes':>5} | {'codec enc':>9} {'rosbags enc':>11} {'rclpy enc':>9} | "
        f"{'codec dec':>9} {'rosbags dec':>11} {'rclpy dec':>9}   (us per message)"
    )
    for r in per_message(n, repeats):
        cells = [
            f"{med(r[k]):9.2f}" if r[k] else f"{'-':>9}"
            for k in (
                "codec_encode",
                "rosbags_encode",
                "rclpy_encode",
                "codec_decode",
                "rosbags_decode",
                "rclpy_decode",
            )
        ]
        print(
            f"{r['type']:26} {r['bytes']:5} | {cells[0]} {cells[1]:>11} {cells[2]} | {cells[3]} {cells[4]:>11} "
            f"{cells[5]}"
        )
    firsts = {e: med(first_event_cpu_s(e) for _ in range(repeats)) for e in ("codec", "public")}
    print(f"first WorldEvent of a process, CPU: codec {firsts['codec']:.4f} s, rosbags {firsts['public']:.4f} s")
    h = hour_bag_decode(states, repeats)
    print(f"decode {h['states']} PlatoonStates: codec {med(h['codec_s']):.3f} s, rosbags {med(h['rosbags_s']):.3f} s")
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parent.parent))
    sys.exit(main(sys.argv[1:]))
