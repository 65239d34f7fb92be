"""Old entry points of the runtime's per-step messages: thin adapters over :mod:`platoon_ros.codec`.

New code calls ``codec.encode_vehicle_state`` / ``codec.decode_vehicle_state`` (which raise
:class:`codec.Malformed`); ``read_*`` here keep their old contract (None for bad bytes)
for ``ros/vehicle_node.py`` and ``ros/vehicle_intake.py`` until those move.
"""

from __future__ import annotations

from platoon_ros import codec

vehicle_state = codec.encode_vehicle_state
acceleration_command = codec.encode_command
_decode_state = codec.decode_vehicle_state
_decode_command = codec.decode_command
_Malformed = codec.Malformed


def decode_vehicle_state(data) -> tuple[int, int, float, float, float, float, int]:
    """(stamp_ns, vehicle_id, position, velocity, acceleration, command, step), or codec.Malformed."""
    return _decode_state(data)[:7]


def decode_command(data) -> tuple[int, int, int, float, str]:
    """(stamp_ns, vehicle_id, step, acceleration, mode), or codec.Malformed."""
    return _decode_command(data)


def read_vehicle_state(data) -> tuple[int, int, float, float, float, float, int, bool] | None:
    """(stamp_ns, vehicle_id, position, velocity, acceleration, command, step, last) or None when the
    bytes are not a VehicleState; ``last``: the frame_id is empty (the slot's last copy)."""
    try:
        stamp, vid, x, v, a, u, step, frame_id = _decode_state(data)
    except _Malformed:
        return None
    return stamp, vid, x, v, a, u, step, not frame_id


def read_command(data) -> tuple[int, int, int, float, str] | None:
    """:func:`decode_command`, or None when the bytes are not an AccelerationCommand."""
    try:
        return _decode_command(data)
    except _Malformed:
        return None
