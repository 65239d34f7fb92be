"""One codec for every message platoon_ros publishes or records (docs/design/codec.md).

=================== ============================== =========================================
message             encoder                        total decoder (-> values or Malformed)
=================== ============================== =========================================
VehicleState        :func:`encode_vehicle_state`    :func:`decode_vehicle_state`   hand (hot)
AccelerationCommand :func:`encode_command`          :func:`decode_command`         hand (hot)
PlatoonState        :func:`encode_platoon_state`    :func:`decode_platoon_state`   hand (numpy)
WorldEvent          :func:`encode_event`            :func:`decode_event`           hand (start-up)
std_msgs/String     :func:`encode_string`           :func:`decode_string`          rosbags
rosgraph_msgs/Clock :func:`encode_clock`            :func:`decode_clock`           hand (per step)
=================== ============================== =========================================

"hand": a hand-written encoder, kept because ``bench/codec_bench.py`` measures that it pays (the
WorldEvent's: a process's first rosbags encode builds the typestore, about 0.2 s of CPU, which every
vehicle process paid at its first event); "rosbags": encoded by rosbags' public
``Typestore.serialize_cdr`` (``codec.public`` keeps the rosbags encoders of all of them). Every decoder is total:
on any bytes it returns plain values of bounded size or raises :class:`Malformed` (an
:class:`~platoon_ros.errors.InputError`, one line), never struct.error or UnicodeDecodeError.
:func:`decode` / :func:`encode` give rosbags message objects of any registered type.
"""

from platoon_ros.codec.hand import (
    MAX_COMMAND_BYTES,
    MAX_MODE,
    MAX_STATE_BYTES,
    MAX_VEHICLES,
    decode_command,
    decode_command_general,
    decode_platoon_state,
    decode_platoon_state_general,
    decode_vehicle_state,
    encode_clock,
    encode_command,
    encode_event,
    encode_platoon_state,
    encode_vehicle_state,
)
from platoon_ros.codec.public import (
    CLOCK,
    MAX_DETAIL,
    MAX_EVENT_BYTES,
    MAX_KIND,
    MAX_STRING_BYTES,
    STRING,
    WORLD_EVENT,
    decode,
    decode_clock,
    decode_event,
    decode_string,
    encode,
    encode_string,
    typestore,
    warm,
)
from platoon_ros.codec.reader import MAX_FRAME_ID, Malformed, Reader

VEHICLE_STATE = "platoon_msgs/msg/VehicleState"
ACCELERATION_COMMAND = "platoon_msgs/msg/AccelerationCommand"
PLATOON_STATE = "platoon_msgs/msg/PlatoonState"

__all__ = [
    "ACCELERATION_COMMAND",
    "CLOCK",
    "MAX_COMMAND_BYTES",
    "MAX_DETAIL",
    "MAX_EVENT_BYTES",
    "MAX_FRAME_ID",
    "MAX_KIND",
    "MAX_MODE",
    "MAX_STATE_BYTES",
    "MAX_STRING_BYTES",
    "MAX_VEHICLES",
    "PLATOON_STATE",
    "STRING",
    "VEHICLE_STATE",
    "WORLD_EVENT",
    "Malformed",
    "Reader",
    "decode",
    "decode_clock",
    "decode_command",
    "decode_command_general",
    "decode_event",
    "decode_platoon_state",
    "decode_platoon_state_general",
    "decode_string",
    "decode_vehicle_state",
    "encode",
    "encode_clock",
    "encode_command",
    "encode_event",
    "encode_platoon_state",
    "encode_string",
    "encode_vehicle_state",
    "typestore",
    "warm",
]
