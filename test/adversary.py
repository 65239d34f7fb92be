"""A hostile ROS 2 process for test_adversarial.py: it publishes poison on a run's vehicle inputs.

    python test/adversary.py ATTACK TOPIC LISTENERS [--steps N] [--seconds S]

It runs on the domain of its environment (``ROS_DOMAIN_ID``, loopback discovery), as node
``/adversary``. It creates a publisher on TOPIC with the world's QoS, waits until LISTENERS
vehicle readers have matched it, prints ``ready <gid hex>`` once a first batch of ATTACK's
copies is acknowledged by every one of them (so it is in their queues at step 0), and only
then subscribes to ``/world/states`` and
``/world/scenario``: the run's ``--wait-observers 1`` waits for these, so step 0 comes after
the first batch, and the poison reaches the vehicles during the run. Then, every time a new
world state arrives (step j), it publishes ATTACK's copies:

- ``malformed``: raw bytes that are no VehicleState (truncated, an absurd frame_id length, a
  big-endian header, nanoseconds >= 1 s);
- ``poison``: well-typed VehicleStates with NaN, inf, 1e308 and ``step = 2**63``;
- ``ahead``: a plausible broadcast (stamp = slot dt, a believable position) 1000 steps ahead;
- ``next``: NaN copies and plausible copies for slots j + 1 and j + 2, with an empty frame_id
  (each would complete a slot if it were believed);
- ``flood``: as many rejected copies as it can for S seconds (``--seconds``) from step 0.

It ends after the run's last step (``--steps``) or when the world goes away, printing
``sent <count>``.
"""

from __future__ import annotations

import argparse
import math
import struct
import sys
import time

DT = 0.1


def vehicle_state(stamp_s: float, vid: int, x: float, v: float, step: int, frame: str = "") -> bytes:
    from platoon_msgs.msg import VehicleState
    from rclpy.serialization import serialize_message

    m = VehicleState()
    sec = math.floor(stamp_s) if math.isfinite(stamp_s) else 0
    nsec = int((stamp_s - sec) * 1e9) if math.isfinite(stamp_s) else 0
    m.header.stamp.sec, m.header.stamp.nanosec = int(sec), nsec
    m.header.frame_id = frame
    m.vehicle_id, m.position, m.velocity, m.acceleration, m.step = vid, x, v, 0.0, step
    return serialize_message(m)


def malformed() -> list[bytes]:
    good = bytearray(vehicle_state(1.0, 1, 0.0, 0.0, 1))
    absurd_len = bytearray(good)
    absurd_len[12:16] = struct.pack("<I", 0xFFFFFFF0)
    big_endian = bytearray(good)
    big_endian[1] = 0
    bad_nsec = bytearray(good)
    bad_nsec[8:12] = struct.pack("<I", 2_000_000_000)
    # (no empty payload: Fast DDS never acknowledges one, which would block the rest of this stream)
    return [
        b"\x00\x01\x00\x00\x01\x02\x03",
        bytes(good[:40]),
        bytes(absurd_len),
        bytes(big_endian),
        bytes(bad_nsec),
        b"\xff" * 4096,
    ]


def copies(attack: str, vid: int, j: int) -> list[bytes]:
    """What ATTACK publishes once step j's world state is seen (j = -1: before step 0)."""
    if attack == "next":
        return [vehicle_state((j + d) * DT, vid, x, 10.0, j + d) for d in (1, 2) for x in (math.nan, 50.0)]
    j = max(j, 0)
    if attack == "malformed":
        return malformed()
    if attack == "poison":
        return [
            vehicle_state(j * DT, vid, math.nan, 10.0, j),
            vehicle_state(j * DT, vid, 10.0, math.inf, j),
            vehicle_state(j * DT, vid, 1e308, -1e308, j),
            vehicle_state(j * DT, vid, math.nan, 0.0, 2**63),
            vehicle_state(2.0**31 - 1, vid, 5.0, 5.0, 2**64 - 1),
        ]
    if attack == "ahead":
        slot = j + 1000
        return [vehicle_state(slot * DT, vid, 100.0 + 10.0 * slot * DT, 10.0, slot)]
    raise ValueError(attack)


def main() -> int:
    import rclpy
    from platoon_msgs.msg import PlatoonState, VehicleState
    from rclpy.duration import Duration
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import String

    from platoon_ros.ros import qos

    parser = argparse.ArgumentParser()
    parser.add_argument("attack", choices=("malformed", "poison", "ahead", "next", "flood"))
    parser.add_argument("topic")
    parser.add_argument("listeners", type=int)
    parser.add_argument("--steps", type=int, default=30)
    parser.add_argument("--seconds", type=float, default=2.0)
    opts = parser.parse_args()
    vid = int(opts.topic.split("/")[1].split("_")[1])
    rclpy.init()
    node = rclpy.create_node("adversary")
    pub = node.create_publisher(VehicleState, opts.topic, qos.BROADCAST)
    raw = pub.handle.publish_raw
    deadline = time.monotonic() + 60
    while pub.get_subscription_count() < opts.listeners:
        if time.monotonic() > deadline:
            print(f"only {pub.get_subscription_count()} readers of {opts.topic}", file=sys.stderr)
            return 1
        time.sleep(0.01)
    mine = [e for e in node.get_publishers_info_by_topic(opts.topic) if e.node_name == "adversary"]
    # A first batch before step 0 can start, acknowledged by every matched vehicle reader: it is
    # in their queues when the run begins, however fast the run then goes.
    flood = vehicle_state(0.0, vid, math.nan, 0.0, 0)
    first = [flood] * 500 if opts.attack == "flood" else copies(opts.attack, vid, -1)
    for data in first:
        raw(data)
    if not pub.wait_for_all_acked(Duration(seconds=20)):
        print("the first batch was not acknowledged", file=sys.stderr)
        return 1
    sent = len(first)
    print("ready", bytes(mine[0].endpoint_gid).hex(), flush=True)
    newest = [-1]
    node.create_subscription(PlatoonState, "/world/states", lambda m: newest.__setitem__(0, m.step), qos.STEP)
    node.create_subscription(String, "/world/scenario", lambda _m: None, qos.LATCHED)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    done = -1
    deadline = time.monotonic() + 120
    flood_end = time.monotonic() + opts.seconds
    while newest[0] < opts.steps and time.monotonic() < deadline:
        if opts.attack == "flood":
            if time.monotonic() < flood_end:
                for _ in range(50):
                    raw(flood)
                sent += 50
                executor.spin_once(timeout_sec=0.0)
            else:
                executor.spin_once(timeout_sec=0.05)
            continue
        executor.spin_once(timeout_sec=0.05)
        if newest[0] > done:
            done = newest[0]
            for data in copies(opts.attack, vid, done):
                raw(data)
                sent += 1
    print("sent", sent, flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
