"""Hand-written CDR (little endian, XCDR1) encoders for the messages the engine records.

The in-process engine has no rclpy publisher to serialize for it, and encoding a
PlatoonState with numpy is much faster than a generic serializer. The test suite checks
these bytes against rclpy's ``serialize_message`` and decodes them with rosbags.
"""

from __future__ import annotations

import struct

import numpy as np

_ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR_LE
_NS = 1_000_000_000
# builtin_interfaces/Time.sec is an int32; an event's step a uint64, its vehicle id a uint32
_MAX_STAMP_NS = (2**31 - 1) * _NS
_MIN_STAMP_NS = -(2**31) * _NS
_U64, _U32 = 2**64 - 1, 2**32 - 1
# An event's kind and detail are cut to these many characters (a report never grows unbounded).
MAX_KIND, MAX_DETAIL = 64, 1000


def _clamp(value: int, low: int, high: int) -> int:
    return low if value < low else high if value > high else value


def _header(stamp_ns: int, frame_id: str) -> bytes:
    # clamped into Time's range: an event about an absurd stamp or step must still encode
    sec, nsec = divmod(_clamp(int(stamp_ns), _MIN_STAMP_NS, _MAX_STAMP_NS), _NS)
    fid = frame_id.encode(errors="replace") + b"\x00"
    return struct.pack("<iiI", sec, nsec, len(fid)) + fid


def _pad(buf: bytearray, align: int) -> None:
    # alignment counts from the end of the 4-byte encapsulation header
    rem = (len(buf) - 4) % align
    if rem:
        buf.extend(b"\x00" * (align - rem))


def _string(buf: bytearray, text: str) -> None:
    raw = text.encode(errors="replace") + b"\x00"
    _pad(buf, 4)
    buf.extend(struct.pack("<I", len(raw)))
    buf.extend(raw)


def platoon_state(stamp_ns: int, step: int, position, velocity, acceleration, frame_id: str = "") -> bytes:
    """platoon_msgs/msg/PlatoonState for vehicles 1..N."""
    n = len(position)
    buf = bytearray(_ENCAPSULATION)
    buf.extend(_header(stamp_ns, frame_id))
    _pad(buf, 8)
    buf.extend(struct.pack("<Q", step))
    _pad(buf, 4)
    buf.extend(struct.pack("<I", n))
    buf.extend(np.arange(1, n + 1, dtype="<u4").tobytes())
    for arr in (position, velocity, acceleration):
        _pad(buf, 4)
        buf.extend(struct.pack("<I", n))
        if n:
            _pad(buf, 8)
        buf.extend(np.asarray(arr, dtype="<f8").tobytes())
    return bytes(buf)


def string(text: str) -> bytes:
    """std_msgs/msg/String."""
    buf = bytearray(_ENCAPSULATION)
    _string(buf, text)
    return bytes(buf)


def world_event(stamp_ns: int, step: int, category: int, kind: str, vehicle_id: int, value: float,
                detail: str) -> bytes:
    """platoon_msgs/msg/WorldEvent. Total: integers are clamped into their fields' ranges, kind
    and detail cut to ``MAX_KIND`` / ``MAX_DETAIL`` characters (an event reports bad input)."""
    if len(detail) > MAX_DETAIL:
        detail = detail[:MAX_DETAIL - 3] + "..."
    buf = bytearray(_ENCAPSULATION)
    buf.extend(_header(stamp_ns, ""))
    _pad(buf, 8)
    buf.extend(struct.pack("<QB", _clamp(int(step), 0, _U64), _clamp(int(category), 0, 255)))
    _string(buf, kind[:MAX_KIND])
    _pad(buf, 4)
    buf.extend(struct.pack("<I", _clamp(int(vehicle_id), 0, _U32)))
    _pad(buf, 8)
    buf.extend(struct.pack("<d", float(value)))
    _string(buf, detail)
    return bytes(buf)


def clock(stamp_ns: int) -> bytes:
    """rosgraph_msgs/msg/Clock."""
    sec, nsec = divmod(_clamp(int(stamp_ns), _MIN_STAMP_NS, _MAX_STAMP_NS), _NS)
    return _ENCAPSULATION + struct.pack("<iI", sec, nsec)


def decode_platoon_state(data: bytes) -> tuple[int, int, np.ndarray, np.ndarray, np.ndarray]:
    """(stamp_ns, step, position, velocity, acceleration) from a PlatoonState's CDR bytes."""
    mv = memoryview(data)
    sec, nsec, flen = struct.unpack_from("<iiI", mv, 4)
    off = 16 + flen  # 4 encapsulation + 12 header fields
    off = 4 + (((off - 4) + 7) & ~7)
    (step,) = struct.unpack_from("<Q", mv, off)
    off += 8
    (n,) = struct.unpack_from("<I", mv, off)
    off += 4 + 4 * n
    arrays = []
    for _ in range(3):
        off = 4 + (((off - 4) + 3) & ~3)
        (m,) = struct.unpack_from("<I", mv, off)
        off += 4
        if m:
            off = 4 + (((off - 4) + 7) & ~7)
        arrays.append(np.frombuffer(mv, dtype="<f8", count=m, offset=off))
        off += 8 * m
    return sec * 1_000_000_000 + nsec, step, arrays[0], arrays[1], arrays[2]
