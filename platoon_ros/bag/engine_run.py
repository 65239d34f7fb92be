""":func:`write_run`: an in-process run written as the ROS runtime records it."""

from __future__ import annotations

from pathlib import Path

from platoon_ros.bag.errors import BagWriteFailed
from platoon_ros.bag.topics import (
    CLOCK,
    CLOCK_TOPIC,
    EVENTS_TOPIC,
    PLATOON_STATE,
    SCENARIO_TOPIC,
    STATES_TOPIC,
    STRING,
    WORLD_EVENT,
)
from platoon_ros.bag.writer import TRANSIENT_LOCAL, BagWriter
from platoon_ros.scenario import dump


def write_run(result, directory: str | Path, compression: str | None = None, run: int = 0, clock: bool = False) -> Path:
    """Write an in-process run (``engine.RunResult``) as the ROS runtime records it.

    ``/world/scenario`` first (stamp 0), then ``/world/states`` for steps 0..steps, with
    collisions on ``/world/events`` at the step they happen.
    """
    from platoon_ros import codec

    s = result.scenario
    dt_ns = int(round(s.simulation.dt * 1e9))
    w = BagWriter(directory, compression)
    try:
        w.add_topic(SCENARIO_TOPIC, STRING, TRANSIENT_LOCAL)
        w.add_topic(STATES_TOPIC, PLATOON_STATE)
        w.add_topic(EVENTS_TOPIC, WORLD_EVENT)
        if clock:
            w.add_topic(CLOCK_TOPIC, CLOCK)
        sumo: dict[int, list] = {}  # world.engine sumo: traffic and cut-ins (platoon_ros.sumo.record)
        if getattr(result, "world", None) is not None:
            from platoon_ros.sumo import record

            sumo = record.by_step(result.world, dt_ns)
            if result.world.record_traffic and result.world.flow > 0:
                w.add_topic(record.RECORDED_TOPIC, record.TRAFFIC_STATE)
        w.write(SCENARIO_TOPIC, 0, codec.encode_string(dump(s)))
        pos, vel, acc = result.position[:, run], result.velocity[:, run], result.acceleration[:, run]
        collisions: dict[int, list] = {}
        for r, step, k, h in result.collisions:
            if r == run:
                collisions.setdefault(step, []).append((k, h))
        faults: dict[int, list] = {}  # injected faults and the reactions to them, as the world records them
        from platoon_ros.model import schedule
        from platoon_ros.model.platoon import Platoon

        for step, category, kind, k, value, detail in schedule.events(Platoon.from_scenario(s)):
            faults.setdefault(step, []).append((category, kind, k, value, detail))  # controller_switched
        if s.faults:
            from platoon_ros.model.degradation import Degradation
            from platoon_ros.model.faults import FaultPlan

            fp = FaultPlan.from_scenario(s)
            events = fp.timeline() + Degradation(s, fp).events()  # (sorted: timeline first within a step)
            for step, category, kind, k, value, detail in sorted(events, key=lambda e: (e[0], e[1])):
                faults.setdefault(step, []).append((category, kind, k, value, detail))
        for j in range(pos.shape[0]):
            t = j * dt_ns
            if clock:
                w.write(CLOCK_TOPIC, t, codec.encode_clock(t))
            w.write(STATES_TOPIC, t, codec.encode_platoon_state(t, j, pos[j], vel[j], acc[j]))
            for k, h in collisions.get(j, ()):
                w.write(
                    EVENTS_TOPIC,
                    t,
                    codec.encode_event(t, j, 0, "collision", k, h, f"vehicle {k} headway {h:.3f} m < vehicle length"),
                )
            for category, kind, k, value, detail in faults.get(j, ()):
                w.write(EVENTS_TOPIC, t, codec.encode_event(t, j, category, kind, k, value, detail))
            for topic, data in sumo.get(j, ()):
                w.write(topic, t, data)
    finally:
        w.close({"backend": "inprocess", "status": "ok"})
    if w.failed is not None:  # a failure during close (a failure while writing raised already)
        raise BagWriteFailed(w.failed)
    return Path(directory)
