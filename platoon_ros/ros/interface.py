"""The run's ROS interface in one place: topic names, message types and event categories.

A leaf (no rclpy): the world and vehicle nodes, the recorder, the bag reader and the live view
all take names from here. The QoS of each topic, with the reason for it, is in ``ros/qos.py``.

Topics (vehicles numbered 1..N from the back; N is the platoon leader):

=============================  ===============================  ==========================  ==================
topic                          type                             publisher                   subscribers
=============================  ===============================  ==========================  ==================
``/clock``                     rosgraph_msgs/Clock              world                       every node
``/world/scenario``            std_msgs/String                  world (latched)             vehicles, observers
``/world/states``              platoon_msgs/PlatoonState        world                       observers
``/world/events``              platoon_msgs/WorldEvent          world                       observers
``/world/traffic``             platoon_msgs/TrafficState        world (world.engine sumo)   observers
``/world/disturb``             std_msgs/String (one YAML)       anyone (an operator)        world
``/vehicle_<i>/ego_state``     platoon_msgs/VehicleState        world                       vehicle i
``/vehicle_<k>/position``      platoon_msgs/VehicleState        world (the channel)         vehicles whose law reads k
``/vehicle_<i>/cmd``           platoon_msgs/AccelerationCommand vehicle i                   world
``/vehicles/events``           platoon_msgs/WorldEvent          vehicles                    world
=============================  ===============================  ==========================  ==================
"""

from __future__ import annotations

from enum import IntEnum

CLOCK_TOPIC = "/clock"
SCENARIO_TOPIC = "/world/scenario"
STATES_TOPIC = "/world/states"
EVENTS_TOPIC = "/world/events"
TRAFFIC_TOPIC = "/world/traffic"  # world.engine sumo: the background vehicles, each step
DISTURB_TOPIC = "/world/disturb"
VEHICLE_EVENTS_TOPIC = "/vehicles/events"

PLATOON_STATE = "platoon_msgs/msg/PlatoonState"
VEHICLE_STATE = "platoon_msgs/msg/VehicleState"
ACCELERATION_COMMAND = "platoon_msgs/msg/AccelerationCommand"
WORLD_EVENT = "platoon_msgs/msg/WorldEvent"
TRAFFIC_STATE = "platoon_msgs/msg/TrafficState"
STRING = "std_msgs/msg/String"
CLOCK = "rosgraph_msgs/msg/Clock"

# header.frame_id of a broadcast copy that another copy of the same slot follows (duplicate
# and reorder faults): slot j of a link is complete at its first copy without it.
MORE_FRAME = "more"
# What rmw reports as the node of an endpoint whose node discovery has not named yet.
UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"


class EventCategory(IntEnum):
    """``platoon_msgs/WorldEvent``'s categories (its constants, in the same order)."""

    COLLISION = 0
    DISTURBANCE = 1
    FAULT = 2
    REACTION = 3
    INFO = 4
    TRAFFIC = 5  # SUMO's background traffic: cut_in, cut_out


COLLISION, DISTURBANCE, FAULT, REACTION, INFO, TRAFFIC = (int(c) for c in EventCategory)


def node_name(i: int) -> str:
    return f"vehicle_{i}"


def ego_topic(i: int) -> str:
    return f"/vehicle_{i}/ego_state"


def position_topic(k: int) -> str:
    return f"/vehicle_{k}/position"


def cmd_topic(i: int) -> str:
    return f"/vehicle_{i}/cmd"
