"""The ring's neutral directions (``model.linear_modes``), equilibria whose gap is an interval
(``model.linear_ring``) and laws on a kink (one-sided linearisations).

Oracles: closed forms built by hand here (a two-vehicle constant-spacing ring; the Fourier modes of
a homogeneous ring on each side of FollowerStopper's kink; IDM's equilibrium gap), and the real
engine (``engine.simulate``) for what the linear analysis says a ring does.
"""

from __future__ import annotations

import cmath
import math

import numpy as np
import pytest

from platoon_ros import engine
from platoon_ros.model import controllers, linear
from platoon_ros.model.optimal_velocity import TriangularOV
from platoon_ros.scenario import resolve

V_I = TriangularOV(30.0, 5.0 / 37.0, 5.0 / 7.0, 5.0)
DT = 0.1


def law(name: str, **k) -> tuple:
    return controllers.get(name), k


def test_two_vehicle_constant_spacing_ring_closed_form():
    """ACC with h = 0 (u = k_s (s - s0) + k_v (v_{i+1} - v_i)) on a ring of L = 2 (s0 + l) is in
    equilibrium at every speed: a family of dimension 1. The difference d = y_2 - y_1 obeys, in the
    engine's step (Euler velocity, Heun position), (d, e)' = M (d, e) with a_d = -2 k_s d - 2 k_v e:
    M = [[1 - dt^2 k_s, dt - dt^2 k_v], [-2 dt k_s, 1 - 2 dt k_v]]; in continuous time s^2 + 2 k_v s + 2 k_s."""
    ks, kv, s0 = 0.2, 0.7, 2.0
    r = linear.analyse_platoon([law("acc", h=0.0, s0=s0, k_s=ks, k_v=kv)] * 2, V_I, 2 * (s0 + 5.0), DT)
    assert r.family_dimension == 1 and r.modes.family.rejected == 0
    M = np.array([[1 - DT * DT * ks, DT - DT * DT * kv], [-2 * DT * ks, 1 - 2 * DT * kv]])
    tr, det = np.trace(M), np.linalg.det(M)
    lam = [(tr + cmath.sqrt(tr * tr - 4 * det)) / 2, (tr - cmath.sqrt(tr * tr - 4 * det)) / 2]
    rho = max(abs(z) for z in lam)
    assert r.spectral_radius == pytest.approx(rho, abs=1e-9)
    assert r.modes.headway_radius == pytest.approx(rho, abs=1e-9)
    assert r.discrete_verdict == "stable" and r.headway_verdict == "stable"
    roots = [-kv + cmath.sqrt(kv * kv - 2 * ks), -kv - cmath.sqrt(kv * kv - 2 * ks)]
    assert r.max_real == pytest.approx(max(z.real for z in roots), abs=1e-9)
    # without the family the spectrum kept the speed's eigenvalue 1 (the old verdict: neutral)
    assert np.sum(np.abs(np.linalg.eigvals(r.discrete.P) - 1.0) < 1e-6) >= 1


def test_a_law_without_a_family_has_none():
    """OVM on a ring: its equilibrium speed is V(L/N), so the speed is no direction of equilibria."""
    r = linear.analyse_platoon([law("ovm", a=1.2)] * 6, V_I, 132.0, DT)
    assert r.family_dimension == 0 and r.spectral_radius == pytest.approx(r.modes.headway_radius, abs=1e-9)


RING = {
    "name": "t",
    "road": {"type": "ring", "length": 220.0},
    "leader": {"type": "ring_follow"},
    "vehicles": {"count": 10},
    "optimal_velocity": {"type": "triangular"},
    "initial": {"headway": 22.0, "perturbation": {"position": [0.0, 0.1], "velocity": [0.0, 0.1], "seed": 3}},
    "simulation": {"dt": DT, "duration": 120.0},
}


def test_path_cacc_ring_a_speed_family_and_a_common_acceleration_the_headways_do_not_see():
    """PATH CACC at spacing L/N - l: the speed is a family (dimension 1); the commands' loop
    u_i = (1 - c1) u_{i+1} + c1 u_N + ... has row sums 1 on the ring (the ring leader reads vehicle 1
    for both), so a common acceleration persists: the rest keeps eigenvalue 1 (neutral), invisible in
    the headways, which settle. The engine: headways settle, the mean acceleration stays constant."""
    s = resolve(RING | {"model": {"type": "cacc_path", "spacing": 17.0}})
    r = linear.analyse_scenario(s)
    assert r.family_dimension == 1
    assert r.spectral_radius == pytest.approx(1.0, abs=1e-6) and r.discrete_verdict == "neutral"
    assert r.headway_verdict == "stable" and r.modes.headway_radius < 0.99
    assert r.verdict == "not defined" and math.isnan(r.max_real) and "algebraic loop" in r.roots.method
    run = engine.simulate(s)
    h = np.diff(run.position[-1, 0])
    assert np.max(np.abs(h - 22.0)) < 1e-6  # the headways settled
    acc = run.acceleration[-100:, 0].mean(axis=1)
    assert abs(acc.mean()) > 1e-3 and np.ptp(acc) < 1e-6 * abs(acc.mean())  # a constant common acceleration


def test_follower_stopper_beyond_dx3_every_spacing_is_an_equilibrium():
    """FollowerStopper at h = 22 m (gap 17 m > dx_3 = 6 m) commands (v_des - v) / dt: every spacing is
    an equilibrium (family of dimension N - 1) and a velocity deviation is gone after one step (the
    rest is nilpotent: every eigenvalue 0). The engine: the run ends at its perturbed spacing."""
    s = resolve(RING | {"model": {"type": "follower_stopper", "v_des": 15.0}})
    r = linear.analyse_scenario(s)
    assert r.family_dimension == 9 and r.equilibrium.velocity == pytest.approx(15.0, abs=1e-12)
    assert r.spectral_radius < 1e-9 and r.discrete_verdict == "stable"
    assert r.headway_verdict == "neutral"  # the headways see the family
    run = engine.simulate(s)
    assert np.max(np.abs(run.velocity[-1, 0] - 15.0)) < 1e-12
    assert np.max(np.abs(run.position[-1, 0] - run.position[-2, 0] - 15.0 * DT)) < 1e-9  # at rest on the family


def test_follower_stopper_among_idm_closes_the_ring_at_v_des():
    """One FollowerStopper (v_des = 12 m/s) among 9 IDM drivers: at v_des its gap is free beyond dx_3,
    so the ring runs at 12 m/s, each IDM at s_e = (s0 + v T) / sqrt(1 - (v / v0)^4) and the
    FollowerStopper's headway what is left of L. Stable, and the engine settles there."""
    idm = {"type": "idm", "T": 0.964}
    fs = {"ids": [1], "model": {"type": "follower_stopper", "v_des": 12.0}}
    s = resolve(RING | {"model": idm, "vehicles": {"count": 10, "overrides": [fs]}})
    r = linear.analyse_scenario(s)
    v, T = 12.0, 0.964
    s_e = (2.0 + v * T) / math.sqrt(1.0 - (v / 30.0) ** 4)
    assert r.equilibrium.velocity == pytest.approx(v, abs=1e-12)
    assert np.allclose(r.equilibrium.headway[1:], s_e + 5.0, atol=1e-9)
    assert r.equilibrium.headway[0] == pytest.approx(220.0 - 9 * (s_e + 5.0), abs=1e-9)
    assert not r.jacobian.kinks and r.family_dimension == 0 and r.discrete_verdict == "stable"
    run = engine.simulate(s)
    assert np.allclose(np.diff(run.position[-1, 0]), r.equilibrium.headway[:-1], atol=1e-6)


def _fourier_side(k: float, n: int) -> float:
    """Spectral radius, without the translation and the speed, of a FollowerStopper ring linearised
    on one side of its kink: u_i = (k ds_i + dv_{i+1} - dv_i) / dt, per Fourier mode e = exp(i theta):
    M = [[1 + dt k (e - 1) / 2, dt (e + 1) / 2], [k (e - 1), e]]."""
    rho = 0.0
    for j in range(1, n):
        e = cmath.exp(2j * math.pi * j / n)
        M = np.array([[1 + DT * k * (e - 1) / 2, DT * (e + 1) / 2], [k * (e - 1), e]])
        rho = max(rho, float(np.abs(np.linalg.eigvals(M)).max()))
    return rho


def test_follower_stopper_on_its_kink_reports_both_sides():
    """FollowerStopper at gap dx_2 (h = 10.25 m) below v_des: every speed is an equilibrium and the gap
    sits on a kink, slope v / (dx_2 - dx_1) below, (v_des - v) / (dx_3 - dx_2) above (per dt). Each
    one-sided linearisation against its closed form; the verdict only if the two sides agree."""
    n, h = 10, 10.25
    s = resolve(
        RING
        | {
            "road": {"type": "ring", "length": n * h},
            "model": {"type": "follower_stopper", "v_des": 15.0},
            "initial": {"headway": h},
        }
    )
    r = linear.analyse_scenario(s)
    v = r.equilibrium.velocity
    assert 0.0 < v < 15.0 and r.jacobian.kinks and r.family_dimension == 1  # the speed
    right, left = _fourier_side((15.0 - v) / 0.75, n), _fourier_side(v / 0.75, n)
    assert r.sides["right"]["spectral_radius"] == pytest.approx(right, abs=1e-6)
    assert r.sides["left"]["spectral_radius"] == pytest.approx(left, abs=1e-6)
    verdicts = {r.sides[k]["discrete_verdict"] for k in ("right", "left")}
    assert r.discrete_verdict == (verdicts.pop() if len(verdicts) == 1 else "undetermined")
