"""Fast CDR (XCDR1, little endian) for the two per-step messages of the runtime.

``VehicleState`` (ego states and broadcasts) and ``AccelerationCommand`` are published
and taken as raw bytes on the hot path; packing them with one ``struct`` call is far
cheaper than rclpy's message objects. The tests check these bytes against
``rclpy.serialization.serialize_message``. Our encoders always write an empty frame_id;
the decoders accept any.
"""

from __future__ import annotations

import struct

_ENCAPSULATION = b"\x00\x01\x00\x00"
# stamp.sec, stamp.nanosec, frame_id (length 1, NUL, 3 pad), vehicle_id, 4 pad, x, v, a, step
_VEHICLE_STATE = struct.Struct("<4siiIB3xI4xdddQ")
# stamp.sec, stamp.nanosec, frame_id "", vehicle_id, 4 pad, step, acceleration, mode length
_COMMAND_HEAD = struct.Struct("<4siiIB3xI4xQdI")
_HEADER = struct.Struct("<iiI")
_TAIL_STATE = struct.Struct("<dddQ")
_TAIL_COMMAND = struct.Struct("<Qd")
_U32 = struct.Struct("<I")
# The whole of a VehicleState with an empty frame_id (what our encoder writes): one unpack.
_STATE_EXACT = struct.Struct("<2s2xiiI1s3xI4xdddQ")
_CDR_LE = b"\x00\x01"


_pack_state = _VEHICLE_STATE.pack
_NS = 1_000_000_000


def _sec_nsec(stamp_ns: int) -> tuple[int, int]:
    return divmod(stamp_ns, _NS)


def vehicle_state(stamp_ns: int, vehicle_id: int, position: float, velocity: float, acceleration: float,
                  step: int) -> bytes:
    sec, nsec = divmod(stamp_ns, _NS)
    return _pack_state(_ENCAPSULATION, sec, nsec, 1, 0, vehicle_id, position, velocity, acceleration, step)


# mode bytes -> the whole command's pack (the mode string, its NUL and the length in one Struct),
# built once per mode: a command is one pack call, no concatenation.
_COMMAND_PACKS: dict[bytes, tuple] = {}


def _command_pack(mode: bytes):
    got = _COMMAND_PACKS.get(mode)
    if got is None:
        got = _COMMAND_PACKS[mode] = (struct.Struct(f"<4siiIB3xI4xQdI{len(mode) + 1}s").pack, len(mode) + 1,
                                      bytes(mode) + b"\x00")
    return got


def acceleration_command(stamp_ns: int, vehicle_id: int, step: int, acceleration: float, mode: bytes) -> bytes:
    """``mode`` is the ASCII mode name (e.g. b"povm"), without NUL."""
    pack, length, mode_z = _COMMAND_PACKS.get(mode) or _command_pack(mode)
    sec, nsec = divmod(stamp_ns, _NS)
    return pack(_ENCAPSULATION, sec, nsec, 1, 0, vehicle_id, step, acceleration, length, mode_z)


def _after_header(data) -> int:
    """Offset (from the buffer start) just past a std_msgs/Header, aligned to 4."""
    _sec, _nsec, flen = _HEADER.unpack_from(data, 4)
    off = 16 + flen
    return off + (-(off - 4) % 4)


def _align8(off: int) -> int:
    return off + (-(off - 4) % 8)


def decode_vehicle_state(data) -> tuple[int, int, float, float, float, int]:
    """(stamp_ns, vehicle_id, position, velocity, acceleration, step)."""
    sec, nsec, _ = _HEADER.unpack_from(data, 4)
    off = _after_header(data)
    (vid,) = _U32.unpack_from(data, off)
    x, v, a, step = _TAIL_STATE.unpack_from(data, _align8(off + 4))
    return sec * 1_000_000_000 + nsec, vid, x, v, a, step


def decode_command(data) -> tuple[int, int, int, float, str]:
    """(stamp_ns, vehicle_id, step, acceleration, mode)."""
    sec, nsec, _ = _HEADER.unpack_from(data, 4)
    off = _after_header(data)
    (vid,) = _U32.unpack_from(data, off)
    off = _align8(off + 4)
    step, acc = _TAIL_COMMAND.unpack_from(data, off)
    (n,) = _U32.unpack_from(data, off + 16)
    mode = bytes(data[off + 20:off + 20 + n - 1]).decode(errors="replace")
    return sec * 1_000_000_000 + nsec, vid, step, acc, mode


def read_vehicle_state(data) -> tuple[int, int, float, float, float, int, bool] | None:
    """Total decoder for bytes from the network: (stamp_ns, vehicle_id, position, velocity,
    acceleration, step, last) or None when the bytes are not a little-endian CDR VehicleState
    (too short, an impossible frame_id length, nanoseconds >= 1 s). ``last``: the frame_id is
    empty (the slot's last copy). Values are not judged here (NaN, huge steps: the caller's)."""
    try:
        if len(data) == 60:  # the common case, our own encoding: one unpack
            enc, sec, nsec, flen, nul, vid, x, v, a, step = _STATE_EXACT.unpack(data)
            if enc == _CDR_LE and flen == 1 and nul == b"\x00" and nsec < _NS:
                return sec * _NS + nsec, vid, x, v, a, step, True
        if data[:2] != _CDR_LE:
            return None
        sec, nsec, flen = _HEADER.unpack_from(data, 4)
        if nsec >= _NS:
            return None
        off = 16 + flen  # past the end when flen is absurd: unpack_from raises
        off += -(off - 4) % 4
        (vid,) = _U32.unpack_from(data, off)
        x, v, a, step = _TAIL_STATE.unpack_from(data, _align8(off + 4))
    except (struct.error, TypeError, ValueError):
        return None
    return sec * _NS + nsec, vid, x, v, a, step, flen <= 1


def read_command(data) -> tuple[int, int, int, float, str] | None:
    """Total :func:`decode_command` for bytes from the network: the same tuple, or None when the
    bytes are not a little-endian CDR AccelerationCommand (the mode is cut to 64 characters)."""
    try:
        if data[:2] != _CDR_LE:
            return None
        sec, nsec, flen = _HEADER.unpack_from(data, 4)
        if nsec >= _NS:
            return None
        off = 16 + flen
        off += -(off - 4) % 4
        (vid,) = _U32.unpack_from(data, off)
        off = _align8(off + 4)
        step, acc = _TAIL_COMMAND.unpack_from(data, off)
        (n,) = _U32.unpack_from(data, off + 16)
        if n < 1 or off + 20 + n > len(data):
            return None
        mode = bytes(data[off + 20:off + 20 + min(n - 1, 64)]).decode(errors="replace")
    except (struct.error, TypeError, ValueError):
        return None
    return sec * _NS + nsec, vid, step, acc, mode
