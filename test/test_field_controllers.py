"""The controllers the field compares against (idm, acc, cacc_ploeg, cacc_path, follower_stopper).

Oracles: hand computations written out here (states chosen so that most of the arithmetic is
exact in binary), closed forms (IDM's free road and equilibrium gap, the ACC's equilibrium, the
Ploeg filter under constant inputs), and the same law on floats against arrays, bit for bit.
"""

from __future__ import annotations

import ast
import importlib
import math

import numpy as np
import pytest
from conftest import CONFIG, REPO, platoon_cli

from platoon_ros import bag
from platoon_ros.engine import simulate
from platoon_ros.model import controllers
from platoon_ros.model.controllers.acc import ACC
from platoon_ros.model.controllers.base import Neighbour, Observation
from platoon_ros.model.controllers.cacc_path import CACCPath
from platoon_ros.model.controllers.cacc_ploeg import CACCPloeg
from platoon_ros.model.controllers.follower_stopper import FollowerStopper
from platoon_ros.model.controllers.idm import IDM
from platoon_ros.model.fleet import NUMPY_OPS
from platoon_ros.model.vehicle import FLOAT_OPS
from platoon_ros.scenario import ScenarioError, load_scenario

LENGTH = 5.0
NEW = ("idm", "acc", "cacc_ploeg", "cacc_path", "follower_stopper")


def obs(gap, v, vp=0.0, up=0.0, vl=0.0, ul=0.0, a=0.0, u=None, dt=0.1, ops=FLOAT_OPS):
    """Vehicle at x = 0 with speed v, its predecessor at gap + LENGTH (speed vp, command up),
    the leader (speed vl, command ul); own applied acceleration a; memory u."""
    return Observation(
        position=0.0 * v,
        velocity=v,
        vehicles_to_leader=1.0,
        V=None,
        ops=ops,
        dt=dt,
        vehicle_length=LENGTH,
        predecessor=Neighbour(gap + LENGTH, vp, None, up),
        leader=Neighbour(None, vl, None, ul),
        acceleration=a,
        command=0.0,
        memory={} if u is None else {"u": u},
    )


def both(law, k, **state):
    """The law on floats and on (1, 1) arrays: the two must agree bit for bit; returns the float."""
    on_floats = law.acceleration(k, obs(**state))
    arrays = {name: np.array([[value]]) for name, value in state.items() if name != "dt"}
    on_arrays = law.acceleration(k, obs(ops=NUMPY_OPS, dt=state.get("dt", 0.1), **arrays))
    if law.memory:
        (on_floats, mem_f), (on_arrays, mem_a) = on_floats, on_arrays
        assert mem_f["u"] == on_floats and mem_a["u"][0, 0] == on_arrays[0, 0]
    assert isinstance(on_floats, float)
    assert on_arrays.shape == (1, 1) and on_arrays[0, 0] == on_floats
    return on_floats


# --- IDM ------------------------------------------------------------------------------------
def test_idm_hand_states():
    k = {"v0": 20.0, "T": 1.5, "s0": 2.0, "a_max": 1.0, "decel": 1.0, "delta": 4.0}
    # sqrt(a_max decel) = 1; s* = 2 + 10 * 1.5 + 10 * (10 - 8) / 2 = 27; s = 54
    # 1 * (1 - (10/20)^4 - (27/54)^2) = 1 - 0.0625 - 0.25 = 0.6875
    assert both(IDM(), k, gap=54.0, v=10.0, vp=8.0) == 0.6875
    # closing faster than T allows: max(0, ...) keeps s* >= s0; v = 4, vp = 20:
    # 4 * 1.5 + 4 * (-16) / 2 = -26 -> s* = 2; 1 - (4/20)^4 - (2/8)^2 = 1 - 0.0016 - 0.0625
    assert both(IDM(), k, gap=8.0, v=4.0, vp=20.0) == pytest.approx(0.9359, rel=1e-15)
    d = IDM.defaults()
    # defaults, braking: s* = 2 + 20 * 1.5 + 20 * 5 / (2 sqrt(1.5)) = 32 + 40.8248290463863...
    s_star = 32.0 + 100.0 / (2.0 * 1.224744871391589)
    want = 1.0 * (1.0 - (20.0 / 30.0) ** 4 - (s_star / 20.0) ** 2)
    assert want == pytest.approx(-12.456170, abs=1e-6)
    assert both(IDM(), d, gap=20.0, v=20.0, vp=15.0) == pytest.approx(want, rel=1e-14)


def test_idm_never_reverses_and_survives_a_zero_gap():
    d = IDM.defaults()
    # v = 0.5, closing on a stopped car 0.5 m ahead: IDM asks about -31.5 m/s^2, but -v/dt = -5 stops it
    s_star = 2.0 + 0.75 + 0.25 / (2.0 * math.sqrt(1.5))
    assert 1.0 - (0.5 / 30) ** 4 - (s_star / 0.5) ** 2 < -31.0
    assert both(IDM(), d, gap=0.5, v=0.5, vp=0.0) == -5.0
    # a gap of exactly 0 (and an overlap): no division by zero, on floats either; stop within the step
    assert both(IDM(), d, gap=0.0, v=1.0, vp=1.0) == -10.0
    assert both(IDM(), d, gap=-0.5, v=2.0, vp=1.0) == -20.0
    # at rest behind a touching car: stays at rest
    assert both(IDM(), d, gap=0.0, v=0.0, vp=0.0) == 0.0


@pytest.mark.parametrize("v", [0.0, 3.0, 10.0, 25.0, 29.0, 35.0])
def test_idm_free_road_is_a_max_times_one_minus_power(v):
    d = {**IDM.defaults(), "delta": 3.5}
    free = 1.0 * (1.0 - (v / 30.0) ** 3.5)
    assert both(IDM(), d, gap=1e9, v=v, vp=v) == pytest.approx(free, abs=1e-12)


@pytest.mark.parametrize("v", [1.0, 5.0, 12.0, 20.0, 28.0])
def test_idm_equilibrium_gap_gives_zero(v):
    d = IDM.defaults()
    s_e = (2.0 + v * 1.5) / math.sqrt(1.0 - (v / 30.0) ** 4)
    assert both(IDM(), d, gap=s_e, v=v, vp=v) == pytest.approx(0.0, abs=1e-12)
    # a metre closer: brakes; a metre further: accelerates
    assert both(IDM(), d, gap=s_e - 1.0, v=v, vp=v) < -1e-3
    assert both(IDM(), d, gap=s_e + 1.0, v=v, vp=v) > 1e-3


# --- ACC ------------------------------------------------------------------------------------
def test_acc_hand_states():
    k = {"h": 1.25, "s0": 2.0, "k_s": 0.25, "k_v": 0.5}
    # 0.25 (30 - 2 - 1.25 * 8) + 0.5 (12 - 8) = 0.25 * 18 + 2 = 6.5
    assert both(ACC(), k, gap=30.0, v=8.0, vp=12.0) == 6.5
    # 0.25 (6 - 2 - 10) + 0.5 (6 - 8) = -1.5 - 1 = -2.5
    assert both(ACC(), k, gap=6.0, v=8.0, vp=6.0) == -2.5
    # defaults: 0.2 (30 - 2 - 12) + 0.7 (12 - 10) = 3.2 + 1.4
    assert both(ACC(), ACC.defaults(), gap=30.0, v=10.0, vp=12.0) == pytest.approx(4.6, rel=1e-15)


@pytest.mark.parametrize("v", [0.0, 4.0, 10.0, 22.5])
def test_acc_is_zero_at_its_equilibrium(v):
    assert both(ACC(), ACC.defaults(), gap=2.0 + 1.2 * v, v=v, vp=v) == pytest.approx(0.0, abs=1e-12)
    assert both(ACC(), ACC.defaults(), gap=2.0 + 1.2 * v + 1.0, v=v, vp=v) == pytest.approx(0.2, abs=1e-12)


# --- CACC, Ploeg ------------------------------------------------------------------------------
def test_ploeg_one_step_by_hand():
    k = {"h": 0.5, "kp": 0.25, "kd": 0.5}
    # u = 1, s = 12, v = 10, v_p = 11, a = 0.5, u_p = 2, dt = 0.125:
    # -1 + 0.25 (12 - (2 + 5)) + 0.5 (11 - 10 - 0.25) + 2 = -1 + 1.25 + 0.375 + 2 = 2.625
    # 1 + (2.625 / 0.5) * 0.125 = 1.65625
    assert both(CACCPloeg(), k, gap=12.0, v=10.0, vp=11.0, up=2.0, a=0.5, u=1.0, dt=0.125) == 1.65625
    # Plexe's defaults, step 0 (memory 0): (1 / 0.5) (0.2 (20 - 2 - 5) + 0.7 (10 - 10) + 0) 0.1 = 0.52
    assert both(CACCPloeg(), CACCPloeg.defaults(), gap=20.0, v=10.0, vp=10.0) == pytest.approx(0.52, rel=1e-15)


def test_ploeg_memory_follows_the_recurrence_over_a_sequence():
    rng = np.random.default_rng(12)
    k = CACCPloeg.defaults()
    h, kp, kd, dt = k["h"], k["kp"], k["kd"], 0.1
    steps = 40
    seq = {
        "gap": rng.uniform(3, 30, steps),
        "v": rng.uniform(0, 25, steps),
        "vp": rng.uniform(0, 25, steps),
        "up": rng.uniform(-3, 2, steps),
        "a": rng.uniform(-3, 2, steps),
    }
    law = CACCPloeg()
    mem_f: dict = {}
    mem_a: dict = {"u": np.zeros((1, 1))}
    hand = 0.0
    for j in range(steps):
        s, v, vp, up, a = (float(seq[n][j]) for n in ("gap", "v", "vp", "up", "a"))
        o = obs(s, v, vp, up, a=a)
        o.memory = mem_f
        u_f, mem_f = law.acceleration(k, o)
        oa = obs(np.array([[s]]), np.array([[v]]), np.array([[vp]]), np.array([[up]]), a=np.array([[a]]), ops=NUMPY_OPS)
        oa.memory = mem_a
        u_a, mem_a = law.acceleration(k, oa)
        # u_k = u_{k-1} + dt / h (-u_{k-1} + kp (s - 2 - h v) + kd (v_p - v - h a) + u_p)
        hand = hand + dt / h * (-hand + kp * (s - 2.0 - h * v) + kd * (vp - v - h * a) + up)
        assert u_f == pytest.approx(hand, rel=1e-12, abs=1e-12)
        assert u_a[0, 0] == u_f and mem_f["u"] == u_f and mem_a["u"][0, 0] == u_f


def test_ploeg_constant_inputs_close_form():
    # constant inputs c = kp e + kd e' + u_p: u_k = (1 - dt/h) u_{k-1} + (dt/h) c, u_0 = (dt/h) c
    # => u_k = c (1 - (1 - dt/h)^(k+1)), with dt/h = 0.2
    k = CACCPloeg.defaults()
    c = 0.2 * (14.0 - 2.0 - 0.5 * 8.0) + 0.7 * (9.0 - 8.0 - 0.5 * 0.25) + 0.5  # 1.6 + 0.6125 + 0.5
    memory: dict = {}
    for j in range(60):
        o = obs(14.0, 8.0, 9.0, 0.5, a=0.25)
        o.memory = memory
        u, memory = CACCPloeg().acceleration(k, o)
        assert u == pytest.approx(c * (1.0 - 0.8 ** (j + 1)), rel=1e-12)
    assert u == pytest.approx(2.7125, rel=1e-5)


# --- CACC, PATH ---------------------------------------------------------------------------------
def test_path_hand_states():
    k = {"spacing": 5.0, "c1": 0.5, "xi": 1.25, "omega_n": 0.25}
    # sqrt(xi^2 - 1) = sqrt(0.5625) = 0.75; a3 = -(2.5 - 0.5 * 2) 0.25 = -0.375;
    # a4 = -(2) 0.25 0.5 = -0.25; a5 = -0.0625
    # s = 7, v = 20, v_p = 19, v_N = 18, u_p = 0.5, u_N = -1:
    # 0.25 - 0.5 - 0.375 (1) - 0.25 (2) - 0.0625 (5 - 7) = 0.25 - 0.5 - 0.375 - 0.5 + 0.125 = -1
    assert both(CACCPath(), k, gap=7.0, v=20.0, vp=19.0, up=0.5, vl=18.0, ul=-1.0) == -1.0
    # Plexe's defaults (xi = 1: a3 = -0.3, a4 = -0.1, a5 = -0.04), at spacing and equal speeds:
    # 0.5 u_p + 0.5 u_N = 0.5 * 0.4 + 0.5 * 1.2 = 0.8
    d = CACCPath.defaults()
    assert both(CACCPath(), d, gap=5.0, v=15.0, vp=15.0, up=0.4, vl=15.0, ul=1.2) == pytest.approx(0.8, rel=1e-15)
    # 0 - 0.3 (15 - 16) - 0.1 (15 - 17) - 0.04 (5 - 9) = 0.3 + 0.2 + 0.16 = 0.66
    assert both(CACCPath(), d, gap=9.0, v=15.0, vp=16.0, vl=17.0) == pytest.approx(0.66, rel=1e-14)


def test_path_ring_closure_is_the_law_with_the_predecessor_as_leader():
    k = {"spacing": 5.0, "c1": 0.5, "xi": 1.25, "omega_n": 0.25}
    closure, ck = CACCPath().ring_closure(k)
    assert type(closure) is CACCPath and ck == k
    # what the ring leader sees: vehicle 1 as predecessor and leader. s = 9, v = 20, v_1 = 19, u_1 = 0.5:
    # 0.25 + 0.25 - 0.375 (1) - 0.25 (1) - 0.0625 (5 - 9) = 0.5 - 0.625 + 0.25 = 0.125
    assert both(closure, ck, gap=9.0, v=20.0, vp=19.0, up=0.5, vl=19.0, ul=0.5) == 0.125


# --- FollowerStopper ---------------------------------------------------------------------------------
def test_follower_stopper_regions_by_hand():
    d = FollowerStopper.defaults()
    fs = FollowerStopper()
    # region 1 (s <= dx_1 = 4.5): v_cmd = 0, (0 - 10) / 0.1 = -100, clipped to -decel = -4.5
    assert both(fs, d, gap=4.0, v=10.0, vp=10.0) == -4.5
    # region 2, exact: dx = (4, 5, 6), s = 4.5, v_p = 10 > v = 4.75 (dv- = 0): v_cmd = 10 * 0.5 / 1 = 5
    k = {**d, "dx_1_0": 4.0, "dx_2_0": 5.0, "dx_3_0": 6.0}
    assert both(fs, k, gap=4.5, v=4.75, vp=10.0, dt=0.125) == 2.0  # (5 - 4.75) / 0.125
    # region 3, closing: dv- = -2: dx_2 = 5.25 + 4 / 2 = 7.25, dx_3 = 6 + 4 / 1 = 10; s = 8.625
    # v_cmd = 10 + (15 - 12) (8.625 - 7.25) / (10 - 7.25) = 10 + 1.5 = 11.5; (11.5 - 12) / 0.25 = -2
    assert both(fs, d, gap=8.625, v=12.0, vp=10.0, dt=0.25) == -2.0
    # region 4: v_cmd = v_des = 15; (15 - 14) / 0.5 = 2; at dt = 0.1: 10, clipped to accel = 2.6
    assert both(fs, d, gap=20.0, v=14.0, vp=14.0, dt=0.5) == 2.0
    assert both(fs, d, gap=20.0, v=14.0, vp=14.0) == 2.6
    # w = min(max(v_p, 0), v_des): a reversing predecessor counts as 0, a fast one as v_des
    assert both(fs, k, gap=4.5, v=0.0, vp=-3.0, dt=0.125) == 0.0  # v_cmd = 0 * 0.5
    assert both(fs, k, gap=4.5, v=7.25, vp=40.0, dt=0.125) == 2.0  # w = 15: v_cmd = 7.5


def test_follower_stopper_degenerate_windows_do_not_divide_by_zero():
    # dx_1_0 = dx_2_0 = dx_3_0 and d equal: the ramps are empty; the command jumps 0 -> v_des
    k = {
        **FollowerStopper.defaults(),
        "dx_1_0": 5.0,
        "dx_2_0": 5.0,
        "dx_3_0": 5.0,
        "d_1": 1.0,
        "d_2": 1.0,
        "d_3": 1.0,
        "accel": 100.0,
        "decel": 100.0,
    }
    assert both(FollowerStopper(), k, gap=5.0, v=1.0, vp=1.0) == -10.0
    assert both(FollowerStopper(), k, gap=5.5, v=1.0, vp=1.0) == 100.0  # (15 - 1) / 0.1 = 140, clipped
    assert both(FollowerStopper(), k, gap=5.5, v=10.0, vp=10.0) == pytest.approx(50.0, rel=1e-14)


def test_follower_stopper_windows_must_nest():
    d = FollowerStopper.defaults()
    assert FollowerStopper.check(d) is None
    assert FollowerStopper.check({**d, "dx_2_0": 4.0}) == "dx_1_0, dx_2_0, dx_3_0 = 4.5, 4, 6: must not decrease"
    assert FollowerStopper.check({**d, "d_3": 2.0}) == "d_1, d_2, d_3 = 1.5, 1, 2: must not increase"
    with pytest.raises(
        ScenarioError,
        match=r"^model: d_1, d_2, d_3 = 1, 1, 2: must not increase "
        r"\(controller follower_stopper\)$",
    ):
        load_scenario(CONFIG / "ring_ovm.yaml", ["model={type: follower_stopper, d_1: 1, d_3: 2}"])


# --- arrays against floats, bit for bit ---------------------------------------------------------
def _random_k(law, rng, runs):
    out = {}
    for p in law.params:
        lo = max(p.low, 0.0) + (0.05 if p.low_open or p.name in ("xi",) else 0.0)
        hi = min(p.high, lo + 2.0 * max(p.default, 1.0))
        out[p.name] = rng.uniform(lo, hi, (runs, 1))
    if "xi" in out:
        out["xi"] = 1.0 + rng.uniform(0.0, 1.0, (runs, 1))
    return out


@pytest.mark.parametrize("name", NEW)
def test_arrays_and_floats_give_the_same_bits(name):
    law = controllers.get(name)
    rng = np.random.default_rng(sum(map(ord, name)))
    runs, n = 4, 60
    k = _random_k(law, rng, runs)
    state = {
        "gap": rng.uniform(-1.0, 40.0, (runs, n)),
        "v": rng.uniform(0.0, 32.0, (runs, n)),
        "vp": rng.uniform(-1.0, 32.0, (runs, n)),
        "up": rng.uniform(-4, 3, (runs, n)),
        "vl": rng.uniform(0, 32, (runs, n)),
        "ul": rng.uniform(-4, 3, (runs, n)),
        "a": rng.uniform(-4, 3, (runs, n)),
        "u": rng.uniform(-4, 3, (runs, n)),
    }
    state["gap"][0, :3] = [0.0, 1e-4, -1e-3]  # the IDM's guard
    o = obs(ops=NUMPY_OPS, **state)
    o.position = rng.uniform(0, 1000, (runs, n))  # not at 0: the gap is x_p - x - l
    o.predecessor.position = o.position + state["gap"] + LENGTH
    got = law.acceleration(k, o)
    if law.memory:
        got, mem = got
        assert np.array_equal(mem["u"], got)
    assert got.shape == (runs, n) and np.all(np.isfinite(got))
    for r in range(runs):
        kr = {p: float(val[r, 0]) for p, val in k.items()}
        for i in range(n):
            f = obs(**{s: float(val[r, i]) for s, val in state.items()})
            f.position = float(o.position[r, i])
            f.predecessor.position = float(o.predecessor.position[r, i])
            one = law.acceleration(kr, f)
            one = one[0] if law.memory else one
            assert isinstance(one, float) and one == got[r, i], (name, r, i, kr)


def test_power_and_exp_ops_on_floats_are_numpys():
    # the IDM's (v / v0)^delta: math's pow and numpy's (SIMD) pow differ in the last bit now and then
    rng = np.random.default_rng(5)
    base, exponent = rng.uniform(0.0, 3.0, 4000), rng.uniform(0.1, 8.0, 4000)
    on_arrays = NUMPY_OPS.power(base, exponent)
    on_floats = [FLOAT_OPS.power(b, e) for b, e in zip(base.tolist(), exponent.tolist(), strict=True)]
    assert all(isinstance(f, float) for f in on_floats)
    assert np.array_equal(on_arrays, np.array(on_floats))
    # exp likewise (no built-in law uses it; a user's may)
    x = rng.uniform(-20.0, 20.0, 4000)
    assert np.array_equal(NUMPY_OPS.exp(x), np.array([FLOAT_OPS.exp(t) for t in x.tolist()]))
    # with the free-road term dominating, the IDM itself carries those bits through
    k = {**IDM.defaults(), "v0": 4.0, "delta": 2.7}
    v = rng.uniform(4.0, 12.0, (1, 400))
    got = IDM().acceleration(k, obs(np.full_like(v, 1e6), v, v, ops=NUMPY_OPS))
    assert all(IDM().acceleration(k, obs(1e6, float(x), float(x))) == g for x, g in zip(v[0], got[0], strict=True))


# --- declarations -------------------------------------------------------------------------------
def test_ring_closure_and_fallback_declarations():
    for cls in (IDM, ACC, CACCPloeg, FollowerStopper):
        k = cls.defaults()
        law, ck = cls().ring_closure(k)
        assert type(law) is cls and ck == k
    for cls in (IDM, ACC, FollowerStopper):
        assert cls().fallback(cls.defaults()) is None
    law, ck = CACCPloeg().fallback({"h": 0.7, "kp": 0.3, "kd": 0.9})
    assert type(law) is ACC and ck == {"h": 0.7, "s0": 2.0, "k_s": 0.3, "k_v": 0.9}
    law, ck = CACCPath().fallback(CACCPath.defaults())
    assert type(law) is ACC and ck == {"h": 1.2, "s0": 2.0, "k_s": 0.2, "k_v": 0.7}
    assert CACCPloeg.memory == ("u",) and CACCPloeg.reads("predecessor") == ("position", "velocity", "command")
    assert CACCPath.reads("leader") == ("velocity", "command")
    assert CACCPath.reads("predecessor") == ("position", "velocity", "command")


def test_registry_lists_all_nine_laws_and_describes_them():
    assert list(controllers.registry()) == ["ovm", "povm", "tovm", "fovm", *NEW]
    defaults = {
        "idm": {"v0": 30.0, "T": 1.5, "s0": 2.0, "a_max": 1.0, "decel": 1.5, "delta": 4.0},
        "acc": {"h": 1.2, "s0": 2.0, "k_s": 0.2, "k_v": 0.7},
        "cacc_ploeg": {"h": 0.5, "kp": 0.2, "kd": 0.7},
        "cacc_path": {"spacing": 5.0, "c1": 0.5, "xi": 1.0, "omega_n": 0.2},
        "follower_stopper": {
            "v_des": 15.0,
            "dx_1_0": 4.5,
            "dx_2_0": 5.25,
            "dx_3_0": 6.0,
            "d_1": 1.5,
            "d_2": 1.0,
            "d_3": 0.5,
            "accel": 2.6,
            "decel": 4.5,
        },
    }
    for name, want in defaults.items():
        cls = controllers.registry()[name]
        assert cls.defaults() == want
        d = cls.describe()
        assert d["name"] == name and d["summary"] and d["source"]
        assert [p["name"] for p in d["params"]] == list(want)
        assert all(p["unit"] and p["doc"] for p in d["params"]), name
        for p in cls.params:
            assert p.check(p.default) is None
    by_name = {p.name: p for p in CACCPath.params}
    assert by_name["xi"].check(0.99) and by_name["c1"].check(1.01) and by_name["omega_n"].check(0.0)
    assert {p.name: p for p in CACCPloeg.params}["h"].check(0.0)
    assert {p.name: p for p in IDM.params}["v0"].check(0.0)


def test_setup_py_registers_every_built_in_as_an_entry_point():
    tree = ast.parse((REPO / "setup.py").read_text())
    call = next(n for n in ast.walk(tree) if isinstance(n, ast.Call) and getattr(n.func, "id", "") == "setup")
    eps = ast.literal_eval(next(kw.value for kw in call.keywords if kw.arg == "entry_points"))
    listed = dict(line.replace(" ", "").split("=") for line in eps[controllers.GROUP])
    for cls in controllers.BUILT_IN:
        module, attr = listed[cls.name].split(":")
        assert getattr(importlib.import_module(module), attr) is cls


# --- in the engine: scenarios name these laws and their parameters ---------------------------------------
def _run(model: str, count: int, length: float, duration: float, extra=()):
    s = load_scenario(
        CONFIG / "ring_ovm.yaml",
        [
            f"model={model}",
            f"vehicles.count={count}",
            f"road.length={length}",
            f"initial.headway={length / count}",
            f"simulation.duration={duration}",
            *extra,
        ],
    )
    r = simulate(s)
    return r.position[:, 0, :], r.velocity[:, 0, :], r.acceleration[:, 0, :]


def test_ploeg_on_the_ring_follows_the_recurrence_in_the_engine():
    x, v, u = _run("{type: cacc_ploeg, h: 0.5, kp: 0.2, kd: 0.7}", 6, 132.0, 4.0)
    # ideal dynamics: the command is the applied acceleration, which is also what the broadcast carries
    prev_u = np.zeros(6)
    for j in range(x.shape[0]):
        xp = np.append(x[j, 1:], x[j, 0] + 132.0)
        s = xp - x[j] - 5.0
        vp, up = np.roll(v[j], -1), np.roll(prev_u, -1)
        want = prev_u + 0.1 / 0.5 * (-prev_u + 0.2 * (s - 2.0 - 0.5 * v[j]) + 0.7 * (vp - v[j] - 0.5 * prev_u) + up)
        np.testing.assert_allclose(u[j], want, rtol=0, atol=1e-12)
        prev_u = u[j]
    assert np.abs(u).max() > 0.5  # it did something


def test_path_on_the_ring_uses_the_leader_and_its_closure_in_the_engine():
    x, v, u = _run("{type: cacc_path}", 5, 110.0, 3.0)
    prev_u = np.zeros(5)
    for j in range(x.shape[0]):
        xp = np.append(x[j, 1:], x[j, 0] + 110.0)
        eps = 5.0 - (xp - x[j] - 5.0)
        vp, up = np.roll(v[j], -1), np.roll(prev_u, -1)
        vl, ul = np.full(5, v[j, -1]), np.full(5, prev_u[-1])
        vl[-1], ul[-1] = v[j, 0], prev_u[0]  # the ring leader's leader is vehicle 1
        # a3 = -0.3, a4 = -0.1, a5 = -0.04 (xi = 1)
        want = 0.5 * up + 0.5 * ul - 0.3 * (v[j] - vp) - 0.1 * (v[j] - vl) - 0.04 * eps
        np.testing.assert_allclose(u[j], want, rtol=0, atol=1e-12)
        prev_u = u[j]
    assert np.abs(u).max() > 0.5


def test_idm_ring_forms_a_stop_and_go_wave():
    # Sugiyama's ring as FLOW sets it up: 22 vehicles on 230 m, IDM with T = 1 s; a 1 m jitter grows
    x, v, _ = _run(
        "{type: idm, T: 1.0}",
        22,
        230.0,
        300.0,
        ["initial.perturbation.position=[0.0,1.0]", "initial.perturbation.velocity=[0.0,0.0]"],
    )
    early, late = v[100].std(), v[-1].std()
    assert early < 0.1 and late > 2.0  # the wave grew thirtyfold
    assert v.min() == 0.0  # some vehicles come to a stop (and never reverse)
    gaps = np.concatenate([np.diff(x, axis=1), (x[:, :1] + 230.0 - x[:, -1:])], axis=1) - 5.0
    assert gaps.min() > 1.0  # stop and go, no collision


# --- on the ROS graph: the vehicle nodes run the same laws, bit for bit ------------------------------------
@pytest.mark.parametrize(
    "model", ["{type: idm, T: 1.0, delta: 3.5}", "{type: acc, h: 0.9}", "{type: follower_stopper, v_des: 6.0}"]
)
def test_predecessor_laws_are_bit_for_bit_equal_on_both_backends(model, tmp_path):
    # (the CACCs, with lag, delay and loss: test_ros_field_controllers.py)
    sets = [f"model={model}", "simulation.duration=20", "vehicles.count=8", "road.length=84", "initial.headway=10.5"]
    args = [a for s in sets for a in ("--set", s)]
    a, b = tmp_path / "inprocess", tmp_path / "ros"
    got = platoon_cli("run", str(CONFIG / "ring_ovm.yaml"), *args, "--backend", "inprocess", "--out", str(a))
    assert got.returncode == 0, got.stderr
    got = platoon_cli(
        "run",
        str(CONFIG / "ring_ovm.yaml"),
        *args,
        "--vehicles-per-process",
        "4",
        "--out",
        str(b),
        "--no-progress",
        timeout=300,
    )
    assert got.returncode == 0, got.stderr
    ra, rb = bag.read_run(a), bag.read_run(b)
    assert ra.complete and rb.complete and ra.position.shape == (201, 8)
    for name in ("position", "velocity", "acceleration"):
        assert getattr(ra, name).tobytes() == getattr(rb, name).tobytes(), name
    assert np.abs(ra.acceleration).max() > 0.1  # the law acted


def test_a_built_in_law_is_resolved_without_reading_the_entry_points():
    # the entry points are read only to list the controllers or to find one that is not built in:
    # every world and vehicle process loads its scenario at start-up, and reading them costs ~55 ms
    from platoon_ros.scenario import load_scenario

    controllers.registry.cache_clear()
    for law, where in (
        ("povm", CONFIG / "ring_povm.yaml"),
        ("cacc_ploeg", CONFIG / "experiments" / "open_cacc_ploeg.yaml"),
    ):
        s = load_scenario(str(where))
        assert s.model.type == law and controllers.get(law).name == law
    assert controllers.registry.cache_info().misses == 0
    with pytest.raises(Exception, match=r"model.type = 'nope': must be one of ovm, povm, tovm, fovm, idm"):
        load_scenario(str(CONFIG / "ring_povm.yaml"), ["model.type=nope"])
    assert controllers.registry.cache_info().misses == 1
