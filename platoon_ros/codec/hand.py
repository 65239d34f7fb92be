"""Hand-written CDR where ``bench/codec_bench.py`` measures that it pays: VehicleState and
AccelerationCommand (each one ``struct`` call, in every vehicle and world loop), PlatoonState
(numpy, per world step and per state of a bag), Clock (per world step) and WorldEvent (a process's
first event would otherwise build rosbags' typestore: about 0.2 s of CPU in every vehicle process).

Encoders write XCDR1 little endian, byte for byte what rclpy's ``serialize_message`` writes
(test/test_codec.py). Decoders are total: bytes from the network or a bag either decode to
plain values of bounded size or raise :class:`Malformed`; the common layout (our own, empty
frame_id) is checked in one unpack, anything else goes through the bounded :class:`Reader`.
"""

from __future__ import annotations

import struct

import numpy as np

from platoon_ros.codec.reader import CDR_LE, NS, Malformed, Reader

ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR_LE, no options
MAX_STATE_BYTES = 256  # a VehicleState is 68 bytes with an empty frame_id, 132 with the longest
MAX_COMMAND_BYTES = 256  # a command is 48 bytes plus its mode name
MAX_MODE = 32
MAX_VEHICLES = 100_000  # of a PlatoonState (the paper's rings have 12..100)
_MAX_STAMP_NS, _MIN_STAMP_NS = 2**31 * NS - 1, -(2**31) * NS  # Time: int32 sec, nanosec < 1 s

# stamp.sec, stamp.nanosec, frame_id (length 1, NUL, 3 pad), vehicle_id, 4 pad, x, v, a, command, step
_STATE = struct.Struct("<4siiIB3xI4xddddQ")
_STATE_EXACT = struct.Struct("<2s2xiiI1s3xI4xddddQ")  # the same, read back: one unpack
_pack_state = _STATE.pack
# encapsulation, sec, nsec, frame_id length 1 and its NUL, vehicle_id, step, acceleration, mode length
_COMMAND_EXACT = struct.Struct("<2s2xiIIB3xI4xQdI")
_U32 = struct.Struct("<I")


def clamp_stamp(stamp_ns: int) -> tuple[int, int]:
    """(sec, nanosec) of a stamp clamped into builtin_interfaces/Time (sec is an int32)."""
    s = int(stamp_ns)
    return divmod(_MIN_STAMP_NS if s < _MIN_STAMP_NS else _MAX_STAMP_NS if s > _MAX_STAMP_NS else s, NS)


def _header(stamp_ns: int, frame_id: str) -> bytes:
    sec, nsec = clamp_stamp(stamp_ns)
    fid = frame_id.encode(errors="replace") + b"\x00"
    return struct.pack("<iiI", sec, nsec, len(fid)) + fid


def _pad(buf: bytearray, align: int) -> None:
    rem = (len(buf) - 4) % align  # alignment counts from the end of the encapsulation header
    if rem:
        buf.extend(b"\x00" * (align - rem))


# ----- VehicleState --------------------------------------------------------------------------------------
def encode_vehicle_state(
    stamp_ns: int,
    vehicle_id: int,
    position: float,
    velocity: float,
    acceleration: float,
    command: float,
    step: int,
    frame_id: str = "",
) -> bytes:
    """platoon_msgs/msg/VehicleState. The stamp must lie in Time's range (it is a run's time)."""
    if not frame_id:
        sec, nsec = divmod(stamp_ns, NS)
        return _pack_state(ENCAPSULATION, sec, nsec, 1, 0, vehicle_id, position, velocity, acceleration, command, step)
    buf = bytearray(ENCAPSULATION)
    buf.extend(_header(stamp_ns, frame_id))
    _pad(buf, 4)
    buf.extend(_U32.pack(vehicle_id))
    _pad(buf, 8)
    buf.extend(struct.pack("<ddddQ", position, velocity, acceleration, command, step))
    return bytes(buf)


def decode_vehicle_state(data) -> tuple[int, int, float, float, float, float, int, str]:
    """(stamp_ns, vehicle_id, position, velocity, acceleration, command, step, frame_id), or
    :class:`Malformed`. Values are not judged (NaN, huge steps: the caller's)."""
    if len(data) == 68 and type(data) is bytes:  # the common case, our own encoding: one unpack
        enc, sec, nsec, flen, nul, vid, x, v, a, u, step = _STATE_EXACT.unpack(data)
        if enc == CDR_LE and flen == 1 and nul == b"\x00" and nsec < NS:
            return sec * NS + nsec, vid, x, v, a, u, step, ""
    c = Reader(data, MAX_STATE_BYTES, "vehicle state")
    stamp, frame_id = c.header()
    vid, x, v, a, u, step = c.u32(), c.f64(), c.f64(), c.f64(), c.f64(), c.u64()
    c.end()
    return stamp, vid, x, v, a, u, step, frame_id


# ----- AccelerationCommand -------------------------------------------------------------------------------
# mode bytes -> the whole command's pack (the mode string, its NUL and the length in one Struct),
# built once per mode: a command is one pack call, no concatenation.
_COMMAND_PACKS: dict[bytes, tuple] = {}


def _command_pack(mode: bytes):
    got = _COMMAND_PACKS.get(mode)
    if got is None:
        if len(_COMMAND_PACKS) >= 64:  # a vehicle has a handful of modes; never grow without bound
            _COMMAND_PACKS.clear()
        got = _COMMAND_PACKS[mode] = (
            struct.Struct(f"<4siiIB3xI4xQdI{len(mode) + 1}s").pack,
            len(mode) + 1,
            bytes(mode) + b"\x00",
        )
    return got


def encode_command(stamp_ns: int, vehicle_id: int, step: int, acceleration: float, mode: bytes) -> bytes:
    """platoon_msgs/msg/AccelerationCommand; ``mode`` is the UTF-8 mode name (e.g. b"povm"), without NUL."""
    pack, length, mode_z = _COMMAND_PACKS.get(mode) or _command_pack(mode)
    sec, nsec = divmod(stamp_ns, NS)
    return pack(ENCAPSULATION, sec, nsec, 1, 0, vehicle_id, step, acceleration, length, mode_z)


def decode_command(data) -> tuple[int, int, int, float, str]:
    """(stamp_ns, vehicle_id, step, acceleration, mode), or :class:`Malformed`. The acceleration
    may be any double (NaN included): the caller judges it."""
    size = _COMMAND_EXACT.size
    if size <= len(data) <= MAX_COMMAND_BYTES and type(data) is bytes:
        enc, sec, nsec, flen, nul, vid, step, acc, mlen = _COMMAND_EXACT.unpack_from(data)
        if (
            enc == CDR_LE
            and flen == 1
            and nul == 0
            and nsec < NS
            and 1 <= mlen <= MAX_MODE + 1
            and 0 <= len(data) - size - mlen <= 7
            and data[size + mlen - 1] == 0
        ):
            try:
                mode = data[size : size + mlen - 1].decode("utf-8")
            except UnicodeDecodeError:
                mode = "\x00"
            if "\x00" not in mode:
                return sec * NS + nsec, vid, step, acc, mode
    return decode_command_general(data)  # any other layout, or the precise reason it is refused


def decode_command_general(data) -> tuple[int, int, int, float, str]:
    """:func:`decode_command` without its one-unpack fast path (any frame_id)."""
    c = Reader(data, MAX_COMMAND_BYTES, "command")
    stamp, _frame = c.header()
    vid, step, acc = c.u32(), c.u64(), c.f64()
    mode = c.string(MAX_MODE, "mode")
    c.end()
    return stamp, vid, step, acc, mode


# ----- PlatoonState --------------------------------------------------------------------------------------
def encode_platoon_state(stamp_ns: int, step: int, position, velocity, acceleration, frame_id: str = "") -> bytes:
    """platoon_msgs/msg/PlatoonState for vehicles 1..N (the stamp is clamped into Time's range)."""
    n = len(position)
    buf = bytearray(ENCAPSULATION)
    buf.extend(_header(stamp_ns, frame_id))
    _pad(buf, 8)
    buf.extend(struct.pack("<QI", step, n))
    buf.extend(np.arange(1, n + 1, dtype="<u4").tobytes())
    for arr in (position, velocity, acceleration):
        _pad(buf, 4)
        buf.extend(_U32.pack(n))
        if n:
            _pad(buf, 8)
        buf.extend(np.asarray(arr, dtype="<f8").tobytes())
    return bytes(buf)


_HEAD_EMPTY_FRAME = struct.Struct("<2s2xiII1s3xQI")  # through the vehicle count, with frame_id ""
_u32_at = _U32.unpack_from
_frombuffer = np.frombuffer


def decode_platoon_state(data, max_vehicles: int = MAX_VEHICLES):
    """(stamp_ns, step, position, velocity, acceleration), or :class:`Malformed` (also when the
    four arrays disagree in length). The arrays are read-only views of ``data``."""
    size = len(data)
    if type(data) is bytes and 32 <= size <= 64 + 28 * max_vehicles:  # our layout (frame_id ""): no cursor
        enc, sec, nsec, flen, nul, step, n = _HEAD_EMPTY_FRAME.unpack_from(data)
        if enc == CDR_LE and flen == 1 and nul == b"\x00" and nsec < NS and n <= max_vehicles:
            off, n8 = 32 + 4 * n, 8 * n
            arrays = []
            for _ in range(3):
                if off + 4 > size or _u32_at(data, off)[0] != n:
                    break
                off += 4
                if n:
                    off += -(off - 4) % 8
                if off + n8 > size:
                    break
                arrays.append(_frombuffer(data, "<f8", n, off))
                off += n8
            if len(arrays) == 3 and size - off <= 7:
                return sec * NS + nsec, step, arrays[0], arrays[1], arrays[2]
    return decode_platoon_state_general(data, max_vehicles)  # any other layout, or why it is refused


def decode_platoon_state_general(data, max_vehicles: int = MAX_VEHICLES):
    """:func:`decode_platoon_state` through the bounded cursor (any frame_id; the precise refusal)."""
    c = Reader(data, 64 + 28 * max_vehicles, "platoon state")
    stamp, _frame = c.header()
    step = c.u64()
    n = len(c.u32_array("vehicle_id", max_vehicles))
    arrays = [c.f64_array(name, max_vehicles) for name in ("position", "velocity", "acceleration")]
    c.end()
    if any(len(a) != n for a in arrays):
        raise Malformed(f"platoon state: arrays of {n}, {', '.join(str(len(a)) for a in arrays)} elements")
    return stamp, step, arrays[0], arrays[1], arrays[2]


# ----- WorldEvent and Clock ------------------------------------------------------------------------------
MAX_KIND, MAX_DETAIL = 64, 1000  # characters (codec.public's encoder and decoder use them too)


def cut_detail(detail: str) -> str:
    """An event's detail as both encoders write it: at most ``MAX_DETAIL`` characters, "..." if cut."""
    return detail if len(detail) <= MAX_DETAIL else detail[: MAX_DETAIL - 3] + "..."


_U64, _U32_MAX = 2**64 - 1, 2**32 - 1
_CLOCK = struct.Struct("<4siI")


def _clamp(value: int, low: int, high: int) -> int:
    return low if value < low else high if value > high else value


def _cdr_string(buf: bytearray, text: str) -> None:
    _pad(buf, 4)
    raw = text.encode(errors="replace") + b"\x00"  # a lone surrogate becomes "?"
    buf.extend(_U32.pack(len(raw)))
    buf.extend(raw)


def encode_event(
    stamp_ns: int, step: int, category: int, kind: str, vehicle_id: int, value: float, detail: str
) -> bytes:
    """platoon_msgs/msg/WorldEvent. Total: integers are clamped into their fields' ranges, kind
    and detail cut to ``MAX_KIND`` / ``MAX_DETAIL`` characters (an event reports bad input)."""
    detail = cut_detail(detail)
    buf = bytearray(ENCAPSULATION)
    buf.extend(_header(stamp_ns, ""))
    _pad(buf, 8)
    buf.extend(struct.pack("<QB", _clamp(int(step), 0, _U64), _clamp(int(category), 0, 255)))
    _cdr_string(buf, kind[:MAX_KIND])
    _pad(buf, 4)
    buf.extend(_U32.pack(_clamp(int(vehicle_id), 0, _U32_MAX)))
    _pad(buf, 8)
    buf.extend(struct.pack("<d", float(value)))
    _cdr_string(buf, detail)
    return bytes(buf)


def encode_clock(stamp_ns: int) -> bytes:
    """rosgraph_msgs/msg/Clock (the stamp clamped into Time's range)."""
    sec, nsec = clamp_stamp(stamp_ns)
    return _CLOCK.pack(ENCAPSULATION, sec, nsec)
