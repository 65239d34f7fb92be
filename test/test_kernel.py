"""The step kernel: vehicle dynamics against closed forms, controller memory, delivered fields."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import CONFIG

from platoon_ros.model.kernel import Dynamics, StepKernel, run_batch
from platoon_ros.scenario import load_scenario


class Constant:
    """An acceleration source commanding ``u`` to every vehicle (reads positions only)."""

    fields = frozenset({"position"})

    def __init__(self, u: float):
        self.u = u

    def commands(self, x, v, delivered, degraded, leader_next, out, own_acc, own_cmd):
        out[...] = self.u


def _kernel(dynamics: Dynamics, n: int = 3) -> StepKernel:
    s = load_scenario(
        CONFIG / "ring_ovm.yaml",
        [f"vehicles.count={n}", "road.length=66", "initial.headway=22", "simulation.duration=3"],
    )
    return StepKernel(s, runs=2, dynamics=dynamics)


@pytest.mark.parametrize("tau", [0.2, 0.5, 2.0])
def test_first_order_lag_is_the_closed_form(tau):
    n = 3
    k = _kernel(Dynamics(np.full(n, tau), np.full(n, math.inf), np.full(n, math.inf)), n)
    run_batch(k, Constant(1.0))
    j = np.arange(k.steps + 1)
    # alpha_j = alpha_{j-1} + (1 - alpha_{j-1})(1 - e^{-dt/tau}), alpha_{-1} = 0  =>  1 - e^{-(j+1) dt / tau}
    want = 1.0 - np.exp(-(j + 1) * 0.1 / tau)
    np.testing.assert_allclose(k.acceleration[:, 0, 0], want, rtol=0, atol=1e-14)
    assert np.all(k.command == 1.0)
    dv = np.diff(k.velocity[:, 1, 2])
    np.testing.assert_allclose(dv, want[:-1] * 0.1, rtol=0, atol=1e-13)


def test_bounds_clip_the_command_before_the_lag():
    n = 3
    k = _kernel(Dynamics(np.array([0.0, 0.5, 0.0]), np.array([2.0, 2.0, math.inf]), np.full(n, 1.5)), n)
    run_batch(k, Constant(5.0))
    j = np.arange(k.steps + 1)
    assert np.all(k.acceleration[:, :, 0] == 2.0)  # clipped, no lag
    np.testing.assert_allclose(k.acceleration[:, 0, 1], 2.0 * (1 - np.exp(-(j + 1) * 0.1 / 0.5)), atol=1e-14)
    assert np.all(k.acceleration[:, :, 2] == 5.0)  # no upper bound
    k = _kernel(Dynamics(np.zeros(n), np.full(n, 2.0), np.full(n, 1.5)), n)
    run_batch(k, Constant(-4.0))
    assert np.all(k.acceleration == -1.5)


def test_ideal_dynamics_share_the_command_array():
    k = _kernel(Dynamics.ideal(3))
    assert k.command is k.acceleration


class Counting:
    """A law with memory: its command is the number of steps it has seen (memory 'n')."""

    fields = frozenset({"position", "command"})

    def commands(self, x, v, delivered, degraded, leader_next, out, own_acc, own_cmd):
        out[...] = own_cmd + 1.0  # its own command of the step before, plus one
        self.last_delivered = delivered["command"].copy()


def test_own_command_and_delivered_command_are_the_step_before():
    k = StepKernel(load_scenario(CONFIG / "ring_ovm.yaml", ["simulation.duration=1"]), runs=1, keep_commands=True)
    src = Counting()
    run_batch(k, src)
    assert k.command[:, 0, 0].tolist() == [float(j + 1) for j in range(k.steps + 1)]
    # what the last slot delivers (ideal channel): each sender's command of the step before
    assert np.all(src.last_delivered == k.steps)
