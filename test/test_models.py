"""The paper's models against hand computations."""

import math

import numpy as np
import pytest

from platoon_ros.model import controllers, integrator, vehicle
from platoon_ros.model.optimal_velocity import CosineOV, TanhOV, TriangularOV
from platoon_ros.model.platoon import Platoon
from platoon_ros.model.spec import Leader

V = CosineOV(h_min=7.0, h_max=37.0, v_max=20.0)
VI = TriangularOV(v_max=30.0, rho_c=5 / 37, rho_max=5 / 7, length=5.0)


def test_cosine_ov_at_equilibrium_headway():
    assert V(22.0) == pytest.approx(10.0, abs=1e-12)
    assert V.derivative(22.0) == pytest.approx(math.pi / 3, abs=1e-12)


def test_cosine_ov_branches():
    assert V(5.0) == 0.0 and V(-3.0) == 0.0
    assert V(40.0) == 20.0
    # quarter of the way: v_max/2 (1 - cos(pi/4))
    assert V(14.5) == pytest.approx(10.0 * (1 - math.cos(math.pi / 4)), abs=1e-12)
    assert V.derivative(5.0) == 0.0 and V.derivative(50.0) == 0.0


def test_triangular_ov():
    assert VI(22.0) == pytest.approx(15.0, abs=1e-12)
    assert VI(37.0) == pytest.approx(30.0, abs=1e-12)  # rho = rho_c
    assert VI(100.0) == 30.0
    assert VI(7.0) == pytest.approx(0.0, abs=1e-12)  # rho = rho_max
    assert VI(3.0) == 0.0
    # slope of the congested branch, by finite difference
    fd = (VI(22.0 + 1e-6) - VI(22.0 - 1e-6)) / 2e-6
    assert VI.derivative(22.0) == pytest.approx(fd, rel=1e-6)


def test_tanh_ov_is_bando():
    T = TanhOV(v_max=2.0, h_c=2.0, width=1.0)
    assert T(2.0) == pytest.approx(math.tanh(2.0))
    assert T.derivative(2.0) == pytest.approx(1.0)


def _platoon(model: str, a: float, b: float = 0.0, n: int = 12, ring: bool = True) -> Platoon:
    params = {"a": a} if model in ("ovm", "povm") else {"a": a, "b": b}
    return Platoon(
        model=model,
        a=a,
        b=b,
        count=n,
        vehicle_length=5.0,
        ring_length=22.0 * n if ring else None,
        V=V,
        dt=0.1,
        steps=10,
        leader=Leader("sinusoid", v0=15.0, amplitude=5.0, period=10.0),
        params=params,
    )


def test_ovm_step_by_hand():
    # vehicle 3 at x = 0 behind vehicle 4 at 22 m: a [V(22) - v] = 0.8 (10 - 8) = 1.6
    assert vehicle.command(_platoon("ovm", 0.8), 3, 0, 0.0, 8.0, {4: 22.0}) == pytest.approx(1.6)


def test_povm_uses_average_spacing_to_leader():
    # vehicle 3 of 12: gap to leader 9 * 22 m, average 22 m -> V = 10
    got = vehicle.command(_platoon("povm", 0.5), 3, 0, 0.0, 12.0, {12: 9 * 22.0})
    assert got == pytest.approx(0.5 * (10.0 - 12.0))


def test_tovm_sums_both_terms():
    h, gap, v = 14.5, 8 * 22.0, 9.0  # vehicle 4 of 12: 8 vehicles to the leader
    expected = 0.6 * (V(h) - v) + 0.3 * (10.0 - v)
    assert vehicle.command(_platoon("tovm", 0.6, 0.3), 4, 0, 0.0, v, {5: h, 12: gap}) == pytest.approx(expected)


def test_fovm_two_ahead_uses_half_gap():
    expected = 0.8 * (V(20.0) - 9.0) + 0.4 * (V(22.0) - 9.0)
    assert vehicle.command(_platoon("fovm", 0.8, 0.4), 3, 0, 0.0, 9.0, {4: 20.0, 5: 44.0}) == pytest.approx(expected)


def test_ring_leader_closure_sensitivity():
    # the ring leader (12) at 22 * 12 - 22 follows vehicle 1 at 0 + L, 22 m ahead, V = 10, v = 9:
    # tovm's by OVM with a + b, povm's by OVM with a
    x = 22.0 * 11
    assert vehicle.command(_platoon("tovm", 0.5, 0.1), 12, 0, x, 9.0, {1: 0.0}) == pytest.approx(0.6 * 1.0)
    assert vehicle.command(_platoon("povm", 0.5), 12, 0, x, 9.0, {1: 0.0}) == pytest.approx(0.5 * 1.0)


def test_inputs_of_each_law():
    def senders(model: str, road: str, i: int, n: int) -> tuple[int, ...]:
        return vehicle.senders_of(controllers.get(model), road, i, n)

    assert senders("povm", "ring", 3, 12) == (12,)
    assert senders("tovm", "ring", 3, 12) == (4, 12)
    assert senders("tovm", "ring", 11, 12) == (12,)
    assert senders("ovm", "open", 3, 12) == (4,)
    assert senders("fovm", "ring", 11, 12) == (12, 1)
    assert senders("fovm", "open", 9, 10) == (10,)
    assert senders("povm", "ring", 12, 12) == (1,)
    assert senders("fovm", "ring", 12, 12) == (1, 2)
    assert senders("povm", "open", 10, 10) == ()


def test_integrator_constant_acceleration_is_exact():
    # Heun on position is exact for constant acceleration: x = x0 + v0 t + a t^2 / 2
    x, v, a, dt = 3.0, 2.0, -0.7, 0.1
    for _ in range(250):
        x, v = integrator.step(x, v, a, dt)
    t = 25.0
    assert v == pytest.approx(2.0 + a * t, abs=1e-10)
    assert x == pytest.approx(3.0 + 2.0 * t + 0.5 * a * t * t, abs=1e-9)


def test_integrator_is_euler_then_heun():
    x, v = integrator.step(np.array([1.0]), np.array([2.0]), np.array([3.0]), 0.5)
    assert v[0] == pytest.approx(3.5)
    assert x[0] == pytest.approx(1.0 + 0.5 * (2.0 + 3.5) * 0.5)


def test_sinusoid_leader_velocity_exact():
    j = np.arange(0, 200)
    v = integrator.sinusoid_leader_velocity(j, 0.1, 15.0, 5.0, 10.0)
    assert np.allclose(v, 15.0 + 5.0 * np.sin(2 * np.pi * j * 0.1 / 10.0), atol=0, rtol=0)
