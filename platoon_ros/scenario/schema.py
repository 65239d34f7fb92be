"""What a scenario may hold: the input limits, the section types, every key's default (``DEFAULTS``)
and the keys of each optimal velocity, leader and disturbance."""

from __future__ import annotations

import math
from typing import Any

# Input limits (docs/reference/input-limits.md). The file size, nesting and alias bounds are
# platoon_ros.untrusted's.
MAX_VEHICLES = 1000
MAX_STEPS = 10_000_000
MAX_STATE_VALUES = 25_000_000  # vehicles.count * (steps + 1): each state array is at most 200 MB
MAX_ACCELERATION = 100.0  # m/s^2, about 10 g: no vehicle brakes or accelerates harder
MAX_EVENTS = 10_000  # entries of disturbances, and of faults


ROAD_TYPES = ("ring", "open", "sumo")
OV_TYPES = ("cosine", "triangular", "tanh")
LEADER_TYPES = ("ring_follow", "sinusoid")
TIME_MODES = ("lockstep", "realtime")

_LINK = {"delay": 0.0, "jitter": 0.0, "loss": 0.0}

# Defaults for every key; None means "derived" (filled in by _derive).
DEFAULTS: dict[str, Any] = {
    "name": None,
    "description": "",
    # net..lane: type sumo (lane: an alias of lanes)
    "road": {"type": "ring", "length": None, "net": None, "route": None, "lanes": None, "lane": None},
    "vehicles": {"count": 12, "length": 5.0, "overrides": [], "mix": None},  # platoon_ros.mixed
    "model": None,  # {type: a registered controller, its parameters}; default povm
    "optimal_velocity": None,
    "leader": None,
    "initial": {"headway": None, "perturbation": {"position": [0.0, 0.0], "velocity": [0.0, 0.0], "seed": 1}},
    "simulation": {"dt": 0.1, "duration": 60.0, "time_mode": "lockstep"},
    "network": {"leader": dict(_LINK), "predecessor": dict(_LINK), "seed": None},
    # each vehicle's actuator (model.kernel.Dynamics): the command clipped to [-decel_max, accel_max],
    # then a first-order lag tau (s); the defaults are today's point masses, bit for bit
    # what advances the state (platoon_ros.sumo: docs/guide/sumo.md)
    "world": {"engine": "internal", "seed": None, "traffic_flow": 0.0, "cut_in_policy": "fallback", "gui": False},
    "dynamics": {"tau": 0.0, "accel_max": math.inf, "decel_max": math.inf},
    "disturbances": [],
    "faults": [],
    # how vehicles and the world answer faults (platoon_ros.model.faults.SAFETY_DEFAULTS)
    "safety": {
        "stale_after": 1.0,
        "max_speed": 60.0,
        "future_tolerance": 0.0,
        "timeout_policy": "hold",
        "brake_deceleration": 3.0,
    },
}

_OV_KEYS = {
    "cosine": {"type": "cosine", "h_min": 7.0, "h_max": 37.0, "v_max": 20.0},
    "triangular": {"type": "triangular", "v_max": 30.0, "rho_c": 5.0 / 37.0, "rho_max": 5.0 / 7.0},
    "tanh": {"type": "tanh", "v_max": 20.0, "h_c": 22.0, "width": 8.0},
}
_LEADER_KEYS = {
    "ring_follow": {"type": "ring_follow"},
    "sinusoid": {"type": "sinusoid", "v0": 15.0, "amplitude": 5.0, "period": 10.0},
}
_DISTURBANCE_KEYS = {"time", "vehicle", "set_velocity", "acceleration", "duration"}

DEFAULT_CONTROLLER = "povm"
