"""A hostile rclpy process on a run's domain (run by test_adversarial_world.py).

Usage: python adversary_world.py --at-step K ATTACK [ATTACK ...]

It observes the run like a recorder (``/world/states`` and ``/world/scenario``, so the run's
``--wait-observers 1`` holds step 0 for it), creates one publisher per attacked topic, waits
until each is matched by the world (``get_subscription_count``), and once it has seen the
state of step K it sends every attack. It prints one JSON line: whether every publisher
matched, the step it attacked at, each attack's publisher gid (hex) and how many messages it
sent. Its environment (ROS_DOMAIN_ID, ROS_AUTOMATIC_DISCOVERY_RANGE) is the test's.

Attacks (TOPIC:PAYLOAD):
  events-raw      raw bytes that are no WorldEvent on /vehicles/events
  events-poison   a well-typed WorldEvent claiming vehicle 2, step 10**15, a 100 kB detail
  events-alien    a well-typed WorldEvent for vehicle 99
  cmd-raw         raw bytes on /vehicle_2/cmd
  cmd-poison      a well-typed command for vehicle 2 at every step, NaN acceleration
  disturb-raw     raw bytes that are no String on /world/disturb
  disturb-deep    a 20 000-deep nested list (40 kB)
  disturb-laughs  a 400-byte billion-laughs YAML
  disturb-huge    set_velocity 1e308 on vehicle 2
  flood-events    /vehicles/events as fast as it can, until the run ends (at most 8 s)
  flood-cmd       /vehicle_2/cmd likewise (well-typed, vehicle 2, the current step)
"""

from __future__ import annotations

import argparse
import json
import math
import struct
import sys
import time

import rclpy
from platoon_msgs.msg import AccelerationCommand, PlatoonState, WorldEvent
from rclpy.duration import Duration
from std_msgs.msg import String

from platoon_ros import cdr
from platoon_ros.ros import qos, wire

# 9**9 strings once expanded, in a value the validator prints; the anchors keep it at 400 bytes
LAUGHS_VALUE = (
    "[&a [lol,lol,lol,lol,lol,lol,lol,lol,lol], "
    + ", ".join(f"&{c} [{','.join(['*' + p] * 9)}]" for p, c in zip("abcdefgh", "bcdefghi"))
    + "]"
)
# Not CDR of anything: an encapsulation header, then a string length far past the end.
GARBAGE = b"\x00\x01\x00\x00" + struct.pack("<I", 0xFFFFFFF0) + b"\xff" * 11

TOPICS = {
    "events": ("/vehicles/events", WorldEvent),
    "cmd": ("/vehicle_2/cmd", AccelerationCommand),
    "disturb": ("/world/disturb", String),
}
FLOOD_S = 8.0


def payloads(attack: str, step: int, dt_ns: int) -> list[bytes]:
    if attack.endswith("-raw"):
        return [GARBAGE, b"", b"\x01"]
    if attack == "events-poison":
        return [cdr.world_event(0, 10**15, 4, "rejected", 2, 0.0, "x" * 100_000)]
    if attack == "events-alien":
        return [cdr.world_event(step * dt_ns, step, 3, "degraded", 99, 0.0, "vehicle 99 degraded")]
    if attack == "cmd-poison":
        return [wire.acceleration_command(j * dt_ns, 2, j, math.nan, b"povm") for j in range(step, step + 5)]
    if attack == "disturb-deep":
        return [cdr.string("[" * 20_000 + "]" * 20_000)]
    if attack == "disturb-laughs":
        return [cdr.string(f"{{time: {(step + 3) * dt_ns / 1e9}, vehicle: 2, set_velocity: {LAUGHS_VALUE}}}")]
    if attack == "disturb-huge":
        return [cdr.string(f"{{time: {(step + 3) * dt_ns / 1e9}, vehicle: 2, set_velocity: 1.0e+308}}")]
    raise SystemExit(f"unknown attack {attack!r}")


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--at-step", type=int, required=True)
    ap.add_argument("--dt", type=float, default=0.1)
    ap.add_argument("attacks", nargs="+")
    opts = ap.parse_args()
    dt_ns = round(opts.dt * 1e9)
    rclpy.init()
    node = rclpy.create_node("adversary")
    out: dict = {"matched": False, "attacked_at": None, "gid": {}, "sent": {}}
    try:
        seen = {"step": -1}

        def on_state(data) -> None:
            seen["step"] = max(seen["step"], cdr.decode_platoon_state(data)[1])

        node.create_subscription(PlatoonState, "/world/states", on_state, qos.OBSERVER, raw=True)
        node.create_subscription(String, "/world/scenario", lambda _m: None, qos.LATCHED)
        pubs = {}
        for attack in opts.attacks:
            topic, msg_type = TOPICS[attack.split("-")[1] if attack.startswith("flood") else attack.split("-")[0]]
            pub = pubs[attack] = node.create_publisher(msg_type, topic, qos.STEP)
            mine = [
                e
                for e in node.get_publishers_info_by_topic(topic)
                if e.node_name == "adversary" and bytes(e.endpoint_gid) not in out["gid"].values()
            ]
            out["gid"][attack] = bytes(mine[-1].endpoint_gid).hex()
        deadline = time.monotonic() + 60
        while not all(p.get_subscription_count() >= 1 for p in pubs.values()):
            if time.monotonic() > deadline:
                return 1
            rclpy.spin_once(node, timeout_sec=0.05)
        out["matched"] = True
        while seen["step"] < opts.at_step and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
        out["attacked_at"] = seen["step"]
        for attack, pub in pubs.items():
            if not attack.startswith("flood"):
                for data in payloads(attack, seen["step"], dt_ns):
                    pub.publish(data)
                out["sent"][attack] = len(payloads(attack, seen["step"], dt_ns))
        floods = {a: p for a, p in pubs.items() if a.startswith("flood")}
        end = time.monotonic() + FLOOD_S
        while floods and time.monotonic() < end and all(p.get_subscription_count() for p in floods.values()):
            for attack, pub in floods.items():
                j = seen["step"]
                data = (
                    cdr.world_event(j * dt_ns, j, 3, "degraded", 2, 0.0, "flood")
                    if attack == "flood-events"
                    else wire.acceleration_command(j * dt_ns, 2, j, 50.0, b"flood")
                )
                for _ in range(200):
                    pub.publish(data)
                out["sent"][attack] = out["sent"].get(attack, 0) + 200
            rclpy.spin_once(node, timeout_sec=0)
        for pub in pubs.values():  # every attack delivered before this node goes away
            pub.wait_for_all_acked(Duration(seconds=5))
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        print(json.dumps(out), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
