"""The engine runs whose bits are pinned (``engine_bits.json``): every paper scenario, and the
channel, fault, disturbance and sweep cases around them. Changing a case changes the guard:
add cases, never edit one."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

CONFIG = Path(__file__).resolve().parents[2] / "config"
RING = "ring_povm.yaml"
OPEN = "open_tovm_delay.yaml"

_DIST = (
    "disturbances=[{time: 5.0, vehicle: 6, set_velocity: 4.0}, "
    "{time: 12.0, vehicle: 12, acceleration: -2.5, duration: 3.0}, {time: 30.0, vehicle: 3, set_velocity: 12.0}]"
)

# name -> (scenario file under config/, overrides, sweep: (a values, b values) or None)
CASES: dict[str, tuple[str, list[str], tuple[list[float], list[float]] | None]] = {}
for path in sorted((CONFIG / "paper").glob("*.yaml")):
    CASES[f"paper/{path.stem}"] = (f"paper/{path.name}", [], None)
CASES.update(
    {
        "channel/leader_delay_jitter_loss": (RING, ["network.leader={delay: 0.5, jitter: 0.3, loss: 0.2}"], None),
        "channel/predecessor_delay_jitter_loss": (
            "ring_ovm.yaml",
            ["network.predecessor={delay: 0.3, jitter: 0.25, loss: 0.1}", "network.seed=7"],
            None,
        ),
        "channel/tovm_both_links": (
            RING,
            [
                "model.type=tovm",
                "model.b=0.4",
                "network.leader={delay: 1.0, loss: 0.3}",
                "network.predecessor={jitter: 0.4}",
            ],
            None,
        ),
        "channel/open_road_delay": (OPEN, ["network.leader={delay: 0.5, jitter: 0.2, loss: 0.1}"], None),
        "disturbances/ring_timeline": (RING, [_DIST], None),
        "disturbances/fovm_timeline": (RING, ["model.type=fovm", "model.b=0.4", _DIST], None),
        "faults/outage_leader": (RING, ["faults=[{kind: outage, time: 10.0, duration: 3.0}]"], None),
        "faults/drop_duplicate_reorder": (
            RING,
            [
                "faults=[{kind: drop, time: 5.0, vehicle: 12, duration: 4.0, probability: 0.5}, "
                "{kind: duplicate, time: 12.0, vehicle: 7, duration: 2.0}, {kind: reorder, time: 20.0, vehicle: 12, duration: 2.0}]",
                "model.type=tovm",
                "model.b=0.3",
            ],
            None,
        ),
        "faults/corrupt_and_skew": (
            RING,
            [
                "faults=[{kind: corrupt, time: 6.0, vehicle: 12, duration: 1.0, value: nan}, "
                "{kind: corrupt, time: 15.0, vehicle: 12, value: jump}, "
                "{kind: corrupt, time: 25.0, vehicle: 12, value: future_stamp}, "
                "{kind: clock_skew, time: 35.0, vehicle: 12, duration: 2.0, offset: -2.0}]"
            ],
            None,
        ),
        "faults/kill_hold": (RING, ["faults=[{kind: kill_vehicle, time: 8.0, vehicle: 5}]"], None),
        "faults/kill_brake": (
            RING,
            ["faults=[{kind: kill_vehicle, time: 8.0, vehicle: 12}]", "safety.timeout_policy=brake"],
            None,
        ),
        "sweep/povm_a": (RING, [], ([0.2, 0.4, 0.8, 1.6, 2.4], [0.0] * 5)),
        "sweep/tovm_ab_delayed": (
            RING,
            ["model.type=tovm", "network.leader.delay=0.5"],
            ([0.5, 0.1, 1.0, 0.6, 0.8], [0.1, 0.5, 0.2, 0.6, 0.4]),
        ),
        "sweep/fovm_open": (OPEN, ["model.type=fovm"], ([1.2, 2.4], [0.4, 0.2])),
    }
)


def digest(position: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray) -> str:
    """sha256 over the little-endian float64 bytes of every recorded state, in order."""
    h = hashlib.sha256()
    for arr in (position, velocity, acceleration):
        h.update(np.ascontiguousarray(arr, dtype="<f8").tobytes())
    return h.hexdigest()


def run_case(name: str) -> str:
    """The digest of one case on the engine of whatever ``platoon_ros`` is importable."""
    from platoon_ros import engine
    from platoon_ros.scenario import load_scenario

    file, overrides, sweep = CASES[name]
    s = load_scenario(CONFIG / file, overrides)
    r = engine.simulate(s) if sweep is None else engine.simulate(s, a=sweep[0], b=sweep[1])
    return digest(r.position, r.velocity, r.acceleration)


def machine() -> str:
    """What the bits depend on besides the code: numpy's version and its SIMD dispatch."""
    from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__

    enabled = [f for f in __cpu_dispatch__ if __cpu_features__.get(f)]
    return f"numpy {np.__version__}; simd {' '.join(enabled)}"
