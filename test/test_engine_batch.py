"""``engine.simulate_batch``: every run of a mixed batch has the bits of the same run done alone."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import CONFIG, PAPER

from platoon_ros import engine
from platoon_ros.model.batch import Batch
from platoon_ros.model.errors import ScenarioError
from platoon_ros.model.spec import Scenario
from platoon_ros.scenario import load_scenario

TOVM = PAPER / "sim1_2_tovm_a0p5_b0p1.yaml"  # ring, N = 12, L = 264
SHORT = "simulation.duration=20"


def ring(*sets: str, base=TOVM):
    return load_scenario(base, [SHORT, *sets])


def assert_batch_is_solo(scenarios) -> engine.BatchResult:
    """Each run of the batch equals ``simulate`` of its scenario alone, bit for bit (and collisions)."""
    got = engine.simulate_batch(scenarios)
    assert len(got) == len(scenarios)
    for r, s in enumerate(scenarios):
        alone, mine = engine.simulate(s), got.run(r)
        for name in ("time", "position", "velocity", "acceleration"):
            want, have = getattr(alone, name), getattr(mine, name)
            assert have.shape == want.shape, (r, name)
            # the raw bits: NaN equals NaN, -0.0 differs from 0.0
            assert np.array_equal(have.view(np.uint64), want.view(np.uint64)), (r, name)
        assert mine.collisions == alone.collisions, r
        assert mine.scenario is s
    return got


MIXED_RING = [
    (),
    ("model.a=0.9", "model.b=0.3"),
    ("road.length=290", "initial.headway=24.166666666666668", "model.a=0.3", "model.b=0.05"),
    ("network.leader.delay=0.2",),
    ("network.leader.delay=0.5", "network.predecessor.delay=0.2"),
    ("network.predecessor.loss=0.1", "network.seed=1"),
    ("network.predecessor.loss=0.1", "network.seed=2", "network.leader.jitter=0.3"),
    ("dynamics={tau: 0.5, accel_max: 2.0, decel_max: 4.0}",),
    ("optimal_velocity.v_max=24", "initial.perturbation.seed=7"),
    (
        "disturbances=[{time: 3.0, vehicle: 12, acceleration: -3.0, duration: 2.0}, {time: 5, vehicle: 4, set_velocity: 2}]",
    ),
    ("faults=[{kind: kill_vehicle, time: 4.0, vehicle: 6}]", "safety.timeout_policy=brake"),
    ("faults=[{kind: kill_vehicle, time: 2.0, vehicle: 3}]", "safety.timeout_policy=hold"),
    ("faults=[{kind: outage, time: 2.0, vehicle: 12, duration: 3.0}]",),
]


def test_a_mixed_ring_batch_equals_each_run_alone():
    scenarios = [ring(*sets) for sets in MIXED_RING]
    got = assert_batch_is_solo(scenarios)
    # the batch did mix: runs that differ in one fact differ in their histories
    assert not np.array_equal(got.run(0).position, got.run(3).position)
    assert not np.array_equal(got.run(5).position, got.run(6).position)


def test_the_same_runs_in_another_order_and_with_duplicates():
    scenarios = [ring(*MIXED_RING[i]) for i in (6, 0, 6, 10, 2)]
    got = assert_batch_is_solo(scenarios)
    assert np.array_equal(got.run(0).position, got.run(2).position)


def test_the_leader_goes_stale_in_some_runs_only():
    """P-OVM followers fall back to OVM while the leader's broadcast is stale: per run."""
    base = CONFIG / "ring_povm.yaml"
    scenarios = [
        ring(base=base),
        ring("network.leader.loss=0.6", "safety.stale_after=0.1", base=base),
        ring("faults=[{kind: outage, time: 3.0, vehicle: 12, duration: 4.0}]", base=base),
        ring("model.a=1.4", "faults=[{kind: outage, time: 6.0, vehicle: 12, duration: 2.0}]", base=base),
    ]
    degraded = [engine.StepKernel(s).faults.degraded.any() for s in scenarios]
    assert degraded == [False, True, True, True]
    assert_batch_is_solo(scenarios)


def test_runs_with_different_fault_plans_degrade_different_vehicles():
    """Per-vehicle fallback (CACC to ACC on a stale predecessor) as a (runs, N) mask: each run's
    followers switch where its own outage is, and the batch equals each run alone."""
    base = CONFIG / "ring_ovm.yaml"
    ploeg = ["vehicles.count=5", "road.length=100", "initial.headway=20", "model={type: cacc_ploeg, h: 0.6, kp: 0.3}"]
    over = "vehicles.overrides=[{ids: [2, 3], model: {type: cacc_ploeg, kp: %s}}]"
    outage = "faults=[{kind: outage, time: %s, duration: 2.0, vehicle: %d}]"
    for scenarios in (
        [
            ring(*ploeg, base=base),
            ring(*ploeg, outage % (1.0, 3), base=base),
            ring(*ploeg, outage % (4.0, 2), base=base),
        ],
        [ring(over % "0.2", base=base), ring(over % "0.4", outage % (2.0, 3), base=base)],
        [ring(over % "0.2", outage % (1.0, 1), base=base), ring(over % "0.2", outage % (2.0, 4), base=base)],
    ):
        kernel = engine.StepKernel(Batch(scenarios))
        masks = [engine.StepKernel(x).degradation.mask for x in scenarios]
        assert any(m is not None for m in masks) and kernel._degraded is not None
        for r, m in enumerate(masks):  # the batch's mask per run is each run's own
            assert np.array_equal(kernel._degraded[:, r], np.zeros_like(masks[1]) if m is None else m)
        assert_batch_is_solo(scenarios)


def test_open_road_leaders_with_their_own_profiles():
    base = CONFIG / "open_tovm_delay.yaml"
    scenarios = [
        ring(base=base),
        ring("leader.amplitude=3.0", "leader.period=20", base=base),
        ring("leader.v0=12", "model.b=0.4", base=base),
        ring("disturbances=[{time: 4.0, vehicle: 10, acceleration: -2.0, duration: 1.5}]", base=base),
    ]
    assert_batch_is_solo(scenarios)


def test_overrides_with_their_own_parameters_per_run():
    """Vehicles on IDM and P-OVM among OVM: their parameters differ per run (IDM's exponent 2 and 4:
    numpy computes x ** 2.0 for a scalar exponent as a square)."""
    ovm = CONFIG / "ring_ovm.yaml"
    perturbed = "initial.perturbation={position: [0, 3], velocity: [0, 2], seed: 4}"

    def mixed(idm: str, povm: str, *more: str):
        over = f"vehicles.overrides=[{{ids: [2, 5], model: {{type: povm, a: {povm}}}}}, {{ids: [12], model: {{type: idm, {idm}}}}}]"
        return ring(perturbed, over, *more, base=ovm)

    scenarios = [
        mixed("delta: 4", "1.2"),
        mixed("delta: 2", "1.2"),
        mixed("delta: 2, v0: 25", "0.6", "model.a=1.0"),
        mixed("delta: 4", "1.2", "network.leader.delay=0.3"),
    ]
    assert_batch_is_solo(scenarios)


def test_a_law_with_memory_and_a_fallback_with_it():
    base = CONFIG / "ring_ovm.yaml"
    over = "vehicles.overrides=[{ids: [3, 4, 5], model: {type: cacc_ploeg, kp: %s}}]"
    scenarios = [
        ring(over % "0.2", "dynamics={tau: 0.3}", base=base),
        ring(over % "0.4", "dynamics={tau: 0.3}", base=base),
        ring(over % "0.2", "network.predecessor.loss=0.2", base=base),
    ]
    assert_batch_is_solo(scenarios)


def test_typed_scenarios_and_mappings_are_the_same_runs():
    typed = ring("network.leader.delay=0.2")  # load_scenario gives the typed tree
    s = typed.to_dict()  # its resolved mapping, as a bag stores it
    assert Scenario.from_dict(s) == typed
    a, b = engine.simulate(s), engine.simulate(typed)
    assert np.array_equal(a.position, b.position) and np.array_equal(a.acceleration, b.acceleration)
    got = engine.simulate_batch([typed, s])
    assert np.array_equal(got.run(0).position, got.run(1).position)


def test_batch_key_separates_shapes():
    s = ring()
    same = [s, ring("model.a=1.1"), ring("network.leader.delay=0.5", "road.length=300", "initial.headway=25")]
    other = [ring("vehicles.count=11", "initial.headway=24"), ring("simulation.duration=30")]
    other.append(load_scenario(CONFIG / "ring_ovm.yaml", [SHORT]))  # another controller
    assert len({engine.batch_key(x) for x in same}) == 1
    assert len({engine.batch_key(x) for x in [s, *other]}) == 4
    assert engine.group([s, other[0], same[1], other[1], same[2]]) == [[0, 2, 4], [1], [3]]
    with pytest.raises(ScenarioError, match="share"):
        Batch([s, other[0]])
    mixed = [s, other[0], same[1]]  # two shapes: two batches, each run as alone
    got = engine.simulate_batch(mixed)
    assert len(got) == 3
    for r, x in enumerate(mixed):
        alone = engine.simulate(x)
        assert got.run(r).scenario is x
        assert np.array_equal(got.run(r).position, alone.position)
        assert np.array_equal(got.run(r).acceleration, alone.acceleration)
    with pytest.raises(ScenarioError, match="no scenarios"):
        engine.simulate_batch([])


def test_runs_are_views_of_the_batch_histories():
    got = engine.simulate_batch([ring(), ring("model.a=0.9")])
    one = got.run(1)
    assert one.position.base is not None and np.shares_memory(one.position, got.position)
    assert one.position.shape == (201, 1, 12)
    with pytest.raises(IndexError):
        got.run(2)


def test_cosine_V_in_place_is_V_on_small_and_large_blocks():
    """The in-place V clips by np.clip on a large block and by maximum + minimum on a small one (a
    batch's row count decides which): both give V's own bits, NaN, inf and -0.0 included."""
    from platoon_ros.model.optimal_velocity import _CLIP_FROM, CosineOV

    V = CosineOV(7.0, 37.0, 20.0)
    h = np.random.default_rng(5).uniform(-10.0, 50.0, (1000, 12))
    h[::7, 3], h[::5, 2], h[1], h[2] = 7.0, np.nan, -0.0, np.inf
    assert h.size >= _CLIP_FROM > h[0:1].size
    want = V(h.copy()).view(np.uint64)
    assert np.array_equal(V.inplace(h.copy()).view(np.uint64), want)
    rows = np.concatenate([V.inplace(row.copy()[None]) for row in h])
    assert np.array_equal(rows.view(np.uint64), want)


def test_a_large_batch_equals_its_runs_alone():
    """400 runs x 12 vehicles: V clips by np.clip over the batch, by maximum + minimum alone."""
    base = ring().to_dict()
    scenarios = [{**base, "model": {**base["model"], "a": 0.3 + 0.005 * i}} for i in range(400)]
    got = engine.simulate_batch(scenarios)
    assert got.position.shape[1] * got.position.shape[2] >= 4096
    for r in (0, 201, 399):
        alone = engine.simulate(scenarios[r])
        for name in ("position", "velocity", "acceleration"):
            assert np.array_equal(getattr(got.run(r), name).view(np.uint64), getattr(alone, name).view(np.uint64))
    assert not np.array_equal(got.run(0).position, got.run(1).position)
