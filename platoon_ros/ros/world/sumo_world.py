"""The world node with ``world.engine: sumo``: SUMO advances the kernel's state (``platoon_ros.sumo``).

Three hooks, each a few lines in ``node.py``: :func:`start` builds the SUMO world the kernel is
given as its world engine; :func:`sensed_commands` (before ``kernel.finish``) replaces the command
of every vehicle that senses a non-member ahead, evaluating its controller on that sensed
predecessor (``sumo.sensed``: the same function the in-process engine uses, so both backends agree);
:func:`publish` (after ``/world/states`` of step j) sends and records ``/world/traffic`` and the
cut-in events of the steps up to j.
"""

from __future__ import annotations

from typing import Any

from platoon_ros.model.spec import Scenario
from platoon_ros.ros.interface import TRAFFIC, TRAFFIC_STATE, TRAFFIC_TOPIC, resolve


class SumoLink:
    """The node's side of one SUMO world: what is published so far, and the traffic publisher."""

    def __init__(self, node: Any, scenario: Scenario):
        from platoon_ros.sumo.world import SumoWorld

        self.world = SumoWorld(scenario, gui=scenario.world.gui)
        self.traffic = self.world.flow > 0
        self.sent_events = 0
        self.raw_traffic = None
        self.topic = resolve(TRAFFIC_TOPIC, node.get_namespace())  # what the bag records
        if self.traffic:
            from platoon_msgs.msg import TrafficState

            from platoon_ros.ros import qos

            self.raw_traffic = node.create_publisher(TrafficState, TRAFFIC_TOPIC, qos.STEP).handle.publish_raw


def start(node: Any, scenario: Scenario) -> SumoLink | None:
    """The SUMO world of a scenario with ``world.engine: sumo`` (else None)."""
    if scenario.world.engine != "sumo":
        return None
    return SumoLink(node, scenario)


def bag_topics(link: SumoLink | None, step_qos: dict) -> list[tuple[str, str, dict]]:
    return [(link.topic, TRAFFIC_STATE, step_qos)] if link is not None and link.traffic else []


def sensed_commands(world: Any, link: SumoLink, j: int) -> None:
    """In place: ``world.cmd[j]`` of the vehicles that sense a non-member ahead at step j."""
    sumo = link.world
    if not sumo.sensed:
        return
    from platoon_ros.sumo.sensed import FIELDS, sensed_command

    kernel = world.kernel
    row = {f: a[0] for f, a in kernel.delivered(j, FIELDS).items()}
    degraded = kernel.degraded(j)
    for k, seen in sumo.sensed.items():
        if world.dead[k]:
            continue  # the timeout policy answers for it
        world.cmd[j, k] = sensed_command(
            world.p,
            k + 1,
            float(world.pos[j, k]),
            float(world.vel[j, k]),
            row,
            seen,
            degraded,
            sumo.policy,
            float(world.acc[j - 1, k]) if j else 0.0,
            float(world.cmd[j - 1, k]) if j else 0.0,
        )


def publish(world: Any, link: SumoLink, j: int) -> None:
    """Send and record the traffic and the cut-in events of the steps up to j."""
    from platoon_ros.sumo.record import encode_traffic

    sumo = link.world
    while link.sent_events < len(sumo.events) and sumo.events[link.sent_events][0] <= j:
        step, kind, vid, value, detail = sumo.events[link.sent_events]
        world.event(step, TRAFFIC, kind, vid, value, detail)
        link.sent_events += 1
    sent = 0
    for t in sumo.traffic:
        if t.step > j:
            break
        data = encode_traffic(t.step * world.dt_ns, t)
        if link.raw_traffic is not None:
            link.raw_traffic(data)
        if world.bag is not None:
            world.bag.add(link.topic, t.step * world.dt_ns, data)
        sumo.held -= len(t.ids)
        sent += 1
    del sumo.traffic[:sent]  # sent and recorded: the world node holds no history of it


def close(link: SumoLink | None) -> None:
    if link is not None:
        link.world.close()
