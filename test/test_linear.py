"""model.linear: stability of any controller by numerical linearisation.

Oracles: model.stability / string_stability (the paper laws' hand-built terms), closed forms
(Fourier modes of a homogeneous ring, V'-based Jacobian entries, Bando's and FVDM's criteria),
the Fleet (the engine's Observation assembly, bit for bit) and the engine itself (its deviations
follow the one-step map exactly where V is linear).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import pytest

from platoon_ros.errors import InputError
from platoon_ros.model import controllers, linear
from platoon_ros.model import linear_string as ls
from platoon_ros.model import stability as st
from platoon_ros.model import string_stability as ss
from platoon_ros.model.controllers.base import Controller, Input, Observation, Param, Params
from platoon_ros.model.fleet import Fleet
from platoon_ros.model.kernel import StepKernel, run_batch
from platoon_ros.model.optimal_velocity import CosineOV, TriangularOV
from platoon_ros.model.platoon import Platoon as ScenarioPlatoon
from platoon_ros.model.spec import Leader
from platoon_ros.scenario import resolve

COSINE = CosineOV(7.0, 37.0, 20.0)  # the paper's ring V: V(22) = 10, V'(22) = pi / 3
VP = math.pi / 3
V_I = TriangularOV(30.0, 5.0 / 37.0, 5.0 / 7.0, 5.0)  # the open road's: V_I(22) = 15, V_I' = 1 on (7, 37)
DT = 0.1


def params(model: str, a: float, b: float) -> dict[str, float]:
    return {"a": a} if model in ("ovm", "povm") else {"a": a, "b": b}


def ring(model: str, a: float, b: float, n: int = 12, L: float = 264.0, **kw) -> linear.Analysis:
    return linear.analyse(controllers.get(model), params(model, a, b), COSINE, n, L, DT, **kw)


def road(model: str, a: float, b: float = 0.0, n: int = 10, **kw) -> linear.Analysis:
    return linear.analyse(controllers.get(model), params(model, a, b), V_I, n, None, DT, leader_velocity=15.0, **kw)


# --------------------------------------------------------------------------- laws none of the code knows


class FVDM(Controller):
    """Jiang, Wu, Zhu (2001): a [V(dx) - v] + lam (v_{i+1} - v_i); long-wave stable iff V'(h) < a/2 + lam."""

    name = "fvdm_test"
    params = (Param("a", 1.0, 0.0), Param("b", 0.3, 0.0))  # b is lambda (the engine passes a and b)
    inputs = (Input("predecessor", ("position", "velocity")),)

    def acceleration(self, k: Params, obs: Observation) -> Any:
        u = obs.V(obs.predecessor.position - obs.position)
        u -= obs.velocity
        u *= k["a"]
        return u + k["b"] * (obs.predecessor.velocity - obs.velocity)


class AccelerationFeedForward(Controller):
    """OVM plus b times the predecessor's broadcast acceleration (what a CACC adds)."""

    name = "ovm_aff_test"
    params = (Param("a", 1.0, 0.0), Param("b", 0.4, 0.0, 0.9))
    inputs = (Input("predecessor", ("position", "acceleration")),)

    def acceleration(self, k: Params, obs: Observation) -> Any:
        u = obs.V(obs.predecessor.position - obs.position)
        u -= obs.velocity
        u *= k["a"]
        return u + k["b"] * obs.predecessor.acceleration


class Anchored(Controller):
    """OVM pulled toward the absolute position 0: not translation invariant (no zero mode to remove)."""

    name = "anchored_test"
    params = (Param("a", 1.0, 0.0),)
    inputs = (Input("predecessor", ("position",)),)

    def acceleration(self, k: Params, obs: Observation) -> Any:
        u = obs.V(obs.predecessor.position - obs.position)
        u -= obs.velocity
        u *= k["a"]
        return u - 1e-3 * (obs.position - 132.0)


def homogeneous_ring_max_real(kp: float, kv_pred: float, kv_own: float, n: int) -> float:
    """Closed form: a_i = kp (y_{i+1} - y_i) + kv_pred v_{i+1} + kv_own v_i on a ring, Fourier mode
    y_i = e^{i theta i}: lambda^2 - (kv_own + kv_pred e^{i theta}) lambda - kp (e^{i theta} - 1) = 0."""
    worst = -math.inf
    for j in range(1, n):
        e = np.exp(2j * math.pi * j / n)
        worst = max(worst, float(np.roots([1.0, -(kv_own + kv_pred * e), -kp * (e - 1.0)]).real.max()))
    return worst


def homogeneous_ring_rho(kp: float, kv_pred: float, kv_own: float, n: int, dt: float) -> float:
    """Closed form of the engine's step per Fourier mode: a = kp (e - 1) y + (kv_own + kv_pred e) w,
    w' = w + dt a, y' = y + dt w + dt^2 a / 2 (a 2 x 2 map per mode)."""
    worst = 0.0
    for j in range(1, n):
        e = np.exp(2j * math.pi * j / n)
        p, q = kp * (e - 1.0), kv_own + kv_pred * e
        M = np.array([[1 + 0.5 * dt * dt * p, dt + 0.5 * dt * dt * q], [dt * p, 1 + dt * q]])
        worst = max(worst, float(np.abs(np.linalg.eigvals(M)).max()))
    return worst


# --------------------------------------------------------------------------- OVM on the paper's ring


@pytest.mark.parametrize(
    "a, readme_re, readme_rho",
    [(0.4, 0.1398, 1.01473), (0.8, 0.1057, 1.01171), (1.6, 0.0218, 1.00240), (2.4, -0.0220, 0.99789)],
)
def test_ovm_paper_ring_equals_closed_form(a, readme_re, readme_rho):
    r = ring("ovm", a, 0.0)
    assert r.equilibrium.velocity == pytest.approx(10.0, abs=1e-12)  # V(22)
    assert np.allclose(r.equilibrium.headway, 22.0, atol=1e-12)
    assert r.zero_mode_deflated and r.eigenvalues.size == 23 and r.discrete_eigenvalues.size == 23
    assert r.max_real == pytest.approx(st.ring_max_real_part("ovm", a, 0.0, 12, VP), abs=1e-8)
    assert r.spectral_radius == pytest.approx(st.ring_spectral_radius("ovm", a, 0.0, 12, VP, DT), abs=1e-9)
    lin = st.linearise_about(st.platoon_terms("ovm", a, 0.0, 12, True, 264.0), COSINE, ring_length=264.0)
    assert r.max_real == pytest.approx(st.eigenvalues(lin).real.max(), abs=1e-8)
    assert r.max_real == pytest.approx(homogeneous_ring_max_real(a * VP, 0.0, -a, 12), abs=1e-8)
    assert r.spectral_radius == pytest.approx(homogeneous_ring_rho(a * VP, 0.0, -a, 12, DT), abs=1e-9)
    assert round(r.max_real, 4) == readme_re and round(r.spectral_radius, 5) == readme_rho
    assert r.verdict == r.discrete_verdict == ("stable" if a > 2 * VP else "unstable")  # Theorem 3.1


def test_jacobian_entries_equal_the_closed_forms():
    """T-OVM on the ring: d a_i/d x_{i+1} = a V', d a_i/d x_N = b V'/(N - i), d a_i/d v_i = -(a + b);
    the ring leader (OVM with a + b on x_1 + L): (a + b) V'. Nothing else."""
    a, b, n = 0.8, 0.4, 12
    J = ring("tovm", a, b).jacobian
    expect = np.zeros((n, n))
    for i in range(n - 1):  # followers, index i = vehicle i + 1
        expect[i, i + 1] += a * VP
        expect[i, n - 1] += b * VP / (n - 1 - i)
    expect[n - 1, 0] = (a + b) * VP
    assert np.max(np.abs(J.delivered["position"] - expect)) < 1e-9
    assert np.max(np.abs(J.own_position + expect.sum(axis=1))) < 1e-9
    assert np.max(np.abs(J.own_velocity + (a + b))) < 1e-9
    assert not J.delivered["velocity"].any() and not J.delivered["acceleration"].any()


def test_jacobian_open_road_second_ahead_extrapolation():
    """F-OVM, vehicle N-1 sees x_N + (x_N - x_{N-1}) two ahead: b V'((2 x_N - 2 x_{N-1}) / 2) / 2 counts
    twice on x_N and once (negatively) on itself."""
    a, b, n = 1.2, 0.4, 10
    J = road("fovm", a, b, n).jacobian
    i = n - 2
    assert J.delivered["position"][i, n - 1] == pytest.approx(a + 2 * b / 2, abs=1e-9)  # V_I' = 1
    assert J.own_position[i] == pytest.approx(-a - 2 * b / 2, abs=1e-9)
    assert J.delivered["position"][0, 2] == pytest.approx(b / 2, abs=1e-9)


@pytest.mark.parametrize("scale, stable", [(1.01, True), (0.99, False)])
def test_bando_criterion_decides_large_rings(scale, stable):
    """N = 100: stable iff a > 2 V'(h), up to the finite ring's cos^2(pi / N) (1 - 1e-3)."""
    n = 100
    a = 2 * VP * scale
    r = ring("ovm", a, 0.0, n=n, L=22.0 * n)
    assert (r.verdict == "stable") == stable and (r.discrete_verdict == "stable") == stable
    assert r.max_real == pytest.approx(homogeneous_ring_max_real(a * VP, 0.0, -a, n), abs=1e-8)


# --------------------------------------------------------------------------- P-OVM, T-OVM, F-OVM: the README's table

TABLE = [
    ("povm", 0.4, 0.0, -0.2000),
    ("povm", 0.8, 0.0, -0.1239),
    ("povm", 1.6, 0.0, -0.1127),
    ("povm", 2.4, 0.0, -0.1097),
    ("tovm", 0.5, 0.1, 0.0920),
    ("tovm", 0.1, 0.5, -0.1094),
    ("tovm", 1.0, 0.2, 0.0138),
    ("tovm", 0.6, 0.6, -0.0713),
    ("tovm", 0.8, 0.4, -0.0270),
    ("tovm", 0.2, 0.4, -0.0503),
    ("fovm", 0.8, 0.4, 0.0165),
    ("fovm", 0.2, 0.4, 0.0511),
]


@pytest.mark.parametrize("model, a, b, readme", TABLE)
def test_readme_table(model, a, b, readme):
    r = ring(model, a, b)
    assert r.max_real == pytest.approx(st.ring_max_real_part(model, a, b, 12, VP), abs=1e-8)
    assert r.spectral_radius == pytest.approx(st.ring_spectral_radius(model, a, b, 12, VP, DT), abs=1e-9)
    assert round(r.max_real, 4) == readme
    assert r.verdict == ("stable" if readme < 0 else "unstable")
    assert r.discrete_verdict == r.verdict


def test_tovm_0p8_0p4_is_stable_at_12_although_theorem_3_3_says_not():
    r = ring("tovm", 0.8, 0.4)
    assert r.verdict == "stable" and r.spectral_radius < 1.0
    assert not st.ring_criterion("tovm", 0.8, 0.4, VP).stable


# --------------------------------------------------------------------------- delays: the augmented one-step map


@pytest.mark.parametrize(
    "model, a, b, delay",
    [
        ("povm", 0.8, 0.0, {"leader": 0.5}),  # d = 5 steps on the leader link
        ("tovm", 0.5, 0.2, {"leader": 0.5, "predecessor": 0.3}),
        ("fovm", 0.8, 0.4, {"predecessor": 0.2}),
    ],
)
def test_delayed_ring_equals_stability_one_step_map(model, a, b, delay):
    r = ring(model, a, b, delay=delay)
    lin = st.linearise_about(st.platoon_terms(model, a, b, 12, True, 264.0), COSINE, delay, ring_length=264.0)
    assert np.max(np.abs(r.equilibrium.position - lin.equilibrium.position)) < 1e-9
    assert r.equilibrium.velocity == pytest.approx(lin.equilibrium.velocity, abs=1e-12)
    P, hist = st.one_step_map(lin, DT)
    mine, _ = linear.one_step_map(r.model)
    assert mine.shape == P.shape  # the same delay lines
    assert r.zero_mode_deflated
    assert r.spectral_radius == pytest.approx(st.spectral_radius(lin, DT), abs=1e-9)


def test_povm_leader_delay_equilibrium_closed_form():
    """P-OVM, leader delay tau: every follower perceives the same gap H with N H + V(H) tau = L (README)."""
    from scipy.optimize import brentq

    tau, n, L = 0.5, 12, 264.0
    eq = ring("povm", 0.8, 0.0, delay={"leader": tau}).equilibrium
    H = brentq(lambda h: n * h + float(COSINE(h)) * tau - L, 7.0, 37.0, xtol=1e-14)
    assert eq.velocity == pytest.approx(float(COSINE(H)), abs=1e-10)
    assert eq.headway[-2] == pytest.approx(H + eq.velocity * tau, abs=1e-9)  # vehicle N-1


# --------------------------------------------------------------------------- the Fleet's assembly, the engine


@pytest.mark.parametrize("model", ["ovm", "povm", "tovm", "fovm"])
@pytest.mark.parametrize("ring_length", [264.0, None])
def test_assembly_gives_the_fleets_bits(model, ring_length):
    n, runs = 12, 3
    p = ScenarioPlatoon(model, 0.8, 0.4, n, 5.0, ring_length, COSINE, DT, 10, Leader("sinusoid", v0=10.0))
    rng = np.random.default_rng(5)
    x = 22.0 * np.arange(1, n + 1) + rng.uniform(-3, 3, (runs, n))
    v = 10.0 + rng.uniform(-2, 2, (runs, n))
    delivered = {"position": x - rng.uniform(0, 2, (runs, n)), "velocity": v + 0.1, "acceleration": np.zeros((runs, n))}
    out = np.empty((runs, n))
    fleet = Fleet(p, params(model, 0.8, 0.4), runs)
    fleet.commands(x, v, delivered, None, np.full(runs, 10.0), out)
    pl = linear.Assembly(controllers.get(model), params(model, 0.8, 0.4), COSINE, n, ring_length, DT)
    mine = pl.accelerations(x, v, pl.assemble(x, delivered))
    cols = slice(None) if ring_length else slice(0, n - 1)  # the open-road leader is prescribed
    assert np.array_equal(mine[:, cols], out[:, cols])


def _engine_follows_map(law: Controller, k: dict, delay: dict, monkeypatch) -> float:
    """Drive the real step kernel and channel with the Fleet running ``law`` on a ring where V_I is
    linear; return the largest gap between its positions and the one-step map's prediction."""
    n, L = 5, 110.0
    s = resolve(
        {
            "name": "t",
            "road": {"type": "ring", "length": L},
            "vehicles": {"count": n},
            "model": {"type": "ovm", "a": k["a"]},
            "optimal_velocity": {"type": "triangular"},
            "initial": {"perturbation": {"position": [0.0, 0.5], "velocity": [0.0, 0.5], "seed": 4}},
            "simulation": {"dt": DT, "duration": 15.0},
            "network": {
                "leader": {"delay": delay.get("leader", 0.0)},
                "predecessor": {"delay": delay.get("predecessor", 0.0)},
            },
        }
    )
    monkeypatch.setitem(controllers.registry(), law.name, type(law))
    kernel = StepKernel(s)
    p = dataclasses.replace(kernel.p, model=law.name)
    run_batch(kernel, Fleet(p, k, 1))
    lm = linear.linearise(law, k, p.V, n, L, DT, delay)
    eq = lm.equilibrium
    P, _ = linear.one_step_map(lm)
    x0, v0 = kernel.position[0, 0], kernel.velocity[0, 0]
    y0, w0 = x0 - eq.position, v0 - eq.velocity
    # the state's history blocks as the channel starts them: y(-l) = y(0) - l dt w(0), w(-l) = w(0), a = 0
    J = lm.jacobian
    parts = [y0, w0]
    d = lm.delay_steps
    for f, lag in (("position", d), ("velocity", d), ("acceleration", d + 1)):
        used = np.nonzero(np.any(J.delivered[f] != 0, axis=0) & (lag > 0))[0]
        for ell in range(1, int(lag[used].max()) + 1 if used.size else 1):
            parts.append(
                {"position": y0[used] - ell * DT * w0[used], "velocity": w0[used], "acceleration": np.zeros(used.size)}[
                    f
                ]
            )
    z = np.concatenate(parts)
    assert z.size == P.shape[0]
    worst = 0.0
    for j in range(kernel.position.shape[0]):
        worst = max(worst, float(np.max(np.abs(kernel.position[j, 0] - (eq.position + eq.velocity * j * DT + z[:n])))))
        z = P @ z
    return worst


@pytest.mark.parametrize(
    "law, k, delay",
    [
        (FVDM(), {"a": 1.0, "b": 0.3}, {"leader": 0.3, "predecessor": 0.2}),
        (AccelerationFeedForward(), {"a": 1.0, "b": 0.4}, {"predecessor": 0.2}),
        (AccelerationFeedForward(), {"a": 1.0, "b": 0.4}, {}),
    ],
)
def test_engine_follows_the_one_step_map_of_a_users_law(law, k, delay, monkeypatch):
    """Velocity and acceleration broadcasts, delayed: the engine's deviations are P^j z0 (V_I linear)."""
    assert _engine_follows_map(law, k, delay, monkeypatch) < 1e-9


# --------------------------------------------------------------------------- a law none of the code knows: FVDM


@pytest.mark.parametrize("scale, stable", [(1.02, True), (0.98, False)])
def test_fvdm_criterion_flips_on_a_large_ring(scale, stable):
    """Long-wave: stable iff V'(h) < a/2 + lam; here a = 2 (V' - lam) scale at h = 22 (V' = pi/3)."""
    n, lam = 100, 0.3
    a = 2 * (VP - lam) * scale
    r = linear.analyse(FVDM(), {"a": a, "b": lam}, COSINE, n, 22.0 * n, DT)
    assert (r.verdict == "stable") == stable
    assert r.equilibrium.velocity == pytest.approx(10.0, abs=1e-12)
    assert r.max_real == pytest.approx(homogeneous_ring_max_real(a * VP, lam, -a - lam, n), abs=1e-8)
    assert r.spectral_radius == pytest.approx(homogeneous_ring_rho(a * VP, lam, -a - lam, n, DT), abs=1e-9)
    J = r.jacobian
    assert np.allclose(np.diag(np.roll(J.delivered["velocity"], -1, axis=1)), lam, atol=1e-9)


def test_law_without_translation_invariance_keeps_every_mode():
    r = linear.analyse(Anchored(), {"a": 1.0}, COSINE, 12, 264.0, DT)
    assert not r.zero_mode_deflated and r.eigenvalues.size == 24
    assert np.min(np.abs(r.eigenvalues)) > 1e-4  # the anchor moves the would-be zero mode off 0


# --------------------------------------------------------------------------- string stability, open road

OMEGA = np.linspace(0.01, 4.0, 400)


@pytest.mark.parametrize(
    "model, a, b, delay",
    [
        ("ovm", 1.2, 0.0, None),
        ("povm", 1.2, 0.0, None),
        ("tovm", 1.2, 0.4, {"leader": 0.5}),
        ("fovm", 1.2, 0.4, {"leader": 0.5, "predecessor": 0.3}),
    ],
)
def test_headway_responses_equal_string_stability(model, a, b, delay):
    r = road(model, a, b, delay=delay, string=False)
    lin = st.linearise_about(st.platoon_terms(model, a, b, 10, False), V_I, delay, leader_velocity=15.0)
    assert np.max(np.abs(r.equilibrium.position - lin.equilibrium.position)) < 1e-9
    for dt in (None, DT):
        Y = ls.position_response(r.model, OMEGA, discrete=dt is not None)
        ref = ss.headway_response(lin, OMEGA, dt)
        assert np.max(np.abs((Y[:, 1:] - Y[:, :-1]) - ref)) < 1e-7 * np.max(np.abs(ref))


def test_ovm_string_stability_readme():
    """OVM, V_I' = 1: a = 1.2 string unstable (max |G| 2.22 at 0.74 rad/s discrete, 2.01 continuous), a = 2.4 stable."""
    r = road("ovm", 1.2)
    d, c = r.string["discrete"].head_to_tail, r.string["continuous"].head_to_tail
    assert round(d.value, 2) == 2.22 and round(d.omega, 2) == 0.74 and not d.stable
    assert round(c.value, 2) == 2.01 and not c.stable
    fine = np.linspace(0.6, 0.9, 30001)
    lin = st.linearise_about(st.platoon_terms("ovm", 1.2, 0.0, 10, False), V_I, leader_velocity=15.0)
    assert d.value == pytest.approx(ss.head_to_tail(lin, fine, DT).max(), abs=1e-7)
    # predecessor to follower in closed form: a V' / (s^2 + a s + a V'), peak sqrt(.) at omega^2 = aV' - a^2/2
    w2 = 1.2 - 1.2**2 / 2
    peak = 1.2 / math.sqrt((1.2 - w2) ** 2 + 1.2**2 * w2)
    assert r.string["continuous"].predecessor.value == pytest.approx(peak, abs=1e-8)
    assert r.string["continuous"].predecessor.omega == pytest.approx(math.sqrt(w2), abs=1e-4)
    stable = road("ovm", 2.4)
    assert stable.string["discrete"].stable and stable.string["continuous"].stable
    assert stable.string["continuous"].predecessor.stable  # a^2 >= 2 a V': no peak above 1


def test_povm_string_stable():
    r = road("povm", 1.2)
    assert r.string["discrete"].stable and r.string["continuous"].stable
    assert r.verdict == "stable" and r.discrete_verdict == "stable" and not r.zero_mode_deflated
    J = r.jacobian  # P-OVM reads only the leader: a V'/(N - i) on x_N; the prescribed leader's row is 0
    assert np.allclose(J.delivered["position"][:-1, -1], 1.2 / (9 - np.arange(9)), atol=1e-9)
    assert not J.delivered["position"][:, :-1].any() and not J.delivered["position"][-1].any()


# --------------------------------------------------------------------------- lag, bad input


def test_actuator_lag_continuous_closed_form():
    """OVM ring with lag T: per mode T lambda^3 + lambda^2 + a lambda - a V'(e - 1) = 0."""
    T, a, n = 0.5, 2.4, 12
    r = ring("ovm", a, 0.0, lag_tau=T)
    worst = max(
        float(np.roots([T, 1.0, a, -a * VP * (np.exp(2j * math.pi * j / n) - 1.0)]).real.max()) for j in range(1, n)
    )
    assert r.max_real == pytest.approx(worst, abs=1e-8) and r.eigenvalues.size == 3 * n - 1
    assert r.spectral_radius is None and r.discrete_verdict is None
    assert ring("ovm", a, 0.0).verdict == "stable" and r.verdict == "unstable"  # the lag destabilises


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"params": {"a": -1.0}}, "parameter a = -1.0: must be in (0, inf]"),
        ({"params": {"c": 1.0}}, "unknown parameter 'c'"),
        ({"delay": {"leeder": 0.5}}, "delay link 'leeder'"),
        ({"delay": {"leader": -0.5}}, "delay['leader'] = -0.5"),
        ({"delay": {"leader": math.nan}}, "delay['leader'] = nan"),
        ({"count": 1}, "count = 1"),
        ({"dt": 0.0}, "dt = 0.0"),
        ({"lag_tau": -1.0}, "lag_tau = -1.0"),
        ({"ring_length": None}, "leader_velocity"),
        ({"ring_length": None, "leader_velocity": 40.0}, "no gap of vehicle 9 behind a leader at 40 m/s"),
        ({"ring_length": "264"}, "ring_length = '264'"),
        ({"ring_length": None, "leader_velocity": math.inf}, "leader_velocity = inf"),
        ({"vehicle_length": -1.0}, "vehicle_length = -1.0"),
    ],
)
def test_bad_input_is_one_line(kwargs, message):
    args = {
        "controller": controllers.get("ovm"),
        "params": {"a": 1.0},
        "V": V_I,
        "count": 10,
        "ring_length": 220.0,
        "dt": DT,
    } | kwargs
    with pytest.raises(InputError) as err:
        linear.analyse(**args)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_no_equilibrium_is_an_equilibrium_error():
    with pytest.raises(linear.EquilibriumError):
        linear.analyse(controllers.get("ovm"), {"a": 1.0}, V_I, 10, None, DT, leader_velocity=40.0)


@pytest.mark.parametrize(
    "law, k, delay",
    [
        (FVDM(), {"a": 1.0, "b": 0.3}, {"leader": 0.3, "predecessor": 0.2}),
        (AccelerationFeedForward(), {"a": 1.0, "b": 0.4}, {"leader": 0.2, "predecessor": 0.1}),
    ],
)
def test_engine_open_road_follows_the_discrete_response(law, k, delay, monkeypatch):
    """The leader's v0 + A sin(omega t) on the real kernel and channel, the Fleet running a user's law:
    after the transient every headway is h* + A Im(H e^{i omega t}), H from ``position_response``."""
    n, A, period = 6, 1.0, 10.0
    s = resolve(
        {
            "name": "t",
            "road": {"type": "open"},
            "vehicles": {"count": n},
            "model": {"type": "ovm", "a": k["a"]},
            "optimal_velocity": {"type": "triangular"},
            "leader": {"type": "sinusoid", "v0": 15.0, "amplitude": A, "period": period},
            "initial": {"headway": 22.0},
            "simulation": {"dt": DT, "duration": 80.0},
            "network": {"leader": {"delay": delay["leader"]}, "predecessor": {"delay": delay["predecessor"]}},
        }
    )
    monkeypatch.setitem(controllers.registry(), law.name, type(law))
    kernel = StepKernel(s)
    run_batch(kernel, Fleet(dataclasses.replace(kernel.p, model=law.name), k, 1))
    r = linear.analyse(law, k, kernel.p.V, n, None, DT, delay, leader_velocity=15.0)
    assert r.verdict == "stable"
    Y = ls.position_response(r.model, 2 * math.pi / period, discrete=True)[0]
    t = np.arange(kernel.position.shape[0]) * DT
    predicted = r.equilibrium.headway[:-1] + A * np.imag(
        (Y[1:] - Y[:-1])[None, :] * np.exp(2j * math.pi * t[:, None] / period)
    )
    h = np.diff(kernel.position[:, 0], axis=1)
    late = t >= 60.0
    assert np.max(np.abs(h[late] - predicted[late])) < 1e-6


@pytest.mark.parametrize("name", sorted(controllers.registry()))
def test_every_registered_law_gives_a_json_report(name):
    """What ``platoon stability --json`` will print for each registered law (ring and open road)."""
    import json

    law = controllers.get(name)
    if law.memory or any("command" in i.fields for i in law.inputs):  # (the CACCs) refused in one line
        with pytest.raises(InputError, match=rf"^{name}: a law with memory or that reads a broadcast command"):
            linear.analyse(law, {}, COSINE, 12, 264.0, DT)
        return
    for r in (
        linear.analyse(law, {}, COSINE, 12, 264.0, DT),
        linear.analyse(law, {}, V_I, 10, None, DT, {"leader": 0.2}, leader_velocity=15.0),
    ):
        out = json.loads(json.dumps(r.as_dict(), allow_nan=False))
        assert out["law"] == name and out["continuous"]["verdict"] in ("stable", "unstable", "neutral")
        assert out["discrete"]["verdict"] in ("stable", "unstable", "neutral")
        assert out["equilibrium"]["residual"] < 1e-9
        assert (out["string"] is None) == out["ring"]
