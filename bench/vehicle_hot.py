"""One vehicle node's hot path in one process, without the graph's scheduling noise: a stand-in
world node (named ``world``, so the vehicle binds to it) publishes each step's ego state and
broadcasts as the world does, the vehicle process's own loop (``vehicle_node.run_controllers``'s
body: wait, take, answer) answers, and the stand-in takes the command. CPU time per step.

    .venv/bin/python bench/vehicle_hot.py [--steps 4000] [--vehicles 1] [--config FILE] [--profile]

Lockstep on a ring, vehicles 1..K hosted in the one process (K = ``--vehicles``); the figure is the
process's CPU time over the timed steps (the stand-in world's publishes and takes included:
they cost the same on both sides of an A/B of the vehicle code).
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=4000)
    ap.add_argument("--vehicles", type=int, default=1, help="vehicles 1..K in this process")
    ap.add_argument("--config", default=str(REPO / "config" / "paper" / "sim1_1_ovm_a2p4.yaml"))
    ap.add_argument("--profile", action="store_true", help="cProfile the timed loop (top 25 by own time)")
    args = ap.parse_args()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

    import rclpy
    from platoon_msgs.msg import AccelerationCommand, VehicleState, WorldEvent
    from rclpy.node import Node

    from platoon_ros.model.platoon import Platoon
    from platoon_ros.ros import domain, qos
    from platoon_ros.ros import vehicle_node as vn
    from platoon_ros.ros.runtime import StopFlag, Waiter

    try:  # this tree
        from platoon_ros.codec import encode_vehicle_state as encode
        from platoon_ros.ros.interface import VEHICLE_EVENTS_TOPIC, cmd_topic, ego_topic, position_topic
    except ImportError:  # the tree before the rebuild (4c2e78a): no command field, names in vehicle_node
        from platoon_ros.ros.wire import vehicle_state

        def encode(t, k, x, v, a, _u, j):
            return vehicle_state(t, k, x, v, a, j)

        VEHICLE_EVENTS_TOPIC, cmd_topic, ego_topic, position_topic = (
            vn.VEHICLE_EVENTS_TOPIC,
            vn.cmd_topic,
            vn.ego_topic,
            vn.position_topic,
        )
    from platoon_ros.scenario import load_scenario

    steps = args.steps
    scenario = load_scenario(args.config, overrides=[f"simulation.duration={(steps + 10) * 0.1:.1f}"])
    p = Platoon.from_scenario(scenario)
    ids = list(range(1, args.vehicles + 1))
    with domain.acquire() as lease:
        dom = lease.domain_id
        rclpy.init(args=[], domain_id=dom)
        try:
            world = Node("world")
            ego_pubs = {i: world.create_publisher(VehicleState, ego_topic(i), qos.EGO) for i in ids}
            pos_pubs = {
                k: world.create_publisher(VehicleState, position_topic(k), qos.BROADCAST) for k in range(1, p.count + 1)
            }
            cmd_subs = [
                world.create_subscription(AccelerationCommand, cmd_topic(i), lambda _m: None, qos.STEP, raw=True)
                for i in ids
            ]
            world.create_subscription(WorldEvent, VEHICLE_EVENTS_TOPIC, lambda _m: None, qos.STEP, raw=True)
            nodes = [Node(f"vehicle_{i}") for i in ids]
            ctrls = [vn.VehicleController(n, p, i, scenario) for n, i in zip(nodes, ids)]
            stop = StopFlag()
            cmd_wait = Waiter(world.context, cmd_subs)
            x = [22.0 * (k - 1) for k in range(p.count + 1)]

            def publish(j: int) -> None:
                t = j * 100_000_000
                for k, pub in pos_pubs.items():
                    pub.handle.publish_raw(encode(t, k, x[k] + 0.1 * j, 1.0, 0.0, 0.0, j))
                for i, pub in ego_pubs.items():
                    pub.handle.publish_raw(encode(t, i, x[i] + 0.1 * j, 1.0, 0.0, 0.0, j))

            def collect(j: int) -> None:
                got = 0
                while got < len(ids):
                    for s in cmd_wait.wait(1_000_000_000):
                        while s.handle.take_message(s.msg_type, True) is not None:
                            got += 1

            loop = vn.StepLoop(nodes, ctrls, stop) if hasattr(vn, "StepLoop") else None
            step_once = loop.once if loop is not None else _legacy_once(nodes, ctrls, stop, vn)
            # start-up: match, bind, offer the command topics (the vehicle loop's first phase)
            pending = list(ctrls)
            bind = lambda c: c.bind() if hasattr(c, "bind") else True  # noqa: E731
            deadline = time.monotonic() + 30
            while pending and time.monotonic() < deadline:
                for c in [c for c in pending if c.inputs_matched() and bind(c)]:
                    c.create_command_publisher()
                    pending.remove(c)
                time.sleep(0.01)
            if pending:
                raise SystemExit("vehicle_hot: the vehicles did not bind to the stand-in world")
            warm = 200

            def run(first: int, last: int) -> None:
                for j in range(first, last):
                    publish(j)
                    while any(c.next_step <= j for c in ctrls):
                        step_once()
                    collect(j)

            run(0, warm)
            prof = cProfile.Profile() if args.profile else None
            c0, w0 = time.process_time(), time.perf_counter()
            if prof:
                prof.enable()
            run(warm, steps)
            if prof:
                prof.disable()
            cpu, wall = time.process_time() - c0, time.perf_counter() - w0
            n = steps - warm
            print(
                f"vehicle_hot: {args.vehicles} vehicle(s), {n} steps: CPU {cpu / n * 1e6:.1f} us/step, "
                f"wall {wall / n * 1e6:.1f} us/step; load {os.getloadavg()[0]:.1f}"
            )
            if prof:
                pstats.Stats(prof, stream=sys.stdout).sort_stats("tottime").print_stats(25)
        finally:
            rclpy.try_shutdown()


def _legacy_once(nodes, ctrls, stop, vn):
    """The loop body of a vehicle_node without StepLoop (the code before it): one wake-up."""
    from platoon_ros.ros.runtime import POLL_NS, Waiter, take_all

    state = {}

    def build():
        route = {c.ego_sub: (c, 0) for c in ctrls}
        for c in ctrls:
            if c.ego is not None or not hasattr(c, "take"):
                for k, s in c.input_subs.items():
                    route[s] = (c, k)
            c.changed = False
        state["route"], state["waiter"] = route, Waiter(nodes[0].context, list(route))

    build()

    def once():
        for sub in state["waiter"].wait(POLL_NS):
            c, k = state["route"][sub]
            if hasattr(c, "take"):
                c.take(sub, k)
            else:  # before the rebuild
                for data in take_all(sub):
                    c.on_input(k, data) if k else c.on_ego(data)
            c.try_answer(stop)
            if c.changed:
                build()
                break

    return once


if __name__ == "__main__":
    main()
