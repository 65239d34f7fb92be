"""The fault kinds, corruptions, timeout policies, safety defaults and the keys of each fault kind."""

from __future__ import annotations

from typing import Any

FAULT_KINDS = ("kill_vehicle", "outage", "drop", "duplicate", "reorder", "corrupt", "clock_skew")
CORRUPTIONS = ("nan", "inf", "jump", "future_stamp", "past_stamp")
CORRUPT_FIELDS = ("position", "velocity")
TIMEOUT_POLICIES = ("hold", "brake")
# WorldEvent categories (platoon_msgs/msg/WorldEvent.msg)
FAULT, REACTION = 2, 3
# Laws that read the leader's broadcast, and so degrade when it goes stale.
LEADER_LAWS = ("povm", "tovm")
FALLBACK_LAW = "ovm"

SAFETY_DEFAULTS: dict[str, Any] = {
    "stale_after": 1.0,  # s a message may be older than its link's delay + jitter
    "max_speed": 60.0,  # m/s; faster apparent motion is physically impossible
    "future_tolerance": 0.0,  # s a stamp may lie ahead of the receiver's clock
    "timeout_policy": "hold",  # hold | brake: a vehicle that misses the step timeout (--step-timeout)
    "brake_deceleration": 3.0,  # m/s^2, for timeout_policy brake
}

# key -> (required, default); "vehicle" of an outage defaults to the leader (None here).
_COMMON = ("kind", "time")
_KIND_KEYS: dict[str, dict[str, tuple[bool, Any]]] = {
    "kill_vehicle": {"vehicle": (True, None)},
    "outage": {"vehicle": (False, None), "duration": (True, None)},
    "drop": {"vehicle": (True, None), "duration": (False, None), "probability": (False, 1.0)},
    "duplicate": {"vehicle": (True, None), "duration": (False, None)},
    "reorder": {"vehicle": (True, None), "duration": (False, None)},
    "corrupt": {
        "vehicle": (True, None),
        "duration": (False, None),
        "value": (True, None),
        "field": (False, "position"),
        "magnitude": (False, None),
    },
    "clock_skew": {"vehicle": (True, None), "duration": (False, None), "offset": (True, None)},
}
_DEFAULT_MAGNITUDE = {"jump": 1000.0, "future_stamp": 10.0, "past_stamp": 10.0}
_DROP_SALT = 303
_EPS = 1e-9  # s; stamps are multiples of dt, compared after float arithmetic
