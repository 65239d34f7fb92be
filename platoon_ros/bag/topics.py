"""The topics and message types a run bag records (the names from ``ros.interface``)."""

from __future__ import annotations

from platoon_ros.ros import interface
from platoon_ros.ros.interface import (  # noqa: F401
    ACCELERATION_COMMAND,
    CLOCK,
    CLOCK_TOPIC,
    PLATOON_STATE,
    STRING,
    VEHICLE_STATE,
    WORLD_EVENT,
    resolve,
)

# The names a run in the root namespace records (a run under --namespace NS: /NS/world/states ...).
SCENARIO_TOPIC = resolve(interface.SCENARIO_TOPIC)
STATES_TOPIC = resolve(interface.STATES_TOPIC)
EVENTS_TOPIC = resolve(interface.EVENTS_TOPIC)
