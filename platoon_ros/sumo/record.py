"""What a SUMO world adds to a run's bag: ``/world/traffic`` each step, cut-ins on ``/world/events``."""

from __future__ import annotations

from typing import Any

from platoon_ros.codec import public
from platoon_ros.ros.interface import TRAFFIC, TRAFFIC_STATE, TRAFFIC_TOPIC, resolve
from platoon_ros.sumo.world import Traffic

RECORDED_TOPIC = resolve(TRAFFIC_TOPIC)  # an in-process run is in the root namespace

MAX_TRAFFIC = 10_000  # background vehicles in one message


def encode_traffic(stamp_ns: int, t: Traffic) -> bytes:
    """platoon_msgs/msg/TrafficState through rosbags' public serializer."""
    import numpy as np

    n = min(len(t.ids), MAX_TRAFFIC)
    msg = public.typestore().types[TRAFFIC_STATE](
        header=public._header(stamp_ns),
        step=int(t.step),
        ids=[public._text(i[:200]) for i in t.ids[:n]],
        lanes=[public._text(i[:200]) for i in t.lanes[:n]],
        lane_position=np.asarray(t.lane_position[:n], dtype=np.float64),
        x=np.asarray(t.x[:n], dtype=np.float64),
        y=np.asarray(t.y[:n], dtype=np.float64),
        speed=np.asarray(t.speed[:n], dtype=np.float64),
    )
    return public.encode(TRAFFIC_STATE, msg)


def decode_traffic(data: Any) -> Any:
    """A TrafficState as rosbags decodes it (trusted bytes: our own bags, tests)."""
    return public.decode(TRAFFIC_STATE, data)


def by_step(world: Any, dt_ns: int) -> dict[int, list[tuple[str, bytes]]]:
    """step -> [(topic, CDR)] of the world's traffic and cut-in events (an in-process run's bag)."""
    from platoon_ros.ros.interface import EVENTS_TOPIC

    out: dict[int, list[tuple[str, bytes]]] = {}
    for t in world.traffic:
        out.setdefault(t.step, []).append((RECORDED_TOPIC, encode_traffic(t.step * dt_ns, t)))
    for step, kind, vid, value, detail in world.events:
        data = public.encode_event(step * dt_ns, step, TRAFFIC, kind, vid, value, detail)
        out.setdefault(step, []).append((resolve(EVENTS_TOPIC), data))
    return out
