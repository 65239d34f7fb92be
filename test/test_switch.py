"""A vehicle switches its controller at a time (``vehicles.overrides`` with ``from_time``).

The engine's run is compared, bit for bit, with two references built here: (a) the kernel driven by
hand with the base scenario's Fleet up to the switch step and the switched configuration's Fleet
(resolved from its own scenario, from time 0) from there on; (b) one vehicle at a time on floats
(``model.vehicle.command``, what a vehicle node evaluates), every new law's memory cleared at its
switch step, integrated here with the engine's rule (v' = v + a dt, x' = x + (v + v') dt / 2).
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import CONFIG, platoon_cli

from platoon_ros import bag, engine
from platoon_ros.model import schedule, vehicle
from platoon_ros.model.fleet import Fleet
from platoon_ros.model.kernel import StepKernel
from platoon_ros.model.platoon import Platoon
from platoon_ros.scenario import ScenarioError, load_scenario, resolve

RING = CONFIG / "ring_ovm.yaml"
N = 6
BASE = [f"vehicles.count={N}", "road.length=132", "initial.headway=22", "simulation.duration=12"]
PERTURBED = ["initial.perturbation={position: [-1.0, 1.0], velocity: [-0.5, 0.5], seed: 3}"]

# (base model, the switched vehicles' model, ids, from_time): laws of different inputs
CASES = {
    "ovm_to_povm": ("{type: ovm, a: 1.0}", "{type: povm, a: 1.0}", [2, 3], 5.0),
    "idm_to_follower_stopper": ("{type: idm, T: 1.0}", "{type: follower_stopper, v_des: 5.0}", [1], 4.05),
    "acc_to_cacc_ploeg": ("{type: acc, h: 0.9}", "{type: cacc_ploeg, h: 0.6, kp: 0.3}", [2, 4], 6.0),
    # the ring leader: T-OVM's closure (OVM with a + b) to IDM's (itself, following vehicle 1)
    "ring_leader_tovm_to_idm": ("{type: tovm, a: 0.6, b: 0.6}", "{type: idm, T: 1.0}", [1, N], 3.0),
}


def scenarios(case: str) -> tuple:
    """(the scenario with the switch, the base scenario, the switched configuration from time 0, step)."""
    base, new, ids, t = CASES[case]
    common = [*BASE, *PERTURBED, f"model={base}"]
    switched = load_scenario(RING, [*common, f"vehicles.overrides=[{{ids: {ids}, model: {new}, from_time: {t}}}]"])
    plain = load_scenario(RING, common)
    after = load_scenario(RING, [*common, f"vehicles.overrides=[{{ids: {ids}, model: {new}}}]"])
    return switched, plain, after, int(np.ceil(t / 0.1 - 1e-9))


def bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a).view(np.uint64)


def hand_built_two_fleets(switched, plain, after, k: int) -> StepKernel:
    """The base law's Fleet for steps 0..k-1, then the new configuration's Fleet (fresh) from k."""
    kernel = StepKernel(switched)
    fleets = [Fleet(Platoon.from_scenario(sc), dict(sc.model.params), 1) for sc in (plain, after)]
    fields = fleets[0].fields | fleets[1].fields
    for j in range(kernel.steps + 1):
        fleet = fleets[0] if j < k else fleets[1]
        fleet.commands(
            kernel.position[j],
            kernel.velocity[j],
            kernel.delivered(j, fields),
            kernel.degraded(j),
            None,
            kernel.command[j],
            kernel.acceleration[j - 1] if j else 0.0,
            kernel.command[j - 1] if j else 0.0,
        )
        kernel.finish(j)
    return kernel


class _Held:
    def __init__(self, x, v, a, u):
        self.position, self.velocity, self.acceleration, self.command = x, v, a, u


def one_vehicle_at_a_time(s, clears: dict[int, list[int]]):
    """Ideal channel, point masses: each vehicle's command on floats, as a vehicle node computes it;
    ``clears``: step -> the vehicles whose memory starts afresh there."""
    p = Platoon.from_scenario(s)
    steps, dt = s.steps, s.simulation.dt
    x, v, a = np.empty((steps + 1, N)), np.empty((steps + 1, N)), np.zeros((steps + 1, N))
    start = engine.simulate(s)  # (the initial state only)
    x[0], v[0] = start.position[0, 0], start.velocity[0, 0]
    memory: dict[int, dict] = {i: {} for i in range(1, N + 1)}
    for j in range(steps + 1):
        for i in clears.get(j, ()):
            memory[i].clear()
        held = {}
        for m in range(1, N + 1):  # ideal dynamics: the command is the applied acceleration
            prev = float(a[j - 1, m - 1]) if j else 0.0
            held[m] = _Held(float(x[j, m - 1]), float(v[j, m - 1]), prev, prev)
        for i in range(1, N + 1):
            own = held[i].acceleration
            xi, vi = float(x[j, i - 1]), float(v[j, i - 1])
            a[j, i - 1] = vehicle.command(p, i, j, xi, vi, held, None, own, own, memory[i])
        if j < steps:
            v[j + 1] = v[j] + a[j] * dt
            x[j + 1] = x[j] + 0.5 * (v[j] + v[j + 1]) * dt
    return x, v, a


@pytest.mark.parametrize("case", list(CASES))
def test_the_engine_switches_as_the_hand_built_references(case):
    switched, plain, after, k = scenarios(case)
    got = engine.simulate(switched)
    ref = hand_built_two_fleets(switched, plain, after, k)
    for name in ("position", "velocity", "acceleration"):
        assert np.array_equal(bits(getattr(got, name)), bits(getattr(ref, name))), name
    before = engine.simulate(plain)  # up to the switch the run is the base law's, bit for bit
    assert np.array_equal(bits(got.acceleration[:k]), bits(before.acceleration[:k]))
    assert not np.array_equal(got.acceleration[k:], before.acceleration[k:])  # and then it is not
    x, v, a = one_vehicle_at_a_time(switched, {k: CASES[case][2]})
    assert np.array_equal(bits(got.position[:, 0]), bits(x))
    assert np.array_equal(bits(got.velocity[:, 0]), bits(v))
    assert np.array_equal(bits(got.acceleration[:, 0]), bits(a))


def test_a_law_with_memory_keeps_it_where_it_does_not_switch():
    """Ploeg CACC traffic, vehicle 3 to ACC at 4 s and back to Ploeg at 8 s: the other vehicles' filter
    states run on through both switches; vehicle 3's Ploeg state starts at 0 again at 8 s."""
    sw = (
        "vehicles.overrides=[{ids: [3], model: {type: acc}, from_time: 4.0},"
        " {ids: [3], model: {type: cacc_ploeg, h: 0.6, kp: 0.3}, from_time: 8.0}]"
    )
    s = load_scenario(RING, [*BASE, *PERTURBED, "model={type: cacc_ploeg, h: 0.6, kp: 0.3}", sw])
    assert [w.from_step for w in s.vehicles.switches] == [40, 80]
    got = engine.simulate(s)
    x, v, a = one_vehicle_at_a_time(s, {40: [3], 80: [3]})
    assert np.array_equal(bits(got.position[:, 0]), bits(x))
    assert np.array_equal(bits(got.acceleration[:, 0]), bits(a))
    _, _, kept = one_vehicle_at_a_time(s, {})  # had its Ploeg state of step 39 come back, it would differ
    assert not np.array_equal(kept[80:], a[80:])


def test_an_override_group_keeps_its_memory_when_another_vehicle_joins_it():
    """ACC traffic with vehicle 2 on Ploeg's CACC from the start; vehicle 4 joins it (a new group of
    the Fleet's columns) at 5 s: vehicle 2's filter state runs on, vehicle 4's starts at 0."""
    ploeg = "{type: cacc_ploeg, h: 0.6, kp: 0.3}"
    sw = f"vehicles.overrides=[{{ids: [2], model: {ploeg}}}, {{ids: [4], model: {ploeg}, from_time: 5.0}}]"
    s = load_scenario(RING, [*BASE, *PERTURBED, "model={type: acc, h: 0.9}", sw])
    got = engine.simulate(s)
    x, v, a = one_vehicle_at_a_time(s, {50: [4]})
    assert np.array_equal(bits(got.position[:, 0]), bits(x))
    assert np.array_equal(bits(got.acceleration[:, 0]), bits(a))
    _, _, reset = one_vehicle_at_a_time(s, {50: [2, 4]})  # had vehicle 2's state been reset, it would differ
    assert not np.array_equal(reset[50:], a[50:])


def test_a_switch_to_the_same_law_with_other_parameters_starts_its_memory_afresh():
    sw = (
        "vehicles.overrides=[{ids: [2], model: {type: cacc_ploeg, h: 0.6, kp: 0.3}},"
        " {ids: [2], model: {type: cacc_ploeg, h: 0.6, kp: 0.5}, from_time: 5.0}]"
    )
    s = load_scenario(RING, [*BASE, *PERTURBED, "model={type: acc, h: 0.9}", sw])
    got = engine.simulate(s)
    x, v, a = one_vehicle_at_a_time(s, {50: [2]})
    assert np.array_equal(bits(got.acceleration[:, 0]), bits(a))
    _, _, kept = one_vehicle_at_a_time(s, {})
    assert not np.array_equal(kept[50:], a[50:])


def test_the_schedule_and_its_events():
    s, *_ = scenarios("idm_to_follower_stopper")
    p = Platoon.from_scenario(s)
    assert s.vehicles.switches[0].from_step == 41  # 4.05 s at dt 0.1: the first step at or after it
    assert (
        vehicle.law_of(p, 1, step=40)[0].name == "idm" and vehicle.law_of(p, 1, step=41)[0].name == "follower_stopper"
    )
    assert vehicle.law_of(p, 2, step=100)[0].name == "idm"
    assert schedule.events(p) == [
        (
            41,
            4,
            "controller_switched",
            1,
            4.1000000000000005,
            "vehicle 1 switches from idm to follower_stopper at step 41 (t = 4.1 s)",
        )
    ]
    after = schedule.after_last_switch(s)
    assert not after.vehicles.switches and [(o.ids, o.model.type) for o in after.vehicles.overrides] == [
        ((1,), "follower_stopper")
    ]
    assert resolve(s.to_dict()) == s  # the resolved mapping (a bag's) reads back to the same schedule


def test_the_engine_bag_records_the_switch(tmp_path):
    s, *_ = scenarios("ovm_to_povm")
    out = bag.write_run(engine.simulate(s), tmp_path / "b")
    got = [e for e in bag.read_run(out).events if e["kind"] == "controller_switched"]
    assert [(e["step"], e["vehicle_id"], e["category"]) for e in got] == [(50, 2, 4), (50, 3, 4)]


@pytest.mark.parametrize(
    "value, message",
    [
        (
            "[{ids: [1], model: {type: acc}, from_time: -1}]",
            "vehicles.overrides[0].from_time = -1: must be a finite number of seconds >= 0",
        ),
        (
            "[{ids: [1], model: {type: acc}, from_time: 12.5}]",
            "vehicles.overrides[0].from_time = 12.5: beyond simulation.duration = 12 s",
        ),
        (
            "[{ids: [1], model: {type: acc}, from_time: .nan}]",
            "vehicles.overrides[0].from_time = nan: must be a finite number of seconds >= 0",
        ),
        (
            "[{ids: [2], model: {type: acc}, from_time: 3, dynamics: {tau: 0.5}}]",
            "vehicles.overrides[0].dynamics: not with from_time = 3 (a vehicle's dynamics cannot change "
            "mid-run; give its dynamics in an override without from_time)",
        ),
        (
            "[{ids: [2], model: {type: acc}, from_time: 3}, {ids: [4, 2], model: {type: idm}, from_time: 2.95}]",
            "vehicles.overrides[1].ids: vehicle 2 is overridden twice from step 30 (from_time 2.95 s)",
        ),
        (
            "[{ids: [2], model: {type: acc}}, {ids: [2], model: {type: idm}, from_time: 0}]",
            "vehicles.overrides[1].ids: vehicle 2 is overridden twice",
        ),
        (
            "[{ids: [2], model: {type: acc}, from: 3}]",
            "vehicles.overrides[0].from: unknown key (known: ids, model, dynamics, from_time)",
        ),
    ],
)
def test_bad_switches_are_one_line(value, message):
    with pytest.raises(ScenarioError) as err:
        load_scenario(RING, [*BASE, f"vehicles.overrides={value}"])
    assert str(err.value) == message


def test_a_switch_after_the_last_step_is_refused():
    """12.04 s at dt 0.1: 120 steps (round), but the switch would take effect at step 121 (ceil)."""
    sw = "vehicles.overrides=[{ids: [1], model: {type: acc}, from_time: 12.04}]"
    with pytest.raises(ScenarioError) as err:
        load_scenario(RING, [*BASE, "simulation.duration=12.04", sw])
    assert str(err.value) == "vehicles.overrides[0].from_time = 12.04: its step 121 is after the run's last step 120"
    ok = load_scenario(RING, [*BASE, sw.replace("12.04", "12.0")])  # at the last step itself: allowed
    assert ok.vehicles.switches[0].from_step == ok.steps == 120


def test_a_bad_switch_exits_2_in_one_line(tmp_path):
    value = "[{ids: [1], model: {type: acc}, from_time: 12.5}]"
    got = platoon_cli("run", str(RING), *[f"--set={o}" for o in BASE], "--set", f"vehicles.overrides={value}",
                      "--backend", "inprocess", "--out", str(tmp_path / "x"))  # fmt: skip
    want = "platoon run: error: vehicles.overrides[0].from_time = 12.5: beyond simulation.duration = 12 s"
    assert got.returncode == 2 and got.stderr.strip() == want
    assert not (tmp_path / "x").exists()


def test_switches_batch_apart_and_each_run_keeps_its_bits():
    """Runs with and without a switch, and with another switch time: each as it runs alone."""
    runs = [scenarios(case)[0] for case in CASES] + [scenarios("ovm_to_povm")[1]]
    runs.append(load_scenario(RING, [*BASE, *PERTURBED, "model={type: ovm, a: 1.0}",
                "vehicles.overrides=[{ids: [2, 3], model: {type: povm, a: 1.0}, from_time: 7.0}]"]))  # fmt: skip
    got = engine.simulate_batch(runs)
    for r, s in enumerate(runs):
        assert np.array_equal(bits(got.run(r).acceleration), bits(engine.simulate(s).acceleration)), r
    assert len({engine.batch_key(s) for s in runs}) == len(runs)


def test_stability_analyses_the_configuration_after_the_last_switch():
    from platoon_ros import stability_report

    s, _plain, after, _k = scenarios("ovm_to_povm")
    got = stability_report.law_report(s)
    want = stability_report.law_report(after)
    assert got["note"] == "the configuration after the last controller switch (step 50, t = 5 s)"
    assert got["discrete"] == want["discrete"] and got["continuous"] == want["continuous"]
    assert "note" not in want


def test_stability_cli_says_what_it_analyses():
    sets = [
        *BASE,
        "model={type: ovm, a: 1.0}",
        "vehicles.overrides=[{ids: [2], model: {type: povm, a: 1.0}, from_time: 5}]",
    ]
    got = platoon_cli("stability", str(RING), *[f"--set={o}" for o in sets])
    assert got.returncode == 0, got.stderr
    notes = [line.strip() for line in got.stdout.splitlines() if line.strip().startswith("note: analyses")]
    assert notes == ["note: analyses the configuration after the last controller switch (step 50, t = 5 s)"]


def test_sumo_world_refuses_a_switch():
    with pytest.raises(
        ScenarioError, match=r"vehicles.overrides\[0\].from_time = 3: a controller switch is not supported"
    ):
        load_scenario(
            RING, [*BASE, "world.engine=sumo", "vehicles.overrides=[{ids: [1], model: {type: acc}, from_time: 3}]"]
        )
