"""The run's ROS interface in one place: topic names, message types and event categories.

A leaf (no rclpy): the world and vehicle nodes, the recorder, the bag reader and the live view
all take names from here. The QoS of each topic, with the reason for it, is in ``ros/qos.py``.

Topics (vehicles numbered 1..N from the back; N is the platoon leader):

=============================  ===============================  ==========================  ==================
topic                          type                             publisher                   subscribers
=============================  ===============================  ==========================  ==================
``/clock``                     rosgraph_msgs/Clock              world                       every node
``world/scenario``             std_msgs/String                  world (latched)             vehicles, observers
``world/states``               platoon_msgs/PlatoonState        world                       observers
``world/events``               platoon_msgs/WorldEvent          world                       observers
``world/traffic``              platoon_msgs/TrafficState        world (world.engine sumo)   observers
``world/disturb``              std_msgs/String (one YAML)       anyone (an operator)        world
``vehicle_<i>/ego_state``      platoon_msgs/VehicleState        world                       vehicle i
``vehicle_<k>/position``       platoon_msgs/VehicleState        world (the channel)         vehicles whose law reads k
``vehicle_<i>/sensed``         platoon_msgs/VehicleState        world (sumo, traffic)       vehicle i
``vehicle_<i>/cmd``            platoon_msgs/AccelerationCommand vehicle i                   world
``vehicles/events``            platoon_msgs/WorldEvent          vehicles                    world
=============================  ===============================  ==========================  ==================

Every name but ``/clock`` (global by ROS convention) is relative: a node resolves it in its
namespace, so ``--ros-args -r __ns:=/p1`` (``platoon run --namespace p1``) moves the whole
platoon to ``/p1/world/states`` and so on. A bag records the resolved names (:func:`resolve`).
"""

from __future__ import annotations

import re
from enum import IntEnum

CLOCK_TOPIC = "/clock"
SCENARIO_TOPIC = "world/scenario"
STATES_TOPIC = "world/states"
EVENTS_TOPIC = "world/events"
TRAFFIC_TOPIC = "world/traffic"  # world.engine sumo: the background vehicles, each step
DISTURB_TOPIC = "world/disturb"
VEHICLE_EVENTS_TOPIC = "vehicles/events"
WORLD_NODE = "world"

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
    """The node name the launcher gives vehicle i (a node run by hand may be renamed: its
    ``vehicle_id`` parameter decides which vehicle it is)."""
    return f"vehicle_{i}"


def ego_topic(i: int) -> str:
    return f"vehicle_{i}/ego_state"


def position_topic(k: int) -> str:
    return f"vehicle_{k}/position"


def sensed_topic(i: int) -> str:
    """What vehicle i's own sensor sees ahead (world.engine sumo with traffic): header.frame_id the
    SUMO id of a non-member ahead, or empty while its platoon predecessor is ahead."""
    return f"vehicle_{i}/sensed"


def cmd_topic(i: int) -> str:
    return f"vehicle_{i}/cmd"


# A namespace as ROS accepts one: /-separated tokens of [A-Za-z0-9_], none starting with a digit.
_NAMESPACE = re.compile(r"(/[A-Za-z_][A-Za-z0-9_]*)+")
MAX_NAMESPACE = 100


def namespace_of(name: str) -> str:
    """``name`` ("p1", "/p1", "/fleet/p1") as an absolute namespace ("/p1"); "" and "/" are the
    root "/". Check it with :func:`namespace_problem` first."""
    return "/" + name.strip("/") if name not in ("", "/") else "/"


def namespace_problem(name: str) -> str | None:
    """Why ROS would refuse ``name`` as a namespace (one line), or None. (A leaf: the callers
    raise their own errors.)"""
    text = namespace_of(name)
    if text != "/" and (len(text) > MAX_NAMESPACE or not _NAMESPACE.fullmatch(text)):
        return (
            f"namespace {name[:MAX_NAMESPACE]!r}: must be /-separated names of letters, digits and "
            f"'_', none starting with a digit (at most {MAX_NAMESPACE} characters)"
        )
    return None


def resolve(topic: str, namespace: str = "/") -> str:
    """A topic name as a node in ``namespace`` resolves it (what a bag records): a relative name
    goes under the namespace, an absolute one (``/clock``) stays."""
    if topic.startswith("/"):
        return topic
    return f"{namespace.rstrip('/')}/{topic}"


def node_of(endpoint) -> str:
    """The node of a graph endpoint (rclpy's TopicEndpointInfo) as ``/namespace/name``, or
    UNKNOWN_NODE while discovery has not named it."""
    if endpoint is None or endpoint.node_name == UNKNOWN_NODE:
        return UNKNOWN_NODE
    return f"{endpoint.node_namespace.rstrip('/')}/{endpoint.node_name}"


def world_name(namespace: str = "/") -> str:
    """The world node's fully qualified name in ``namespace`` ("/world", "/p1/world")."""
    return resolve(WORLD_NODE, namespace)
