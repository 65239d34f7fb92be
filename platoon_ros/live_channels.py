"""The live view's channels: which topics it serves, with which schemas, and the layout that plots them.

ros2msg channels (encoding ``cdr``, the schema the bag's concatenated ``.msg`` definitions,
:mod:`platoon_ros.msgdefs`), named by the run's topics relative to its namespace, so one layout
fits every namespace:

- ``/world/states``, ``/world/events``, ``/world/scenario``: always;
- ``/clock`` (rosgraph_msgs/msg/Clock) and, for each vehicle k of 1..N, ``/vehicle_<k>/position``
  (platoon_msgs/msg/VehicleState: its broadcast as the channel delivers it) and ``/vehicle_<k>/cmd``
  (platoon_msgs/msg/AccelerationCommand): on the ROS backend, bridged only while a client is
  subscribed to them (:data:`ON_DEMAND`).

JSON where it adds something: ``/platoon/state`` (one message per step with headways, which
PlatoonState lacks) and ``/platoon/scenario`` (the resolved scenario as a tree).
"""

from __future__ import annotations

import json
import math

import numpy as np

from platoon_ros.bag import ACCELERATION_COMMAND, CLOCK, PLATOON_STATE, STATES_TOPIC, STRING, VEHICLE_STATE, WORLD_EVENT
from platoon_ros.bag import EVENTS_TOPIC as ROS_EVENTS_TOPIC
from platoon_ros.bag import SCENARIO_TOPIC as ROS_SCENARIO_TOPIC
from platoon_ros.model.platoon import headways
from platoon_ros.model.spec import Scenario
from platoon_ros.ros.interface import CLOCK_TOPIC, cmd_topic, position_topic, resolve

STATE_TOPIC = "/platoon/state"
EVENTS_TOPIC = ROS_EVENTS_TOPIC  # the events as the graph has them (ros2msg): a JSON copy adds nothing
SCENARIO_TOPIC = "/platoon/scenario"
WORLD_CHANNELS = {STATES_TOPIC: PLATOON_STATE, ROS_EVENTS_TOPIC: WORLD_EVENT, ROS_SCENARIO_TOPIC: STRING}
ROS_CHANNELS = WORLD_CHANNELS  # the channels of every run (the in-process backend has only these)


def vehicle_channels(count: int, clock: bool = True) -> dict[str, str]:
    """``/clock`` (if ``clock``) and each vehicle's broadcast and command channel: topic -> message type."""
    out = {CLOCK_TOPIC: CLOCK} if clock else {}
    for k in range(1, count + 1):
        out[resolve(position_topic(k))] = VEHICLE_STATE
        out[resolve(cmd_topic(k))] = ACCELERATION_COMMAND
    return out


def ros_name(channel: str) -> str:
    """The ROS name a bridge node in the run's namespace subscribes for a channel: relative
    (``vehicle_3/cmd``), resolved in the namespace; ``/clock`` stays global."""
    return channel if channel == CLOCK_TOPIC else channel.lstrip("/")


_NUMBERS = {"type": "array", "items": {"type": ["number", "null"]}}
STATE_SCHEMA = {
    "type": "object",
    "properties": {
        "step": {"type": "integer"},
        "time": {"type": "number", "description": "simulated time [s]"},
        "position": _NUMBERS,
        "velocity": _NUMBERS,
        "acceleration": _NUMBERS,
        "headway": {**_NUMBERS, "description": "h_i = x_{i+1} - x_i [m], vehicle i at index i - 1"},
        "min_headway": {"type": "number"},
    },
}


def _clean(values) -> list:
    return [None if not math.isfinite(v) else float(v) for v in np.asarray(values, dtype=float).tolist()]


def state_message(scenario: Scenario, step: int, time_s: float, position, velocity, acceleration) -> dict:
    """The JSON of one step on ``/platoon/state``."""
    h = headways(np.asarray(position, dtype=float), scenario.road.length if scenario.road.ring else None)
    finite = h[np.isfinite(h)]
    return {
        "step": int(step),
        "time": float(time_s),
        "position": _clean(position),
        "velocity": _clean(velocity),
        "acceleration": _clean(acceleration),
        "headway": _clean(h),
        "min_headway": float(finite.min()) if finite.size else None,
    }


def layout_json(count: int = 12) -> str:
    """The Foxglove layout of ``config/foxglove_layout.json``: headway and velocity plots, events, raw state.

    Built with the SDK's own layout types, so the file stays valid for the SDK's version.
    """
    import foxglove.layouts as fl

    def series(field: str, unit: str) -> list:
        return [
            fl.PlotSeries(value=f"{STATE_TOPIC}.{field}[{i}]", label=f"{unit} {i + 1}", timestamp_method="receiveTime")
            for i in range(count)
        ]

    def plot(title: str, field: str, unit: str) -> fl.PlotPanel:
        return fl.PlotPanel(
            title=title, config=fl.PlotConfig(paths=series(field, unit), show_legend=True, x_axis_val="timestamp")
        )

    minimum = fl.PlotPanel(
        title="minimum headway [m]",
        config=fl.PlotConfig(
            paths=[
                fl.PlotSeries(value=f"{STATE_TOPIC}.min_headway", label="min headway", timestamp_method="receiveTime")
            ]
        ),
    )
    layout = fl.Layout(
        content=fl.SplitContainer(
            direction="column",
            items=[
                fl.SplitItem(
                    proportion=2,
                    content=fl.SplitContainer(
                        direction="row",
                        items=[
                            fl.SplitItem(content=plot("headway h_i [m]", "headway", "h")),
                            fl.SplitItem(content=plot("velocity v_i [m/s]", "velocity", "v")),
                        ],
                    ),
                ),
                fl.SplitItem(
                    proportion=1,
                    content=fl.SplitContainer(
                        direction="row",
                        items=[
                            fl.SplitItem(content=minimum),
                            fl.SplitItem(content=plot("acceleration a_i [m/s^2]", "acceleration", "a")),
                            fl.SplitItem(
                                content=fl.RawMessagesPanel(
                                    title="events", config=fl.RawMessagesConfig(topic_path=EVENTS_TOPIC)
                                )
                            ),
                        ],
                    ),
                ),
            ],
        )
    )
    return json.dumps(json.loads(layout.to_json()), indent=1) + "\n"
