"""platoon_ros.codec against three independent implementations of ROS 2 CDR.

For every message type we publish or record, the codec's bytes must equal rosbags'
``serialize_cdr`` bytes for the same message (non-empty frame_id and multi-byte UTF-8
included) and rclpy's ``serialize_message`` bytes on every byte but alignment padding, which
rclpy leaves uninitialised (ours and rosbags' are zero; the padding offsets are walked by
hand); the codec must decode what those write to the same field values (floats compared by
bits); an MCAP written with our BagWriter must read back
through mcap-ros2's public reader. Every decoder is total: on any bytes it returns values of
bounded size or raises ``codec.Malformed``, nothing else. And no private attribute of mcap,
mcap-ros2 or rosbags is used anywhere in the package.
"""

from __future__ import annotations

import math
import random
import re
import struct
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from platoon_ros import codec

REPO = Path(__file__).resolve().parent.parent
NS = 1_000_000_000

stamps = st.integers(min_value=-(2**31) * NS, max_value=(2**31 - 1) * NS + NS - 1)
u32 = st.integers(min_value=0, max_value=2**32 - 1)
u64 = st.integers(min_value=0, max_value=2**64 - 1)
u8 = st.integers(min_value=0, max_value=255)
doubles = st.floats(allow_nan=True, allow_infinity=True)
# any text a ROS string can carry: no NUL, no lone surrogate; multi-byte UTF-8 drawn often
texts = st.text(st.characters(blacklist_categories=("Cs",), blacklist_characters="\x00"), max_size=40)
frames = st.one_of(
    st.just(""),
    st.text(st.characters(blacklist_categories=("Cs",), blacklist_characters="\x00"), min_size=1, max_size=16),
    st.just("more"),
    st.just("é☃𝄞"),
)
modes = st.one_of(
    st.sampled_from(["povm", "ovm", "tovm", "fovm", "brake", ""]),
    st.text(st.characters(blacklist_categories=("Cs",), blacklist_characters="\x00"), max_size=8),
)


def bits(x: float) -> bytes:
    return struct.pack("<d", x)


def same_floats(a, b) -> bool:
    return len(a) == len(b) and all(bits(float(x)) == bits(float(y)) for x, y in zip(a, b, strict=True))


# ----- the two references ------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def store():
    """rosbags' typestore, with our types registered from msg_schemas/ here (not the codec's)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS2_KILTED)
    types = {}
    for f in sorted((REPO / "msg_schemas" / "msg").glob("*.msg")):
        types.update(get_types_from_msg(f.read_text(), f"platoon_msgs/msg/{f.stem}"))
    ts.register(types)
    return ts


def rclpy_bytes(msg) -> bytes:
    from rclpy.serialization import serialize_message

    return serialize_message(msg)


def padding(*fields) -> set[int]:
    """Offsets of the alignment padding in the XCDR1 encoding of ``fields``, walked by hand:
    ("p", size) a primitive, ("s", utf8_bytes) a string, ("q", element_size, count) a sequence.
    Alignment counts from after the 4-byte encapsulation header."""
    off, pads = 4, set()

    def align(n):
        nonlocal off
        while (off - 4) % n:
            pads.add(off)
            off += 1

    for f in fields:
        if f[0] == "p":
            align(f[1])
            off += f[1]
        elif f[0] == "s":
            align(4)
            off += 4 + f[1] + 1
        else:
            align(4)
            off += 4
            if f[2]:
                align(f[1])
            off += f[1] * f[2]
    return pads


def header_fields(frame: str):
    return ("p", 4), ("p", 4), ("s", len(frame.encode()))


def same_as_rclpy(ours: bytes, theirs: bytes, pads: set[int]) -> bool:
    """Equal bytes, but for the padding, which rclpy (Fast CDR) leaves uninitialised; ours is zero."""
    return len(ours) == len(theirs) and all(
        (a == b) if i not in pads else a == 0 for i, (a, b) in enumerate(zip(ours, theirs, strict=True))
    )


def _stamp(header, stamp_ns, frame=""):
    header.stamp.sec, header.stamp.nanosec = divmod(stamp_ns, NS)
    header.frame_id = frame


def rclpy_state(stamp_ns, frame, vid, x, v, a, u, step):
    from platoon_msgs.msg import VehicleState

    m = VehicleState(vehicle_id=vid, position=x, velocity=v, acceleration=a, command=u, step=step)
    _stamp(m.header, stamp_ns, frame)
    return m


def rclpy_command(stamp_ns, vid, step, acc, mode):
    from platoon_msgs.msg import AccelerationCommand

    m = AccelerationCommand(vehicle_id=vid, step=step, acceleration=acc, mode=mode)
    _stamp(m.header, stamp_ns)
    return m


def rclpy_platoon(stamp_ns, frame, step, pos, vel, acc):
    from platoon_msgs.msg import PlatoonState

    m = PlatoonState(
        step=step,
        vehicle_id=list(range(1, len(pos) + 1)),
        position=list(pos),
        velocity=list(vel),
        acceleration=list(acc),
    )
    _stamp(m.header, stamp_ns, frame)
    return m


def rclpy_event(stamp_ns, step, category, kind, vid, value, detail):
    from platoon_msgs.msg import WorldEvent

    m = WorldEvent(step=step, category=category, kind=kind, vehicle_id=vid, value=value, detail=detail)
    _stamp(m.header, stamp_ns)
    return m


def rosbags_header(ts, stamp_ns, frame=""):
    sec, nsec = divmod(stamp_ns, NS)
    return ts.types["std_msgs/msg/Header"](
        stamp=ts.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), frame_id=frame
    )


def rosbags_bytes(ts, msgtype, **fields) -> bytes:
    return bytes(ts.serialize_cdr(ts.types[msgtype](**fields), msgtype))


# ----- encoders: the same bytes as rclpy and rosbags ----------------------------------------------------
@settings(max_examples=150, deadline=None)
@given(stamp=stamps, frame=frames, vid=u32, x=doubles, v=doubles, a=doubles, u=doubles, step=u64)
def test_vehicle_state_bytes_equal_rclpy_and_rosbags(store, stamp, frame, vid, x, v, a, u, step):
    ours = codec.encode_vehicle_state(stamp, vid, x, v, a, u, step, frame)
    pads = padding(*header_fields(frame), ("p", 4), ("p", 8), ("p", 8), ("p", 8), ("p", 8), ("p", 8))
    assert same_as_rclpy(ours, rclpy_bytes(rclpy_state(stamp, frame, vid, x, v, a, u, step)), pads)
    assert ours == rosbags_bytes(
        store,
        codec.VEHICLE_STATE,
        header=rosbags_header(store, stamp, frame),
        vehicle_id=vid,
        position=x,
        velocity=v,
        acceleration=a,
        command=u,
        step=step,
    )
    got = codec.decode_vehicle_state(ours)
    assert (got[0], got[1], got[6], got[7]) == (stamp, vid, step, frame) and same_floats(got[2:6], (x, v, a, u))


@settings(max_examples=150, deadline=None)
@given(stamp=stamps, vid=u32, step=u64, acc=doubles, mode=modes)
def test_command_bytes_equal_rclpy_and_rosbags(store, stamp, vid, step, acc, mode):
    ours = codec.encode_command(stamp, vid, step, acc, mode.encode())
    pads = padding(*header_fields(""), ("p", 4), ("p", 8), ("p", 8), ("s", len(mode.encode())))
    assert same_as_rclpy(ours, rclpy_bytes(rclpy_command(stamp, vid, step, acc, mode)), pads)
    assert ours == rosbags_bytes(
        store,
        codec.ACCELERATION_COMMAND,
        header=rosbags_header(store, stamp),
        vehicle_id=vid,
        step=step,
        acceleration=acc,
        mode=mode,
    )
    if len(mode.encode()) <= codec.MAX_MODE:
        got = codec.decode_command(ours)
        assert got[:3] == (stamp, vid, step) and bits(got[3]) == bits(acc) and got[4] == mode
        general = codec.decode_command_general(ours)  # the fast path agrees with the general reader
        assert general[:3] + general[4:] == got[:3] + got[4:] and bits(general[3]) == bits(got[3])
    else:
        with pytest.raises(codec.Malformed, match=r"^command: mode of \d+ bytes \(at most 32\)$"):
            codec.decode_command(ours)


@settings(max_examples=100, deadline=None)
@given(stamp=stamps, frame=frames, step=u64, data=st.data())
def test_platoon_state_bytes_equal_rclpy_and_rosbags(store, stamp, frame, step, data):
    import numpy as np

    n = data.draw(st.integers(min_value=0, max_value=13))
    pos, vel, acc = (data.draw(st.lists(doubles, min_size=n, max_size=n)) for _ in range(3))
    ours = codec.encode_platoon_state(stamp, step, pos, vel, acc, frame)
    pads = padding(*header_fields(frame), ("p", 8), ("q", 4, n), ("q", 8, n), ("q", 8, n), ("q", 8, n))
    theirs = rclpy_bytes(rclpy_platoon(stamp, frame, step, pos, vel, acc))
    if n == 0:  # rclpy appends 8 uninitialised bytes after a message of empty sequences
        theirs = theirs[:-8]
    assert same_as_rclpy(ours, theirs, pads)
    assert ours == rosbags_bytes(
        store,
        codec.PLATOON_STATE,
        header=rosbags_header(store, stamp, frame),
        step=step,
        vehicle_id=np.arange(1, n + 1, dtype=np.uint32),
        position=np.array(pos, dtype=np.float64),
        velocity=np.array(vel, dtype=np.float64),
        acceleration=np.array(acc, dtype=np.float64),
    )
    for decode in (codec.decode_platoon_state, codec.decode_platoon_state_general):  # fast path and cursor
        got_stamp, got_step, x, v, a = decode(ours)
        assert (got_stamp, got_step) == (stamp, step)
        assert same_floats(x, pos) and same_floats(v, vel) and same_floats(a, acc)


@settings(max_examples=150, deadline=None)
@given(stamp=stamps, step=u64, category=u8, kind=texts, vid=u32, value=doubles, detail=texts)
def test_event_bytes_equal_rclpy_and_rosbags(store, stamp, step, category, kind, vid, value, detail):
    ours = codec.encode_event(stamp, step, category, kind, vid, value, detail)
    pads = padding(
        *header_fields(""),
        ("p", 8),
        ("p", 1),
        ("s", len(kind.encode())),
        ("p", 4),
        ("p", 8),
        ("s", len(detail.encode())),
    )
    assert same_as_rclpy(ours, rclpy_bytes(rclpy_event(stamp, step, category, kind, vid, value, detail)), pads)
    assert ours == rosbags_bytes(
        store,
        codec.WORLD_EVENT,
        header=rosbags_header(store, stamp),
        step=step,
        category=category,
        kind=kind,
        vehicle_id=vid,
        value=value,
        detail=detail,
    )
    got = codec.decode_event(ours)
    assert got[:5] == (stamp, step, category, kind, vid) and bits(got[5]) == bits(value) and got[6] == detail


@settings(max_examples=100, deadline=None)
@given(text=st.one_of(texts, st.just("ring: true\nname: é☃𝄞\n")), stamp=stamps)
def test_string_and_clock_bytes_equal_rclpy_and_rosbags(store, text, stamp):
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import String

    ours = codec.encode_string(text)
    assert ours == rclpy_bytes(String(data=text)) == rosbags_bytes(store, codec.STRING, data=text)
    assert codec.decode_string(ours) == text
    sec, nsec = divmod(stamp, NS)
    clock = Clock()
    clock.clock.sec, clock.clock.nanosec = sec, nsec
    ours = codec.encode_clock(stamp)
    time = store.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)
    assert ours == rclpy_bytes(clock) == rosbags_bytes(store, codec.CLOCK, clock=time)
    assert codec.decode_clock(ours) == stamp


def test_out_of_range_values_are_clamped_as_their_fields_allow():
    """Total encoders: an event about absurd values still encodes (hand-computed expectations)."""
    data = codec.encode_event(2**70, 2**70, 300, "k" * 500, -5, math.nan, "d\udcff" * 5000)
    stamp, step, category, kind, vid, value, detail = codec.decode_event(data)
    assert stamp == 2**31 * NS - 1 and step == 2**64 - 1 and category == 255 and vid == 0
    assert kind == "k" * 64 and math.isnan(value)
    assert detail == ("d?" * 500)[:997] + "..."  # cut to 1000 characters, the lone surrogate as "?"
    assert codec.decode_clock(codec.encode_clock(-(2**40) * NS)) == -(2**31) * NS
    assert codec.decode_string(codec.encode_string("a\udcffb")) == "a?b"


# ----- decoders: what rclpy writes, with any frame_id -----------------------------------------------------
@settings(max_examples=100, deadline=None)
@given(stamp=stamps, frame=frames, vid=u32, x=doubles, step=u64, mode=modes, detail=texts)
def test_decoders_read_what_rclpy_writes(stamp, frame, vid, x, step, mode, detail):
    from platoon_msgs.msg import AccelerationCommand, WorldEvent

    got = codec.decode_vehicle_state(rclpy_bytes(rclpy_state(stamp, frame, vid, x, -x, 0.5, -0.75, step)))
    assert got[:2] == (stamp, vid) and same_floats(got[2:6], (x, -x, 0.5, -0.75)) and got[6:] == (step, frame)
    m = AccelerationCommand(vehicle_id=vid, step=step, acceleration=x, mode=mode)
    _stamp(m.header, stamp, frame)
    if len(mode.encode()) <= codec.MAX_MODE:
        got = codec.decode_command(rclpy_bytes(m))
        assert got[:3] == (stamp, vid, step) and bits(got[3]) == bits(x) and got[4] == mode
    e = WorldEvent(step=step, category=3, kind="rejected", vehicle_id=vid, value=x, detail=detail)
    _stamp(e.header, stamp, frame)
    got = codec.decode_event(rclpy_bytes(e))
    assert got[:5] == (stamp, step, 3, "rejected", vid) and bits(got[5]) == bits(x) and got[6] == detail
    got = codec.decode_platoon_state(rclpy_bytes(rclpy_platoon(stamp, frame, step, [x, 1.0], [2.0, x], [x, x])))
    assert got[:2] == (stamp, step) and same_floats(got[2], [x, 1.0]) and same_floats(got[3], [2.0, x])


def test_rclpy_deserializes_our_bytes_to_the_message():
    from platoon_msgs.msg import AccelerationCommand, PlatoonState, VehicleState, WorldEvent
    from rclpy.serialization import deserialize_message
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import String

    s = deserialize_message(
        codec.encode_vehicle_state(12_000_000_007, 4, 1.5, -2.0, 0.25, -0.125, 120, "more"), VehicleState
    )
    assert s == rclpy_state(12_000_000_007, "more", 4, 1.5, -2.0, 0.25, -0.125, 120)
    c = deserialize_message(codec.encode_command(3 * NS, 2, 30, -0.5, "fövm".encode()), AccelerationCommand)
    assert c == rclpy_command(3 * NS, 2, 30, -0.5, "fövm")
    p = deserialize_message(codec.encode_platoon_state(5, 9, [1.0, 2.0], [3.0, 4.0], [5.0, 6.0], "wörld"), PlatoonState)
    assert p == rclpy_platoon(5, "wörld", 9, [1.0, 2.0], [3.0, 4.0], [5.0, 6.0])
    e = deserialize_message(codec.encode_event(NS, 7, 2, "collision", 4, 3.25, "vehicle 4 ☃ 0.5 m"), WorldEvent)
    assert e == rclpy_event(NS, 7, 2, "collision", 4, 3.25, "vehicle 4 ☃ 0.5 m")
    assert deserialize_message(codec.encode_string("é: 1\n"), String).data == "é: 1\n"
    clock = deserialize_message(codec.encode_clock(2_500_000_000), Clock).clock
    assert (clock.sec, clock.nanosec) == (2, 500_000_000)


# ----- MCAP: written with our writer, read with mcap-ros2's public reader ---------------------------------
def test_every_type_round_trips_through_an_mcap_read_by_mcap_ros2(tmp_path):
    from mcap_ros2.reader import read_ros2_messages

    from platoon_ros.bag import BagWriter

    written = [
        ("/v", codec.VEHICLE_STATE, codec.encode_vehicle_state(NS + 5, 3, 1.25, -0.5, 2.0, 1.5, 11, "more")),
        ("/c", codec.ACCELERATION_COMMAND, codec.encode_command(2 * NS, 3, 12, -1.5, "pövm".encode())),
        (
            "/p",
            codec.PLATOON_STATE,
            codec.encode_platoon_state(3 * NS, 13, [1.0, 2.5], [0.5, 0.25], [0.0, -1.0], "wörld"),
        ),
        ("/e", codec.WORLD_EVENT, codec.encode_event(4 * NS, 14, 2, "collision", 2, 0.125, "héadway ☃")),
        ("/s", codec.STRING, codec.encode_string("ring: true # 𝄞\n")),
        ("/k", codec.CLOCK, codec.encode_clock(6 * NS + 7)),
    ]
    w = BagWriter(tmp_path / "bag")
    for topic, msgtype, _data in written:
        w.add_topic(topic, msgtype)
    for t, (topic, _msgtype, data) in enumerate(written):
        w.write(topic, t, data)
    w.close()
    got = {m.channel.topic: m.ros_msg for m in read_ros2_messages(str(tmp_path / "bag" / w.file_name))}
    v, c, p, e, s, k = (got[t] for t in ("/v", "/c", "/p", "/e", "/s", "/k"))
    assert (v.header.stamp.sec, v.header.stamp.nanosec, v.header.frame_id) == (1, 5, "more")
    assert (v.vehicle_id, v.position, v.velocity, v.acceleration, v.step) == (3, 1.25, -0.5, 2.0, 11)
    assert (c.header.stamp.sec, c.vehicle_id, c.step, c.acceleration, c.mode) == (2, 3, 12, -1.5, "pövm")
    assert (p.header.stamp.sec, p.header.frame_id, p.step) == (3, "wörld", 13)
    assert list(p.vehicle_id) == [1, 2] and list(p.position) == [1.0, 2.5] and list(p.velocity) == [0.5, 0.25]
    assert list(p.acceleration) == [0.0, -1.0]
    assert (e.header.stamp.sec, e.step, e.category, e.kind, e.vehicle_id, e.value, e.detail) == (
        4,
        14,
        2,
        "collision",
        2,
        0.125,
        "héadway ☃",
    )
    assert s.data == "ring: true # 𝄞\n"
    assert (k.clock.sec, k.clock.nanosec) == (6, 7)


# ----- totality ----------------------------------------------------------------------------------------
DECODERS = {
    "vehicle_state": (codec.decode_vehicle_state, codec.encode_vehicle_state(NS, 2, 1.0, 2.0, 3.0, 3.5, 4, "more")),
    "command": (codec.decode_command, codec.encode_command(NS, 2, 7, -1.25, b"povm")),
    "command_general": (codec.decode_command_general, codec.encode_command(NS, 2, 7, -1.25, b"povm")),
    "platoon_state": (
        codec.decode_platoon_state,
        codec.encode_platoon_state(NS, 3, [1.0, 2.0], [3.0, 4.0], [5.0, 6.0], "f"),
    ),
    "platoon_state_general": (
        codec.decode_platoon_state_general,
        codec.encode_platoon_state(NS, 3, [1.0, 2.0], [3.0, 4.0], [5.0, 6.0]),
    ),
    "platoon_state_empty_frame": (
        codec.decode_platoon_state,
        codec.encode_platoon_state(NS, 3, [1.0, 2.0, 7.0], [3.0, 4.0, 8.0], [5.0, 6.0, 9.0]),
    ),
    "event": (codec.decode_event, codec.encode_event(NS, 42, 3, "rejected", 3, 12.0, "détail")),
    "string": (codec.decode_string, codec.encode_string("{time: 1, vehicle: 2}")),
    "clock": (codec.decode_clock, codec.encode_clock(3 * NS + 4)),
}


def _bounded(got, data) -> None:
    """What a decoder returns is no larger than its input: every string and array came from it."""
    for item in got if isinstance(got, tuple) else (got,):
        if isinstance(item, str):
            assert len(item.encode()) <= len(data)
        elif hasattr(item, "nbytes"):
            assert item.nbytes <= len(data)


GENERAL = {
    codec.decode_command: codec.decode_command_general,
    codec.decode_platoon_state: codec.decode_platoon_state_general,
}


def _decode_or_malformed(decode, data):
    try:
        got = decode(data)
    except codec.Malformed as err:
        assert "\n" not in str(err) and len(str(err)) <= 100, str(err)
        got = None
    else:
        _bounded(got, data)
    if decode in GENERAL:  # a one-unpack fast path accepts exactly what the general reader accepts
        try:
            general = GENERAL[decode](data)
        except codec.Malformed:
            general = None
        assert (got is None) == (general is None)
        if got is not None:
            assert all(
                bits(float(a)) == bits(float(b))
                if isinstance(a, float)
                else (a == b if not hasattr(a, "tobytes") else a.tobytes() == b.tobytes())
                for a, b in zip(got, general, strict=True)
            )
    return got


@pytest.mark.parametrize("name", sorted(DECODERS))
def test_decoders_refuse_every_truncation_and_survive_random_damage(name):
    decode, good = DECODERS[name]
    assert _decode_or_malformed(decode, good) is not None
    for k in range(len(good)):  # every proper prefix: too short for the message, whatever the cut
        assert _decode_or_malformed(decode, good[:k]) is None, k
    rng = random.Random(11)
    for _ in range(2000):
        b = bytearray(good)
        for _ in range(rng.randint(1, 4)):
            b[rng.randrange(len(b))] = rng.randrange(256)
        _decode_or_malformed(decode, bytes(b))
        _decode_or_malformed(decode, memoryview(bytes(b)))


@settings(max_examples=300, deadline=None)
@given(data=st.binary(max_size=300), name=st.sampled_from(sorted(DECODERS)))
def test_decoders_are_total_on_any_bytes(data, name):
    _decode_or_malformed(DECODERS[name][0], data)
    _decode_or_malformed(DECODERS[name][0], b"\x00\x01\x00\x00" + data)  # past the encapsulation check


def test_lengths_are_checked_against_the_buffer_and_the_limits():
    big = b"\x00\x01\x00\x00" + struct.pack("<iII", 0, 0, 1) + b"\x00\x00\x00\x00" + struct.pack("<QI", 1, 2**32 - 1)
    with pytest.raises(codec.Malformed, match=r"^platoon state: vehicle_id of 4294967295 elements \(at most"):
        codec.decode_platoon_state(big)
    short = rclpy_bytes(rclpy_platoon(0, "", 1, [1.0, 2.0], [1.0, 2.0], [1.0]))
    with pytest.raises(codec.Malformed, match=r"^platoon state: arrays of 2, 2, 2, 1 elements$"):
        codec.decode_platoon_state(short)
    assert codec.decode_string(codec.encode_string("x" * (1 << 20))) == "x" * (1 << 20)  # the limit itself
    with pytest.raises(codec.Malformed, match=r"^string: text of 1048578 bytes \(at most 1048576\)$"):
        codec.decode_string(codec.encode_string("x" * ((1 << 20) + 1)))
    with pytest.raises(codec.Malformed, match=r"^string: 1048593 bytes, over the limit of 1048592$"):
        codec.decode_string(codec.encode_string("x") + bytes((1 << 20) + 7))
    with pytest.raises(codec.Malformed, match=r"^event: kind of 6 bytes \(at most 4\)$"):
        codec.decode_event(codec.encode_event(0, 0, 0, "kinds", 0, 0.0, ""), max_kind=4)
    with pytest.raises(codec.Malformed, match=r"^vehicle state: header.frame_id of 66 bytes \(at most 64\)$"):
        codec.decode_vehicle_state(codec.encode_vehicle_state(0, 1, 0.0, 0.0, 0.0, 0.0, 0, "f" * 65))
    with pytest.raises(codec.Malformed, match=r"^clock: nanosec = 1000000000$"):
        codec.decode_clock(b"\x00\x01\x00\x00" + struct.pack("<iI", 0, NS))
    with pytest.raises(codec.Malformed, match=r"^command: str, not bytes$"):
        codec.decode_command("x" * 60)


# ----- the old entry points ------------------------------------------------------------------------------
def test_old_entry_points_give_the_codec_bytes_and_values():
    from platoon_ros import bag, cdr
    from platoon_ros.ros import intake, wire

    state = codec.encode_vehicle_state(NS, 2, 1.0, 2.0, 3.0, 3.5, 4)
    assert wire.vehicle_state(NS, 2, 1.0, 2.0, 3.0, 3.5, 4) == state
    assert wire.read_vehicle_state(state) == (NS, 2, 1.0, 2.0, 3.0, 3.5, 4, True)
    assert wire.read_vehicle_state(codec.encode_vehicle_state(NS, 2, 1.0, 2.0, 3.0, 3.5, 4, "more"))[7] is False
    assert wire.read_vehicle_state(state[:-1]) is None and wire.read_command(b"") is None
    cmd = wire.acceleration_command(NS, 2, 7, -1.25, b"povm")
    assert wire.decode_command(cmd) == wire.read_command(cmd) == (NS, 2, 7, -1.25, "povm")
    assert intake.command(cmd) == (2, 7, -1.25)
    ev = cdr.world_event(NS, 42, 3, "rejected", 3, 12.0, "d")
    assert intake.event(ev) == (42, 3, "rejected", 3, 12.0, "d")
    assert bag._decode_event(ev) == {
        "step": 42,
        "category": 3,
        "kind": "rejected",
        "vehicle_id": 3,
        "value": 12.0,
        "detail": "d",
    }
    assert bag._decode_string(cdr.string("a: 1")) == intake.string(cdr.string("a: 1")) == "a: 1"
    assert cdr.clock(5) == b"\x00\x01\x00\x00" + struct.pack("<iI", 0, 5)
    assert cdr.decode_platoon_state(cdr.platoon_state(NS, 1, [1.0], [2.0], [3.0]))[:2] == (NS, 1)
    assert issubclass(intake.Malformed, codec.Malformed) and issubclass(codec.Malformed, ValueError)


def test_codec_decode_reads_any_registered_type_with_rosbags():
    from platoon_ros.codec import decode

    m = decode(codec.WORLD_EVENT, codec.encode_event(NS, 1, 4, "info", 0, 0.5, "é"))
    assert (m.header.stamp.sec, m.step, m.category, m.kind, m.value, m.detail) == (1, 1, 4, "info", 0.5, "é")
    with pytest.raises(codec.Malformed, match=r"^platoon_msgs/msg/WorldEvent: not valid CDR"):
        decode(codec.WORLD_EVENT, b"\x00\x01\x00\x00\x01")


# ----- no private API of mcap, mcap-ros2, rosbags -----------------------------------------------------------
_PRIVATE = re.compile(
    r"\b(mcap|mcap_ros2|rosbags)(\.\w+)*\._\w|_Writer__|from (mcap|mcap_ros2|rosbags)[\w.]* "
    r"import[^\n]*\b_\w|(mcap|mcap_ros2|rosbags)(\.\w+)*\._"
)


def test_no_private_attribute_of_mcap_or_rosbags_is_used():
    assert _PRIVATE.search("from mcap_ros2._dynamic import generate_dynamic")  # the pattern catches what was
    assert _PRIVATE.search("w._Writer__chunk_builder") and _PRIVATE.search("from mcap.writer import _x")
    assert not _PRIVATE.search("from mcap.writer import Writer")
    found = []
    for root in ("platoon_ros", "bench", "examples"):
        for f in sorted((REPO / root).rglob("*.py")):
            for n, line in enumerate(f.read_text().splitlines(), 1):
                if _PRIVATE.search(line):
                    found.append(f"{f.relative_to(REPO)}:{n}: {line.strip()}")
    assert not found, found


# ----- the live observers drop what does not decode -----------------------------------------------------
def test_live_analysis_drops_bytes_that_do_not_decode():
    """On a real node of its own domain: garbage, truncations and non-scenario YAML are counted
    and dropped; the good messages still arrive."""
    import rclpy

    from platoon_ros.ros import domain
    from platoon_ros.ros.analysis_node import LiveAnalysis, scenario_of
    from platoon_ros.scenario import dump, load_scenario

    assert scenario_of(codec.encode_string("[1, 2]")) is None  # YAML, but not a mapping
    assert scenario_of(codec.encode_string("a: [")) is None
    assert scenario_of(b"\x00\x01\x00\x00\xff\xff\xff\xff") is None
    lease = domain.acquire()
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=lease.domain_id)
    try:
        node = rclpy.create_node("analysis_under_test", context=context)
        live = LiveAnalysis(node)
        good_state = codec.encode_platoon_state(NS, 10, [1.0, 2.0], [3.0, 4.0], [5.0, 6.0])
        live._on_scenario(b"\x00\x01")
        live._on_state(good_state[:-9])
        live._on_state(b"garbage")
        assert live.malformed == 3 and live.scenario is None and live.states == {}
        s = load_scenario(REPO / "config" / "ring_povm.yaml")
        live._on_scenario(codec.encode_string(dump(s)))
        live._on_state(good_state)
        assert live.scenario == s and list(live.states) == [10] and live.malformed == 3
        assert live.states[10][1].tolist() == [1.0, 2.0]
        node.destroy_node()
    finally:
        context.try_shutdown()
        lease.close()
