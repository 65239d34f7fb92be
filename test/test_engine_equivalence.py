"""The optimised engine computes exactly what the paper's laws say, bit for bit.

``reference_simulate`` is the plain per-step loop over the paper's laws (``paper_laws``) (the engine as it
was before it was optimised, allocation and all). ``engine.simulate`` must give the same
bits for every paper scenario, channel impairment, disturbance, model, V and sweep, because
the ROS runtime's equality with the engine depends on its exact semantics.
"""

import numpy as np
import paper_laws as control
import pytest
from conftest import PAPER

from platoon_ros.engine import find_collisions, simulate
from platoon_ros.model import world
from platoon_ros.model.optimal_velocity import CosineOV
from platoon_ros.model.platoon import Platoon, channel_plan, disturbance_plan, headways, initial_state
from platoon_ros.scenario import load_scenario


def reference_simulate(s, a=None, b=None):
    p = Platoon.from_scenario(s)
    a_arr = np.atleast_1d(np.asarray(p.a if a is None else a, dtype=float))
    b_arr = np.atleast_1d(np.asarray(p.b if b is None else b, dtype=float))
    a_arr, b_arr = np.broadcast_arrays(a_arr, b_arr)
    runs, n, steps, dt = a_arr.size, p.count, p.steps, p.dt
    a_col, b_col = a_arr[:, None].copy(), b_arr[:, None].copy()
    pos, vel, acc = (np.empty((steps + 1, runs, n)) for _ in range(3))
    pos[0], vel[0] = initial_state(s)
    plan, dist, profile = channel_plan(s), disturbance_plan(s), world.leader_profile(p)
    to_leader = (n - np.arange(1, n)).astype(float)
    L = p.ring_length
    for j in range(steps + 1):
        world.override_velocity(dist, j, vel[j])
        x, v = pos[j], vel[j]
        seen = x if plan.ideal else plan.delivered_positions(j, pos, vel)
        fx, fv, pred, lead = x[:, :-1], v[:, :-1], seen[:, 1:], seen[:, -1:]
        second = None
        if p.model == "fovm":
            second = np.empty_like(fx)
            second[:, :-1] = seen[:, 2:]
            second[:, -1] = seen[:, 0] + L if p.ring else 2.0 * pred[:, -1] - fx[:, -1]
        acc[j][:, :-1] = control.follower_acceleration(
            p.model, p.V, a_col, b_col, fx, fv, pred, lead, second, to_leader
        )
        if p.ring:
            second_l = seen[:, 1] + L if p.model == "fovm" else None
            acc[j][:, -1] = control.ring_leader_acceleration(
                p.model, p.V, a_arr, b_arr, x[:, -1], v[:, -1], seen[:, 0] + L, second_l
            )
        else:
            acc[j][:, -1] = (profile[j + 1] - v[:, -1]) / dt
        world.apply_overrides(dist, j, acc[j])
        if j < steps:
            pos[j + 1], vel[j + 1] = world.advance(p, dist, j, x, v, acc[j], profile)
    return pos, vel, acc


def reference_collisions(position, p):
    h = headways(position, p.ring_length)
    below = h < p.vehicle_length
    starts = below.copy()
    starts[1:] &= ~below[:-1]
    return sorted((int(r), int(j), int(k) + 1, float(h[j, r, k])) for j, r, k in zip(*np.nonzero(starts)))


def bits(arr):
    return np.ascontiguousarray(arr).view(np.int64)


VARIANTS = [
    [],
    ["network.leader.delay=0.5"],
    ["network.predecessor.jitter=0.3", "network.leader.loss=0.2", "network.predecessor.delay=0.2"],
    [
        "disturbances=[{time: 3.0, vehicle: 6, set_velocity: 5.0}, "
        "{time: 5.0, vehicle: 12, acceleration: -3.0, duration: 2.0}]"
    ],
    ["vehicles.count=2", "road.length=44"],
    ["vehicles.count=3", "road.length=66"],
    ["optimal_velocity={type: tanh, v_max: 20, h_c: 22, width: 5}"],
]


@pytest.mark.parametrize("variant", VARIANTS, ids=lambda v: ",".join(v) or "paper")
def test_engine_is_bit_identical_to_the_plain_control_law_loop(variant):
    checked = 0
    for path in sorted(PAPER.glob("*.yaml")):
        try:
            s = load_scenario(path, ["simulation.duration=12.0", *variant])
        except Exception:
            continue  # e.g. a ring length on the open road
        sweeps = [(None, None), (np.linspace(0.1, 2.4, 5), np.linspace(0.0, 0.6, 5))]
        for a, b in sweeps:
            got = simulate(s, a=a, b=b)
            ref = reference_simulate(s, a=a, b=b)
            for name, want in zip(("position", "velocity", "acceleration"), ref):
                assert np.array_equal(bits(getattr(got, name)), bits(want)), (path.name, variant, name, a)
            checked += 1
    assert checked >= 32  # ring-only variants still cover the 16 ring scenarios, twice


def test_sweep_collisions_match_a_whole_history_scan_across_block_boundaries():
    s = load_scenario(PAPER / "sim1_1_ovm_a0p4.yaml")
    r = simulate(s, a=np.linspace(0.2, 2.4, 40))
    p = Platoon.from_scenario(s)
    want = reference_collisions(r.position, p)
    assert len(want) > 50  # OVM at small a collides, repeatedly
    assert r.collisions == want
    for block in (1, 7 * 40 * 12, 1 << 30):  # one step, uneven blocks, everything at once
        assert find_collisions(r.position, p, block_elements=block) == want


def test_open_road_collisions_ignore_the_leaders_missing_headway():
    s = load_scenario(PAPER / "open_ovm_a1p2_p5.yaml", ["model.a=0.3"])
    r = simulate(s)
    assert r.collisions == reference_collisions(r.position, Platoon.from_scenario(s))
    assert all(k < s.vehicles.count for _, _, k, _ in r.collisions)


def test_in_place_cosine_V_is_the_cosine_V():
    V = CosineOV(7.0, 37.0, 20.0)
    h = np.concatenate([np.linspace(-50.0, 90.0, 10001), [7.0, 37.0, 22.0, -0.0, 0.0, np.inf, -np.inf, np.nan]])
    out = h.copy()
    with np.errstate(invalid="ignore"):
        V.inplace(out)
        want = V(h)
    assert np.array_equal(bits(out), bits(want))
