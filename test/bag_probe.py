"""An independent subscriber for the record/replay tests: plain rclpy, message classes, no platoon_ros.

Usage: python bag_probe.py TOPIC[:latched] ... --until TOPIC=COUNT [--timeout S]
    [--pause-after TOPIC=K --pause-for S --node NAME --pause-calls A,B --resume-calls C]

Prints ``ready`` once subscribed, then one JSON line per message: topic, receive time
(monotonic), and the fields that identify it (a PlatoonState's step and stamp, a Clock's stamp,
a String's length). With ``--pause-after``, after the K-th message on TOPIC it calls
the ``--pause-calls`` services of ``/NAME/`` (std_srvs/Trigger; default ``pause``), printing each
answer, waits S seconds (collecting what still arrives), then calls the ``--resume-calls``
(default ``resume``) and prints those answers too. Ends when TOPIC has COUNT messages
or after the timeout. Its environment (ROS_DOMAIN_ID, discovery range) is set by the test.
"""

import argparse
import json
import sys
import time

import rclpy
from platoon_msgs.msg import PlatoonState
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String
from std_srvs.srv import Trigger

from platoon_ros.ros.runtime import bounded_teardown

TYPES = {"clock": Clock, "states": PlatoonState, "scenario": String}


def type_of(topic: str):
    return TYPES["clock"] if topic == "/clock" else TYPES["scenario"] if topic.endswith("scenario") else PlatoonState


def fields(msg) -> dict:
    if isinstance(msg, Clock):
        return {"clock": msg.clock.sec * 10**9 + msg.clock.nanosec}
    if isinstance(msg, String):
        return {"length": len(msg.data)}
    return {"step": msg.step, "stamp": msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("topics", nargs="+")
    ap.add_argument("--until", required=True)
    ap.add_argument("--timeout", type=float, default=60.0)
    ap.add_argument("--pause-after")
    ap.add_argument("--pause-for", type=float, default=1.5)
    ap.add_argument("--node", default="platoon_replay")
    ap.add_argument("--pause-calls", default="pause")
    ap.add_argument("--resume-calls", default="resume")
    opts = ap.parse_args()
    until_topic, until_count = opts.until.rsplit("=", 1)
    rclpy.init()
    node = rclpy.create_node("bag_probe")
    counts: dict[str, int] = {}

    def emit(**record) -> None:
        print(json.dumps(record), flush=True)

    def callback(topic):
        def on(msg) -> None:
            counts[topic] = counts.get(topic, 0) + 1
            emit(topic=topic, t=time.monotonic(), **fields(msg))

        return on

    for spec in opts.topics:
        topic, _, flag = spec.partition(":")
        qos = QoSProfile(
            depth=1000,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if flag == "latched" else DurabilityPolicy.VOLATILE,
        )
        node.create_subscription(type_of(topic), topic, callback(topic), qos)
    clients = {}
    if opts.pause_after:
        for name in {*opts.pause_calls.split(","), *opts.resume_calls.split(",")}:
            clients[name] = node.create_client(Trigger, f"/{opts.node}/{name}")
        pause_topic, pause_k = opts.pause_after.rsplit("=", 1)
    emit(event="ready")
    paused = False

    def call(name: str) -> None:
        assert clients[name].wait_for_service(timeout_sec=20), name
        future = clients[name].call_async(Trigger.Request())
        rclpy.spin_until_future_complete(node, future, timeout_sec=20)
        answer = future.result()
        emit(event="call", service=name, t=time.monotonic(), success=answer.success, message=answer.message)

    try:
        deadline = time.monotonic() + opts.timeout
        while time.monotonic() < deadline and counts.get(until_topic, 0) < int(until_count):
            rclpy.spin_once(node, timeout_sec=0.05)
            if clients and not paused and counts.get(pause_topic, 0) >= int(pause_k):
                paused = True
                for name in opts.pause_calls.split(","):
                    call(name)
                hold = time.monotonic() + opts.pause_for
                while time.monotonic() < hold:
                    rclpy.spin_once(node, timeout_sec=0.05)
                for name in opts.resume_calls.split(","):
                    call(name)
    finally:
        emit(event="done", counts=counts)
        # its answer is out: a DDS teardown that blocks (seen under load, as the product's own
        # processes saw it: runtime.bounded_teardown) must not hang the test
        with bounded_teardown("bag_probe", lambda: 0):
            node.destroy_node()
            rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
