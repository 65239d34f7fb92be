"""The messages that are not on a hot path, through rosbags' public serializer.

WorldEvent, std_msgs/String and rosgraph_msgs/Clock are encoded by ``rosbags.typesys``
(``Typestore.serialize_cdr``), which needs no rclpy, so the in-process engine writes its bags
with it too. The typestore is ROS 2 Kilted's with our four types registered from their .msg
files (``msgdefs.msg_text``: the installed interface package, else ``msg_schemas/msg``).
Their total decoders use the bounded :class:`Reader`: it gives the precise one-line reason a
message is refused, and per-field limits that the generic deserializer does not have.
"""

from __future__ import annotations

import functools

from platoon_ros.codec.hand import MAX_DETAIL, MAX_KIND, clamp_stamp, cut_detail
from platoon_ros.codec.reader import Malformed, Reader

OUR_TYPES = ("AccelerationCommand", "PlatoonState", "VehicleState", "WorldEvent", "TrafficState")
WORLD_EVENT, STRING, CLOCK = "platoon_msgs/msg/WorldEvent", "std_msgs/msg/String", "rosgraph_msgs/msg/Clock"
# An event's kind and detail are cut to MAX_KIND / MAX_DETAIL characters when encoded (codec.hand: a
# report never grows unbounded); decoded, they may hold up to 4 UTF-8 bytes per character.
MAX_EVENT_BYTES = 8192
MAX_STRING_BYTES = 1 << 20  # a scenario's YAML text (untrusted.MAX_FILE_BYTES)
_U64, _U32 = 2**64 - 1, 2**32 - 1


@functools.cache
def typestore():
    """rosbags' ROS 2 Kilted typestore with platoon_msgs registered."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    from platoon_ros.msgdefs import msg_text

    store = get_typestore(Stores.ROS2_KILTED)
    types = {}
    for name in OUR_TYPES:
        types.update(get_types_from_msg(msg_text(f"platoon_msgs/msg/{name}"), f"platoon_msgs/msg/{name}"))
    store.register(types)
    return store


def warm() -> None:
    """Build the typestore and let rosbags compile the public types' serializers now (about
    0.1 s, once per process), so that a node's first event or clock does not pay it mid-run."""
    encode_event(0, 0, 0, "warm", 0, 0.0, "")
    encode_string("")
    encode_clock(0)


def encode(msgtype: str, msg) -> bytes:
    """CDR bytes of a rosbags message object of ``msgtype``."""
    return bytes(typestore().serialize_cdr(msg, msgtype))


def decode(msgtype: str, data):
    """A rosbags message object (attribute access, arrays as numpy) of trusted CDR bytes, or
    :class:`Malformed`. For our own tools and tests; the network's bytes go through the total
    decoders, which bound every field."""
    try:
        return typestore().deserialize_cdr(bytes(data), msgtype)
    except KeyError:
        raise Malformed(f"{msgtype}: not a known message type") from None
    except Exception as err:  # rosbags raises SerdeError, struct.error, IndexError, UnicodeDecodeError ...
        raise Malformed(f"{msgtype}: not valid CDR ({type(err).__name__})") from None


def _text(s: str) -> str:
    return s.encode(errors="replace").decode()  # a lone surrogate becomes "?" (rosbags encodes strictly)


def _clamp(value: int, low: int, high: int) -> int:
    return low if value < low else high if value > high else value


def _header(stamp_ns: int, frame_id: str = ""):
    t = typestore().types
    sec, nsec = clamp_stamp(stamp_ns)
    return t["std_msgs/msg/Header"](
        stamp=t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), frame_id=_text(frame_id)
    )


def encode_event(
    stamp_ns: int, step: int, category: int, kind: str, vehicle_id: int, value: float, detail: str
) -> bytes:
    """platoon_msgs/msg/WorldEvent. Total: integers are clamped into their fields' ranges, kind
    and detail cut to ``MAX_KIND`` / ``MAX_DETAIL`` characters (an event reports bad input)."""
    detail = cut_detail(detail)
    msg = typestore().types[WORLD_EVENT](
        header=_header(stamp_ns),
        step=_clamp(int(step), 0, _U64),
        category=_clamp(int(category), 0, 255),
        kind=_text(kind[:MAX_KIND]),
        vehicle_id=_clamp(int(vehicle_id), 0, _U32),
        value=float(value),
        detail=_text(detail),
    )
    return encode(WORLD_EVENT, msg)


def decode_event(
    data, max_kind: int = 4 * MAX_KIND, max_detail: int = 4 * MAX_DETAIL, max_bytes: int = MAX_EVENT_BYTES
) -> tuple[int, int, int, str, int, float, str]:
    """(stamp_ns, step, category, kind, vehicle_id, value, detail), or :class:`Malformed`.
    The limits are in UTF-8 bytes; the defaults admit whatever :func:`encode_event` writes."""
    c = Reader(data, max_bytes, "event")
    stamp, _frame = c.header()
    step, category = c.u64(), c.u8()
    kind = c.string(max_kind, "kind")
    vid, value = c.u32(), c.f64()
    detail = c.string(max_detail, "detail")
    c.end()
    return stamp, step, category, kind, vid, value, detail


def encode_string(text: str) -> bytes:
    """std_msgs/msg/String."""
    return encode(STRING, typestore().types[STRING](data=_text(text)))


def decode_string(data, max_len: int = MAX_STRING_BYTES, what: str = "string") -> str:
    """The text of a std_msgs/String of at most ``max_len`` UTF-8 bytes, or :class:`Malformed`."""
    c = Reader(data, max_len + 16, what)
    text = c.string(max_len, "text")
    c.end()
    return text


def encode_clock(stamp_ns: int) -> bytes:
    """rosgraph_msgs/msg/Clock (the stamp clamped into Time's range)."""
    sec, nsec = clamp_stamp(stamp_ns)
    t = typestore().types
    return encode(CLOCK, t[CLOCK](clock=t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)))


def decode_clock(data) -> int:
    """The stamp (ns) of a rosgraph_msgs/Clock, or :class:`Malformed`."""
    c = Reader(data, 64, "clock")
    sec = c.u32()
    sec = sec - (1 << 32) if sec >= 1 << 31 else sec  # an int32
    nsec = c.u32()
    c.end()
    if nsec >= 1_000_000_000:
        raise Malformed(f"clock: nanosec = {nsec}")
    return sec * 1_000_000_000 + nsec
