"""The world node with ``world.engine: sumo``: SUMO advances the kernel's state (``platoon_ros.sumo``).

Two hooks, each a line in ``node.py``: :func:`start` builds the SUMO world the kernel is given as
its world engine (and, with traffic, publishes slot 0 of every follower's ``vehicle_<i>/sensed``);
:func:`publish` (after ``/world/states`` of step j) sends and records ``/world/traffic``, the cut-in
events of the steps up to j and slot j + 1 of ``vehicle_<i>/sensed`` (SUMO's step j has just told
who is ahead at j + 1). The vehicle nodes compute every command themselves, a sensed predecessor's
too (``ros/vehicle_sensed.py``, the in-process engine's function): the world only applies them.
"""

from __future__ import annotations

from typing import Any

from platoon_ros.model.spec import Scenario
from platoon_ros.ros.interface import TRAFFIC, TRAFFIC_STATE, TRAFFIC_TOPIC, VEHICLE_STATE, resolve, sensed_topic

MAX_FRAME = 100  # characters of the other vehicle's SUMO id carried in header.frame_id


class SumoLink:
    """The node's side of one SUMO world: what is published so far, and the traffic publisher."""

    def __init__(self, node: Any, scenario: Scenario):
        from platoon_ros.sumo.world import SumoWorld

        self.world = SumoWorld(scenario, gui=scenario.world.gui)
        self.traffic = self.world.flow > 0
        self.sent_events = 0
        self.raw_traffic = None
        self.unrecorded: list[tuple[str, int, bytes]] = []  # slot 0, sent before the bag opens
        self.topic = resolve(TRAFFIC_TOPIC, node.get_namespace())  # what the bag records
        if self.traffic:
            from platoon_msgs.msg import TrafficState

            from platoon_ros.ros import qos

            self.raw_traffic = node.create_publisher(TrafficState, TRAFFIC_TOPIC, qos.STEP).handle.publish_raw
        # what each follower's own sensor sees ahead: the ego state's QoS (depth 1, transient-local:
        # one slot in flight in lockstep; a restarted vehicle gets the slot it must answer)
        self.followers = self.world.sensing  # 0-based vehicle indices that sense (not the open-road leader)
        self.raw_sensed, self.sensed_topics = [], []
        if self.traffic:
            from platoon_msgs.msg import VehicleState

            from platoon_ros.ros import qos

            for k in self.followers:
                pub = node.create_publisher(VehicleState, sensed_topic(k + 1), qos.EGO)
                self.raw_sensed.append(pub.handle.publish_raw)
                self.sensed_topics.append(pub.topic_name)
        self.sensed_sent = -1
        self._send_sensed(None, 0, int(round(self.world.p.dt * 1e9)))

    def _send_sensed(self, bag: Any, slot: int, dt_ns: int) -> None:
        """Slot ``slot`` of every follower's sensed topic (SUMO's vehicle ahead at that step)."""
        from platoon_ros import codec

        if not self.raw_sensed or slot > self.world.p.steps:
            return
        t_ns = slot * dt_ns
        for k, send, topic in zip(self.followers, self.raw_sensed, self.sensed_topics):
            seen = self.world.sensed.get(k)
            if seen is None:  # its platoon predecessor is ahead: nothing of its own to report
                data = codec.encode_vehicle_state(t_ns, k + 1, 0.0, 0.0, 0.0, 0.0, slot)
            else:
                a = seen.acceleration
                frame = seen.other[:MAX_FRAME] or "?"
                data = codec.encode_vehicle_state(t_ns, k + 1, seen.position, seen.velocity, a, a, slot, frame_id=frame)
            send(data)
            if bag is not None:
                bag.add(topic, t_ns, data)
            else:
                self.unrecorded.append((topic, t_ns, data))
        self.sensed_sent = slot


def start(node: Any, scenario: Scenario) -> SumoLink | None:
    """The SUMO world of a scenario with ``world.engine: sumo`` (else None)."""
    if scenario.world.engine != "sumo":
        return None
    return SumoLink(node, scenario)


def bag_topics(link: SumoLink | None, step_qos: dict) -> list[tuple[str, str, dict]]:
    if link is None or not link.traffic:
        return []
    from dataclasses import asdict

    from platoon_ros.ros import qos

    sensed = asdict(qos.BAG_LATCHED)  # the EGO profile: reliable, transient-local, depth 1
    return [(link.topic, TRAFFIC_STATE, step_qos)] + [(t, VEHICLE_STATE, sensed) for t in link.sensed_topics]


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
    if world.bag is not None:
        for topic, t_ns, data in link.unrecorded:
            world.bag.add(topic, t_ns, data)
    link.unrecorded.clear()
    link._send_sensed(world.bag, j + 1, world.dt_ns)  # who is ahead at j + 1, before its ego states


def close(link: SumoLink | None) -> None:
    if link is not None:
        link.world.close()
