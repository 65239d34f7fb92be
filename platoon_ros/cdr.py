"""Old entry points of the engine's encoders: thin re-exports of :mod:`platoon_ros.codec`.

New code calls ``platoon_ros.codec`` directly; these names stay for callers not yet moved
(``ros/world_node.py``, ``ros/world_intake.py``, ``ros/vehicle_node.py``, tests).
"""

from __future__ import annotations

from platoon_ros import codec
from platoon_ros.codec import MAX_DETAIL, MAX_KIND  # noqa: F401  (old names)

platoon_state = codec.encode_platoon_state
world_event = codec.encode_event
string = codec.encode_string
clock = codec.encode_clock
decode_platoon_state = codec.decode_platoon_state
