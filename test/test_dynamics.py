"""Vehicle dynamics from the scenario (``dynamics:``): the engine applies the documented lag and bounds."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import CONFIG, platoon_cli

from platoon_ros import engine
from platoon_ros.model.spec import Dynamics
from platoon_ros.scenario import load_scenario

RING = CONFIG / "ring_povm.yaml"
BASE = ["simulation.duration=20", "model.a=1.6", "initial.perturbation={position: [0, 4], velocity: [0, 3], seed: 2}"]


def test_the_applied_acceleration_is_the_lagged_clipped_command():
    tau, amax, dmax, dt = 0.5, 0.6, 1.2, 0.1
    r = engine.simulate(load_scenario(RING, [*BASE, f"dynamics={{tau: {tau}, accel_max: {amax}, decel_max: {dmax}}}"]))
    s = load_scenario(RING, BASE)
    # the commands: the same law on the lagged run's own states, recomputed by hand for P-OVM followers
    x, v, alpha = r.position[:, 0], r.velocity[:, 0], r.acceleration[:, 0]
    V = lambda h: 10.0 * (1.0 - np.cos(np.pi * np.clip((h - 7.0) / 30.0, 0.0, 1.0)))  # noqa: E731
    n = x.shape[1]
    beta = 1.0 - math.exp(-dt / tau)
    prev = np.zeros(n)
    for j in range(x.shape[0]):
        u = 1.6 * (V((x[j, -1] - x[j, :-1]) / (n - np.arange(1, n))) - v[j, :-1])
        want = prev[:-1] + (np.clip(u, -dmax, amax) - prev[:-1]) * beta
        np.testing.assert_allclose(alpha[j, :-1], want, rtol=0, atol=1e-12)
        prev = alpha[j]
    assert alpha.max() <= amax + 1e-12 and alpha.min() >= -dmax - 1e-12
    assert not np.array_equal(r.position, engine.simulate(s).position)  # the lag matters


def test_default_dynamics_are_point_masses():
    s = load_scenario(RING, BASE)
    assert s.dynamics == Dynamics(tau=0.0, accel_max=math.inf, decel_max=math.inf)
    ideal = engine.simulate(load_scenario(RING, [*BASE, "dynamics={tau: 0, accel_max: .inf, decel_max: .inf}"]))
    assert engine.simulate(s).position.tobytes() == ideal.position.tobytes()


@pytest.mark.parametrize(
    "value, message",
    [
        ("{tau: -1}", "dynamics.tau = -1: must be a finite number of seconds >= 0"),
        ("{tau: .nan}", "dynamics.tau = nan: must be a finite number of seconds >= 0"),
        ("{accel_max: 0}", "dynamics.accel_max = 0: must be a number > 0 (m/s^2; .inf: no bound)"),
        ("{decel_max: -2}", "dynamics.decel_max = -2: must be a number > 0 (m/s^2; .inf: no bound)"),
        ("{lag: 1}", "dynamics.lag: unknown key (known: tau, accel_max, decel_max)"),
    ],
)
def test_bad_dynamics_are_one_line(value, message, tmp_path):
    got = platoon_cli(
        "run", str(RING), "--set", f"dynamics={value}", "--backend", "inprocess", "--out", str(tmp_path / "x")
    )
    assert got.returncode == 2 and got.stderr.strip() == f"platoon run: error: {message}"
