"""The ROS graph's names that the world's side and the vehicles' side both use (a leaf).

Node names, topics and the broadcast copies' frame marker live here so that neither side has to
import the other's node module for a name (docs/reference/topics.md lists the topics).
"""

from __future__ import annotations

# Where vehicles report their reactions (rejected input, degraded/recovered); the world
# republishes them on /world/events and records them.
VEHICLE_EVENTS_TOPIC = "/vehicles/events"
# header.frame_id of a broadcast copy that another copy of the same slot follows (duplicate
# and reorder faults): slot j of a link is complete at its first copy without it.
MORE_FRAME = "more"


def node_name(i: int) -> str:
    return f"vehicle_{i}"


def cmd_topic(i: int) -> str:
    return f"/vehicle_{i}/cmd"


def ego_topic(i: int) -> str:
    return f"/vehicle_{i}/ego_state"


def position_topic(k: int) -> str:
    return f"/vehicle_{k}/position"
