"""The in-process reference engine: the paper's qualitative results and the channel model."""

import numpy as np
import pytest
from conftest import PAPER

from platoon_ros.engine import simulate
from platoon_ros.model.channel import ChannelPlan, LinkImpairment
from platoon_ros.model.platoon import headways
from platoon_ros.scenario import load_scenario


def deviation(s, window=50):
    r = simulate(s)
    h = headways(r.position[:, 0], s.road.length)
    return h[:window].std(), h[-window:].std(), r


def test_ring_ovm_grows_povm_shrinks_at_a_0_8():
    """Theorems 3.1 and 3.2: a = 0.8 < 2V'(22) = 2.09, so OVM is unstable; P-OVM is always stable."""
    first, last, _ = deviation(load_scenario(PAPER / "sim1_1_ovm_a0p8.yaml"))
    assert last > 3 * first
    first, last, _ = deviation(load_scenario(PAPER / "sim1_1_povm_a0p8.yaml"))
    assert last < 0.01 * first


def test_ring_ovm_at_a_0_4_reports_collisions_instead_of_hiding_them():
    _, _, r = deviation(load_scenario(PAPER / "sim1_1_ovm_a0p4.yaml"))
    h = headways(r.position[:, 0], 264.0)
    assert h.min() < 0  # the paper's negative headways
    assert r.collisions and all(c[3] < 5.0 for c in r.collisions)


def test_initial_state_is_paper_formula():
    s = load_scenario(PAPER / "sim1_1_ovm_a0p8.yaml", ["simulation.duration=0.1"])
    r = simulate(s)
    x0, v0 = r.position[0, 0], r.velocity[0, 0]
    rng = np.random.default_rng(1)
    rp = rng.uniform(0, 5, 12)
    rv = rng.uniform(0, 5, 12)
    assert np.array_equal(x0, 22.0 * np.arange(1, 13) + rp)
    assert np.allclose(v0, 10.0 + rv, atol=1e-12)


def test_ring_is_translation_invariant_and_unwrapped():
    s = load_scenario(PAPER / "sim1_1_povm_a2p4.yaml")
    r = simulate(s)
    # positions keep growing and the mean speed settles at V(h) = 10 m/s
    assert r.position[-1, 0].min() > 264.0
    assert np.allclose(r.velocity[-1, 0], 10.0, atol=1e-2)


def test_open_road_leader_velocity_is_exactly_the_sinusoid():
    s = load_scenario(PAPER / "open_povm_a1p2_p10.yaml")
    r = simulate(s)
    j = np.arange(r.time.size)
    expected = 15.0 + 5.0 * np.sin(2 * np.pi * j * 0.1 / 10.0)
    assert np.array_equal(r.velocity[:, 0, -1], expected)
    # Heun for the leader's position
    x = r.position[:, 0, -1]
    assert np.allclose(np.diff(x), 0.5 * (expected[:-1] + expected[1:]) * 0.1, atol=1e-12)


def test_sweep_equals_single_runs():
    s = load_scenario(PAPER / "sim1_2_tovm_a0p5_b0p1.yaml")
    a = np.array([0.5, 1.0, 0.1])
    b = np.array([0.1, 0.2, 0.5])
    sweep = simulate(s, a=a, b=b)
    for r in range(3):
        single = simulate(load_scenario(PAPER / "sim1_2_tovm_a0p5_b0p1.yaml", [f"model.a={a[r]}", f"model.b={b[r]}"]))
        assert np.allclose(sweep.position[:, r], single.position[:, 0], atol=1e-12)


def test_channel_plan_constant_delay_and_prestart_extrapolation():
    plan = ChannelPlan(3, 20, 0.1, LinkImpairment(delay=0.3), LinkImpairment(), seed=1)
    assert list(plan.source[2, :6]) == [-3, -2, -1, 0, 1, 2]  # leader, 3 steps late
    assert list(plan.source[0, :4]) == [0, 1, 2, 3]  # others ideal


def test_channel_plan_loss_holds_last_and_jitter_keeps_newest():
    plan = ChannelPlan(2, 2000, 0.1, LinkImpairment(delay=0.2, jitter=0.3, loss=0.3), LinkImpairment(), seed=7)
    src = plan.source[1]
    assert np.all(np.diff(src) >= 0)  # newest stamp wins: never goes back
    assert np.all(src <= np.arange(2001) - 2)  # never earlier than the constant delay allows
    assert np.all(src >= np.arange(2001) - 2 - 3 - 40)  # and not absurdly stale
    lost_fraction = plan.lost[1].mean()
    assert 0.25 < lost_fraction < 0.35
    again = ChannelPlan(2, 2000, 0.1, LinkImpairment(delay=0.2, jitter=0.3, loss=0.3), LinkImpairment(), seed=7)
    assert np.array_equal(src, again.source[1])


def test_engine_with_leader_delay_differs_and_delivers_old_positions():
    base = load_scenario(PAPER / "sim1_1_povm_a0p8.yaml")
    delayed = load_scenario(PAPER / "sim1_1_povm_a0p8.yaml", ["network.leader.delay=0.5"])
    r0, r1 = simulate(base), simulate(delayed)
    assert not np.allclose(r0.position, r1.position)
    # at step 0 a follower sees the leader 5 steps back along its initial velocity
    from platoon_ros.model.platoon import channel_plan

    plan = channel_plan(delayed)
    seen = plan.delivered_positions(0, r1.position, r1.velocity)
    assert seen[0, -1] == pytest.approx(r1.position[0, 0, -1] - 5 * 0.1 * r1.velocity[0, 0, -1])


def test_disturbance_sets_velocity_at_its_step():
    s = load_scenario(
        PAPER / "sim1_1_povm_a0p8.yaml",
        [
            "disturbances=[{time: 10.0, vehicle: 6, set_velocity: 5.0}, "
            "{time: 20.0, vehicle: 12, acceleration: -3.0, duration: 2.0}]"
        ],
    )
    r = simulate(s)
    assert r.velocity[100, 0, 5] == 5.0
    assert np.all(r.acceleration[200:220, 0, 11] == -3.0)
    assert r.acceleration[220, 0, 11] != -3.0


def test_run_scenario_is_the_one_way_to_run(tmp_path):
    """runs.run_scenario in process: the engine's arrays, and the bag it writes holds the same bits."""
    from platoon_ros import bag
    from platoon_ros.errors import InputError
    from platoon_ros.runs import run_scenario

    s = load_scenario(PAPER / "sim1_1_povm_a0p8.yaml", ["simulation.duration=5"])
    outcome = run_scenario(s, tmp_path / "b")
    assert outcome.ok and outcome.backend == "inprocess" and outcome.bag == tmp_path / "b"
    assert outcome.result.position.tobytes() == simulate(s).position.tobytes()
    assert bag.read_run(tmp_path / "b").position.tobytes() == outcome.result.position[:, 0].tobytes()
    with pytest.raises(InputError, match="backend ros: a bag directory"):
        run_scenario(s, None, "ros")
    with pytest.raises(InputError, match="backend .warp.: must be one of inprocess, ros"):
        run_scenario(s, None, "warp")
