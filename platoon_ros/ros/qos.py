"""The QoS of every runtime topic, in one place (README "Topics" lists them).

Lockstep must never drop a message, so every topic is reliable. Per-step topics keep
the last ``DEPTH`` samples: in lockstep at most one step's message per topic is in
flight, so 100 leaves a wide margin, and in realtime mode a slow reader loses only
samples older than 100 steps. ``/world/scenario`` is transient-local, depth 1, so a
node that joins late still gets it.

Two per-step topics are transient-local too, for vehicles that join mid-run: the broadcasts
``/vehicle_<k>/position`` (``BROADCAST``, depth 100: a P-OVM follower that subscribes to its
predecessor only when it degrades, or a restarted vehicle, still gets slot j and the slots
before it) and the ego states (``EGO``, depth 1: a restarted vehicle gets the step it must
answer). In lockstep one ego state per vehicle is in flight at a time, so depth 1 drops nothing.
"""

from __future__ import annotations

from typing import Any

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

DEPTH = 100

STEP = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=DEPTH,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
BROADCAST = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=DEPTH,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
EGO = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
LATCHED = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
# Observers outside the step loop (live analysis, the Foxglove bridge) spin an executor and may
# fall behind a fast run: a deeper queue, so that they miss nothing while they catch up.
OBSERVER = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

# The same profiles as rosbag2 metadata records them (``bag.Qos`` keyword arguments).
_BAG: dict[str, dict[str, Any]] = {
    "BAG_STEP": {"depth": DEPTH},
    "BAG_BROADCAST": {"durability": "transient_local", "depth": DEPTH},
    "BAG_LATCHED": {"durability": "transient_local", "depth": 1},
}


def __getattr__(name: str) -> Any:
    """``BAG_STEP``, ``BAG_BROADCAST``, ``BAG_LATCHED`` as ``bag.Qos``, made at first use: the bag
    package imports mcap (about 40 ms), which a vehicle process, importing this module, never needs."""
    if name in _BAG:
        from platoon_ros.bag import Qos

        value = globals()[name] = Qos(**_BAG[name])
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
