"""A separate rclpy client that inspects a live run's graph (run by test_ros_runtime.py).

Usage: python ros_probe.py NODE [NODE ...] [--expect NODE=TOPIC,...]... [--disturb YAML]...
       [--param NODE] [--observe]

Prints one JSON object: each node's subscribed and published topics, the parameters of
``--param NODE`` as its own parameter service answers them, and whether the world's
/world/disturb reader was matched and acknowledged every ``--disturb``. Each step awaits its
condition (within DEADLINE_S, else exit 1 naming what is missing): every NODE is in the graph,
each ``--expect NODE=TOPIC,...`` (a topic it subscribes to or publishes) is seen, the parameter
service answers (the request sent again until one answer comes back: a service may answer before
it has matched the client's response reader), and the disturbances are acknowledged. With
``--observe`` it then subscribes to /world/states and /world/scenario, so a run started with
``--wait-observers 1`` begins its step 0 only after all of the above, and waits for its first
state. Its environment (ROS_DOMAIN_ID, ROS_AUTOMATIC_DISCOVERY_RANGE) is set by the test.
"""

import argparse
import json
import sys
import time

import rclpy
from rcl_interfaces.srv import GetParameters
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from std_msgs.msg import String

from platoon_ros.ros import qos

DEADLINE_S = 90.0


def topics(node, name: str) -> tuple[list[str], list[str]]:
    subs = sorted(t for t, _ in node.get_subscriber_names_and_types_by_node(name, "/"))
    pubs = sorted(t for t, _ in node.get_publisher_names_and_types_by_node(name, "/"))
    return subs, pubs


def missing(node, names: list[str], expect: dict[str, set[str]]) -> list[str]:
    """What the graph does not show yet: nodes, or expected topics of a node."""
    present = set(node.get_node_names())
    out = [f"node {n}" for n in names if n not in present]
    for n, want in expect.items():
        if n in present:
            subs, pubs = topics(node, n)
            out += [f"{n}: {t}" for t in sorted(want - set(subs) - set(pubs))]
    return out


def parameters(node, executor, target: str, deadline: float) -> dict:
    client = node.create_client(GetParameters, f"/{target}/get_parameters")
    names = ["vehicle_id", "scenario_file", "use_sim_time"]
    futures = []
    while time.monotonic() < deadline:
        futures.append(client.call_async(GetParameters.Request(names=names)))
        resend = time.monotonic() + 1.0
        while time.monotonic() < resend:
            done = next((f for f in futures if f.done()), None)
            if done is not None:
                values = done.result().values
                return {
                    "vehicle_id": values[0].integer_value,
                    "scenario_file": values[1].string_value,
                    "use_sim_time": values[2].bool_value,
                }
            executor.spin_once(timeout_sec=0.05)
    raise TimeoutError(f"{target}'s parameter service did not answer")


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("nodes", nargs="+")
    ap.add_argument("--expect", action="append", default=[])
    ap.add_argument("--disturb", action="append", default=[])
    ap.add_argument("--param")
    ap.add_argument("--observe", action="store_true")
    opts = ap.parse_args()
    expect: dict[str, set[str]] = {}
    for item in opts.expect:
        name, _, listed = item.partition("=")
        expect.setdefault(name, set()).update(listed.split(","))
    rclpy.init()
    node = rclpy.create_node("graph_probe")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    out: dict = {"subscriptions": {}, "publications": {}}
    deadline = time.monotonic() + DEADLINE_S
    try:
        while lacking := missing(node, opts.nodes, expect):
            if time.monotonic() > deadline:
                print(f"ros_probe: not in the graph within {DEADLINE_S:g} s: {lacking}", file=sys.stderr)
                return 1
            executor.spin_once(timeout_sec=0.05)  # the graph cache updates in rmw's own thread
        for n in opts.nodes:
            out["subscriptions"][n], out["publications"][n] = topics(node, n)
        if opts.param:
            out["parameters"] = parameters(node, executor, opts.param, deadline)
        if opts.disturb:
            pub = node.create_publisher(String, "/world/disturb", qos.STEP)
            while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.05)
            out["disturb_matched"] = pub.get_subscription_count() >= 1
            for text in opts.disturb:
                pub.publish(String(data=text))
            # in the world's reader before this probe becomes the observer that step 0 waits for
            out["disturb_acked"] = pub.wait_for_all_acked(Duration(seconds=max(0.0, deadline - time.monotonic())))
        if opts.observe:
            seen = []
            node.create_subscription(String, "/world/scenario", lambda _m: None, qos.LATCHED)
            from platoon_msgs.msg import PlatoonState

            node.create_subscription(PlatoonState, "/world/states", lambda m: seen.append(m.step), qos.STEP)
            while not seen and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.05)
            out["first_step"] = seen[0] if seen else None
    except TimeoutError as err:
        print(f"ros_probe: {err} within {DEADLINE_S:g} s", file=sys.stderr)
        return 1
    finally:
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown()
    json.dump(out, sys.stdout)
    return 0


if __name__ == "__main__":
    sys.exit(main())
