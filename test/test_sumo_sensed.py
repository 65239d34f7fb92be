"""What a vehicle node does with the copies of its ``vehicle_<i>/sensed`` (ros/vehicle_sensed.py).

The topic is bound to the world's publisher like every input (test_adversarial covers foreign
writers); these are the world's copies that still cannot be used: each is refused with its reason
and changes nothing the vehicle holds.
"""

from __future__ import annotations

import math

import pytest
from conftest import CONFIG

from platoon_ros import codec
from platoon_ros.model.platoon import Platoon
from platoon_ros.ros.vehicle_sensed import KEEP, SensedInput, senses
from platoon_ros.scenario import load_scenario

HIGHWAY = CONFIG / "sumo_highway.yaml"


def _state(vid=3, x=100.0, v=12.0, a=-0.5, step=4, frame="traffic_lane1.7"):
    return codec.encode_vehicle_state(step * 100_000_000, vid, x, v, a, a, step, frame_id=frame)


@pytest.mark.parametrize(
    "data, reason",
    [
        (b"\x00\x01\x00\x00garbage", "malformed"),
        (_state(vid=2), "wrong_vehicle"),
        (_state(step=10**9), "beyond_run"),
        (_state(step=1), "out_of_order"),
        (_state(x=math.nan), "not_finite"),
        (_state(v=math.inf), "not_finite"),
        (_state(a=-math.inf), "not_finite"),
    ],
)
def test_an_unusable_sensed_copy_is_refused_and_changes_nothing(data, reason):
    held = SensedInput(None, 3, 600, "fallback")
    assert held.offer(_state(step=3), next_step=3) is None
    before = dict(held.slots)
    assert held.offer(data, next_step=3) == reason
    assert held.slots == before


def test_a_sensed_slot_holds_the_vehicle_ahead_or_nothing():
    held = SensedInput(None, 3, 600, "fallback")
    assert not held.ready(5)
    assert held.offer(_state(step=5, x=140.25, v=11.5, a=-0.75), next_step=5) is None
    got = held.slots[5]
    assert (got.position, got.velocity, got.acceleration) == (140.25, 11.5, -0.75)
    # an empty frame_id: the platoon predecessor is ahead (the values, even NaN, are unused)
    assert held.offer(_state(step=6, x=math.nan, frame=""), next_step=5) is None
    assert held.ready(6) and held.slots[6] is None
    for step in range(7, 20):  # bounded: at most KEEP slots
        held.offer(_state(step=step), next_step=5)
    assert len(held.slots) == KEEP and max(held.slots) == 19


def test_who_has_a_sensor():
    s = load_scenario(HIGHWAY)
    p = Platoon.from_scenario(s)
    assert [senses(s, p, i) for i in range(1, p.count + 1)] == [True] * (p.count - 1) + [False]
    quiet = load_scenario(HIGHWAY, ["world.traffic_flow=0"])
    assert not any(senses(quiet, p, i) for i in range(1, p.count + 1))
    assert not senses(load_scenario(CONFIG / "ring_povm.yaml"), p, 1)
