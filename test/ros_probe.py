"""A separate rclpy client that inspects a live run's graph (run by test_ros_runtime.py).

Usage: python ros_graph_probe.py NODE [NODE ...] [--disturb YAML]... [--param NODE]
Prints one JSON object: each node's subscribed and published topics, the parameters of
``--param NODE`` as its own parameter service answers them, and for each ``--disturb``
whether the world's /world/disturb subscription was matched when it was published.
Its environment (ROS_DOMAIN_ID, ROS_AUTOMATIC_DISCOVERY_RANGE) is set by the test.
"""

import argparse
import json
import sys
import time

import rclpy
from rcl_interfaces.srv import GetParameters
from std_msgs.msg import String

from platoon_ros.ros import qos


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("nodes", nargs="+")
    ap.add_argument("--disturb", action="append", default=[])
    ap.add_argument("--param")
    opts = ap.parse_args()
    rclpy.init()
    node = rclpy.create_node("graph_probe")
    out = {"subscriptions": {}, "publications": {}}
    try:
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            names = set(node.get_node_names())
            if all(n in names for n in opts.nodes) and all(
                any(t.endswith("/ego_state") for t, _ in node.get_subscriber_names_and_types_by_node(n, "/"))
                for n in opts.nodes
                if n.startswith("vehicle_")
            ):
                break
            time.sleep(0.1)
        time.sleep(0.5)  # let the rest of discovery settle
        for n in opts.nodes:
            out["subscriptions"][n] = sorted(t for t, _ in node.get_subscriber_names_and_types_by_node(n, "/"))
            out["publications"][n] = sorted(t for t, _ in node.get_publisher_names_and_types_by_node(n, "/"))
        if opts.param:
            client = node.create_client(GetParameters, f"/{opts.param}/get_parameters")
            if client.wait_for_service(timeout_sec=10):
                names = ["vehicle_id", "scenario_file", "use_sim_time"]
                future = client.call_async(GetParameters.Request(names=names))
                rclpy.spin_until_future_complete(node, future, timeout_sec=10)
                if future.done():
                    values = future.result().values
                    out["parameters"] = {
                        "vehicle_id": values[0].integer_value,
                        "scenario_file": values[1].string_value,
                        "use_sim_time": values[2].bool_value,
                    }
        if opts.disturb:
            pub = node.create_publisher(String, "/world/disturb", qos.STEP)
            deadline = time.monotonic() + 10
            while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
                time.sleep(0.05)
            out["disturb_matched"] = pub.get_subscription_count() >= 1
            for text in opts.disturb:
                pub.publish(String(data=text))
            time.sleep(0.5)  # reliable delivery before this node goes away
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    json.dump(out, sys.stdout)
    return 0


if __name__ == "__main__":
    sys.exit(main())
