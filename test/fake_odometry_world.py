"""A stand-in for a real vehicle and the platoon around it (run by test_vehicle_adapter.py).

    python fake_odometry_world.py VEHICLE N STEPS DT ODOM_TOPIC CMD_TOPIC accel_stamped|twist [--bad]

Node ``/fake_odometry`` publishes the vehicle's ``nav_msgs/Odometry`` (frame ``odom``, child frame
``base_link``); node ``/world`` publishes every other vehicle's ``platoon_msgs/VehicleState`` broadcast
on ``/vehicle_<k>/position``, as the world does. Step by step (lockstep: step j + 1 only after the
command of step j arrived) it sends step j's odometry and broadcasts and records the command.
With ``--bad``, before step 2's odometry it sends four that must be refused: a NaN position, the
frame ``map``, bytes that are no Odometry and step 0 again; before step 4's, node ``/intruder``
sends a plausible one 50 m ahead from a second publisher, and waits until the vehicle's
reader acknowledged it and the vehicle reported it. It prints one JSON line: the states it
sent, the commands (step, value, stamp ns, frame_id) and the vehicle's events (kind, detail).
"""

from __future__ import annotations

import json
import math
import sys
import time

import rclpy
from geometry_msgs.msg import AccelStamped, Twist
from nav_msgs.msg import Odometry
from platoon_msgs.msg import VehicleState, WorldEvent
from rclpy.duration import Duration
from rclpy.node import Node

from platoon_ros.ros import qos

TIMEOUT_S = 60.0


def state(k: int, j: int, dt: float) -> tuple[float, float]:
    """Vehicle k's (position, velocity) at step j: steady motion about a perturbed ring start."""
    v = 9.0 + 0.35 * k
    return 22.0 * (k - 1) + 1.5 * math.sin(k) + v * j * dt, v


def stamp(msg, ns: int) -> None:
    msg.header.stamp.sec, msg.header.stamp.nanosec = ns // 1_000_000_000, ns % 1_000_000_000


def odometry(x: float, v: float, ns: int, frame: str = "odom") -> Odometry:
    m = Odometry()
    stamp(m, ns)
    m.header.frame_id, m.child_frame_id = frame, "base_link"
    m.pose.pose.position.x, m.twist.twist.linear.x = x, v
    return m


def main() -> int:
    vid, n, steps = (int(a) for a in sys.argv[1:4])
    dt = float(sys.argv[4])
    odom_topic, cmd_topic, kind = sys.argv[5:8]
    bad = "--bad" in sys.argv
    dt_ns = int(round(dt * 1e9))
    rclpy.init()
    world, car = Node("world"), Node("fake_odometry")
    odom_pub = car.create_publisher(Odometry, odom_topic, 10)
    pubs = {
        k: world.create_publisher(VehicleState, f"/vehicle_{k}/position", qos.BROADCAST)
        for k in range(1, n + 1)
        if k != vid
    }
    commands, events = [], []

    def on_cmd(m) -> None:
        if kind == "accel_stamped":
            ns = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
            commands.append([ns // dt_ns, m.accel.linear.x, ns, m.header.frame_id])
        else:
            commands.append([len(commands), m.linear.x, None, None])

    world.create_subscription(AccelStamped if kind == "accel_stamped" else Twist, cmd_topic, on_cmd, 10)
    world.create_subscription(WorldEvent, "/vehicles/events", lambda m: events.append([m.kind, m.detail]), qos.STEP)
    sent: dict[int, dict[int, list[float]]] = {}

    def spin_until(done) -> bool:
        deadline = time.monotonic() + TIMEOUT_S
        while not done():
            if time.monotonic() > deadline:
                return False
            rclpy.spin_once(world, timeout_sec=0.05)
        return True

    # the vehicle offers its command topic once it has matched and bound its inputs
    if not spin_until(lambda: world.count_publishers(cmd_topic) > 0 and world.count_publishers("/vehicles/events") > 0):
        print(json.dumps({"error": "the vehicle never offered its command topic"}), flush=True)
        return 1
    for j in range(steps + 1):
        x, v = state(vid, j, dt)
        if bad and j == 2:
            odom_pub.publish(odometry(math.nan, v, j * dt_ns))
            odom_pub.publish(odometry(x, v, j * dt_ns, frame="map"))
            odom_pub.publish(b"\x00\x01\x00\x00" + b"\xff" * 12)  # serialized bytes: no Odometry
            odom_pub.publish(odometry(*state(vid, 0, dt), 0))
        if bad and j == 4:  # a second publisher of the odometry topic, once the vehicle hears it
            intruder = Node("intruder")
            forged = intruder.create_publisher(Odometry, odom_topic, 10)
            if not spin_until(lambda: forged.get_subscription_count() > 0):
                print(json.dumps({"error": "the vehicle never matched the intruder"}), flush=True)
                return 1
            forged.publish(odometry(x + 50.0, v, j * dt_ns))
            # in the vehicle's reader before step 4's own odometry: a reader that has not matched
            # this writer yet drops the copy, and its resend may come after the vehicle finished
            if not forged.wait_for_all_acked(Duration(seconds=TIMEOUT_S)):
                print(json.dumps({"error": "the vehicle never acknowledged the intruder's copy"}), flush=True)
                return 1
            # and reported (at once if its graph names /intruder, else once it waited NAME_WAIT_S
            # for discovery to), before the run goes on
            if not spin_until(lambda: any(kind == "foreign_broadcast" for kind, _ in events)):
                print(json.dumps({"error": "the intruder's copy was never reported", "events": events}), flush=True)
                return 1
        odom_pub.publish(odometry(x, v, j * dt_ns))
        sent[j] = {vid: [x, v]}
        for k, pub in pubs.items():
            xk, vk = state(k, j, dt)
            m = VehicleState()
            stamp(m, j * dt_ns)
            m.vehicle_id, m.position, m.velocity, m.acceleration, m.step = k, xk, vk, 0.0, j
            pub.publish(m)
            sent[j][k] = [xk, vk]
        if not spin_until(lambda: len(commands) > j):
            print(json.dumps({"error": f"no command for step {j}", "events": events}), flush=True)
            return 1
    spin_until(lambda: any(kind == "finished" for kind, _ in events))
    print(json.dumps({"states": sent, "commands": commands, "events": events}), flush=True)
    world.destroy_node()
    car.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
