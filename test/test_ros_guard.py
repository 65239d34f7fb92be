"""The fast ROS guard: real lockstep runs (``platoon run --backend ros``) equal the engine BIT FOR BIT.

One small case per law (OVM, P-OVM, T-OVM, F-OVM), the open road, a delayed channel, a lossy and
jittered channel and a disturbance timeline. The reference is built from the scenario FILE and
the same overrides (``load_scenario(path, overrides)``), never from the bag's /world/scenario.
The launcher leases the run's domain itself and holds it for the whole run.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import CONFIG, PAPER
from test_ros_runtime import live  # noqa: F401  (the fixture: runs stopped by pid, on failure too)

from platoon_ros import bag, engine
from platoon_ros.scenario import load_scenario

RING5 = ["vehicles.count=5", "road.length=110", "simulation.duration=15"]
DISTURBANCES = (
    "disturbances=[{time: 3.0, vehicle: 2, set_velocity: 4.0},"
    " {time: 6.0, vehicle: 5, acceleration: -2.5, duration: 1.5}]"
)

CASES = {
    # name: (scenario file, overrides, vehicles per process)
    "ovm": (CONFIG / "ring_ovm.yaml", RING5 + ["model.a=1.0"], 5),
    "povm_one_process_per_vehicle": (
        CONFIG / "ring_povm.yaml",
        ["vehicles.count=6", "road.length=132", "simulation.duration=10"],
        1,
    ),
    "tovm": (CONFIG / "ring_povm.yaml", RING5 + ["model.type=tovm", "model.a=0.6", "model.b=0.6"], 5),
    "fovm": (CONFIG / "ring_povm.yaml", RING5 + ["model.type=fovm", "model.a=0.8", "model.b=0.4"], 3),
    "open_road_povm": (PAPER / "open_povm_a1p2_p10.yaml", ["vehicles.count=5", "simulation.duration=15"], 5),
    "delayed": (CONFIG / "ring_povm.yaml", RING5 + ["network.leader.delay=0.5", "network.predecessor.delay=0.2"], 5),
    "lossy_jittered": (
        CONFIG / "ring_povm.yaml",
        RING5
        + [
            "network.leader={delay: 0.1, jitter: 0.3, loss: 0.3}",
            "network.predecessor={delay: 0.0, jitter: 0.2, loss: 0.2}",
            "network.seed=7",
        ],
        5,
    ),
    # mixed traffic: P-OVM vehicles in OVM traffic, an IDM ring leader, one vehicle with its own lag;
    # each vehicle node subscribes by its own law
    "mixed": (
        CONFIG / "ring_ovm.yaml",
        [
            "vehicles.count=6",
            "road.length=132",
            "simulation.duration=10",
            "vehicles.overrides=[{ids: [6], model: {type: idm}}, {ids: [3], dynamics: {tau: 0.4}}]",
            "vehicles.mix={model: {type: povm, a: 1.2}, fraction: 0.4, seed: 2}",
        ],
        2,
    ),
    # vehicle dynamics (model.kernel.Dynamics): the world's kernel applies the lag and the bounds
    "lagged_bounded": (
        CONFIG / "ring_povm.yaml",
        RING5
        + [
            "model.a=1.6",
            "dynamics={tau: 0.5, accel_max: 0.6, decel_max: 1.2}",
            "initial.perturbation={position: [0, 4], velocity: [0, 3], seed: 2}",
        ],
        5,
    ),
}
DISTURBED = (CONFIG / "ring_povm.yaml", RING5 + [DISTURBANCES], 5)


def run_on_ros(live, name, path, overrides, per_process):  # noqa: F811
    args = [str(path), "--vehicles-per-process", str(per_process), "--no-progress"]
    for o in overrides:
        args += ["--set", o]
    run = live(name, *args)
    code, _ = run.finish(timeout=180)
    assert code == 0, run.stderr()
    return bag.read_run(run.out)


def assert_bits_equal(recorded, ref):
    assert recorded.complete
    assert recorded.step.tolist() == list(range(ref.position.shape[0]))
    # stamps are whole nanoseconds: step j is stamped j * dt_ns (the engine's time is j * dt)
    dt_ns = round(float(ref.time[1]) * 1e9)
    assert recorded.time.tobytes() == (np.arange(ref.time.size, dtype=np.int64) * dt_ns / 1e9).tobytes()
    for name in ("position", "velocity", "acceleration"):
        got, want = getattr(recorded, name), getattr(ref, name)[:, 0]
        assert got.dtype == want.dtype and got.shape == want.shape, name
        assert got.tobytes() == want.tobytes(), (name, np.flatnonzero(got != want)[:5])


@pytest.mark.parametrize("case", list(CASES))
def test_ros_lockstep_is_bit_identical_to_the_engine(live, case):  # noqa: F811
    path, overrides, per_process = CASES[case]
    s = load_scenario(path, overrides)
    ref = engine.simulate(s)
    recorded = run_on_ros(live, case, path, overrides, per_process)
    assert_bits_equal(recorded, ref)
    assert recorded.scenario == s


def test_disturbance_timeline_on_ros_follows_the_documented_rule(live):  # noqa: F811
    """set_velocity at t = 3 s sets vehicle 2's velocity at step 30; acceleration -2.5 for 1.5 s
    replaces vehicle 5's applied acceleration for steps 60..74; and the run equals the engine."""
    path, overrides, per_process = DISTURBED
    s = load_scenario(path, overrides)
    ref = engine.simulate(s)
    recorded = run_on_ros(live, "disturbances", path, overrides, per_process)
    assert_bits_equal(recorded, ref)
    assert recorded.velocity[30, 1] == 4.0
    assert np.all(recorded.acceleration[60:75, 4] == -2.5)
    assert recorded.acceleration[59, 4] != -2.5 and recorded.acceleration[75, 4] != -2.5
    undisturbed = engine.simulate(load_scenario(path, RING5))
    assert np.array_equal(undisturbed.position[:31], ref.position[:31])  # nothing changes before step 30
    assert not np.array_equal(undisturbed.position[31:], ref.position[31:])


def test_impaired_channels_do_change_the_run():
    """Guards the delayed and lossy cases above against comparing two ideal runs."""
    clean = engine.simulate(load_scenario(CONFIG / "ring_povm.yaml", RING5))
    for case in ("delayed", "lossy_jittered"):
        path, overrides, _ = CASES[case]
        assert not np.array_equal(engine.simulate(load_scenario(path, overrides)).position, clean.position), case
