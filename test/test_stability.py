"""Stability analysis: the paper's claims, engine agreement, delays, safe delay, string stability."""

from __future__ import annotations

import math

import numpy as np
import paper_laws as control
import pytest
from conftest import PAPER

from platoon_ros import engine
from platoon_ros.model import delay as dl
from platoon_ros.model import stability as st
from platoon_ros.model import string_stability as ss
from platoon_ros.model.optimal_velocity import CosineOV
from platoon_ros.model.platoon import Platoon, headways
from platoon_ros.scenario import load_scenario, resolve

VP = math.pi / 3  # the paper's V'(22)
COSINE = CosineOV(7.0, 37.0, 20.0)
RING = {"ring_length": 264.0}
BOTH = ("leader", "predecessor")


# --------------------------------------------------------------------------- the paper's claims (N = 12)


@pytest.mark.parametrize("a, stable", [(0.4, False), (0.8, False), (1.6, False), (2.4, True)])
def test_sim1_1_ovm(a, stable):
    assert (st.ring_max_real_part("ovm", a, 0.0, 12, VP) < 0) == stable
    assert (st.ring_spectral_radius("ovm", a, 0.0, 12, VP, 0.1) < 1) == stable
    assert st.ring_criterion("ovm", a, 0.0, VP).stable == stable  # Theorem 3.1 agrees at N = 12


@pytest.mark.parametrize("a", [0.4, 0.8, 1.6, 2.4])
def test_sim1_1_povm_always_stable(a):
    assert st.ring_max_real_part("povm", a, 0.0, 12, VP) < 0
    assert st.ring_spectral_radius("povm", a, 0.0, 12, VP, 0.1) < 1


def test_povm_spectrum_contains_the_papers_roots():
    """Theorem 3.2's proof: lambda^2 + a lambda + a V' N/(N-1) = 0, and each follower's own pair."""
    a, n = 0.8, 12
    ev = st.ring_spectrum("povm", a, 0.0, n, VP)
    expected = list(np.roots([1.0, a, a * VP * n / (n - 1)]))
    for i in range(2, n):
        expected += list(np.roots([1.0, a, a * VP / (n - i)]))
    for lam in expected:
        assert np.min(np.abs(ev - lam)) < 1e-6


@pytest.mark.parametrize("a, b, stable", [(0.5, 0.1, False), (0.1, 0.5, True), (1.0, 0.2, False), (0.6, 0.6, True)])
def test_sim1_2_tovm_matches_theorem_3_3(a, b, stable):
    assert (st.ring_max_real_part("tovm", a, b, 12, VP) < 0) == stable
    assert st.ring_criterion("tovm", a, b, VP).stable == stable


@pytest.mark.parametrize("a, b", [(0.8, 0.4), (0.2, 0.4)])
def test_sim1_3_tovm_stable_fovm_unstable(a, b):
    """The paper's claim holds at N = 12, although Theorem 3.3 (asymptotic) calls these T-OVM pairs unstable."""
    assert st.ring_max_real_part("tovm", a, b, 12, VP) < 0
    assert st.ring_spectral_radius("tovm", a, b, 12, VP, 0.1) < 1
    assert not st.ring_criterion("tovm", a, b, VP).stable  # (a+b)^2/a = 1.8 < 2.094
    assert st.ring_max_real_part("fovm", a, b, 12, VP) > 0
    assert not st.ring_criterion("fovm", a, b, VP).stable  # a + 2b < 2 V'


def test_tovm_criterion_is_the_large_n_limit():
    """At (0.8, 0.4) the finite ring is stable for small N and unstable for large N, as Theorem 3.3 says."""
    assert st.ring_max_real_part("tovm", 0.8, 0.4, 12, VP) < 0
    assert st.ring_max_real_part("tovm", 0.8, 0.4, 200, VP) > 0


# --------------------------------------------------------------------------- the Jacobian is the engine's law


def _numeric_ring_jacobian(model, a, b, n=12, L=264.0, eps=1e-6):
    """Central differences of the paper's laws (paper_laws) about the uniform equilibrium."""
    h = L / n
    x0 = h * np.arange(1, n + 1)
    v0 = np.full(n, float(COSINE(h)))

    def acc(x, v):
        to_leader = (n - np.arange(1, n)).astype(float)
        second = np.empty(n - 1)
        second[:-1] = x[2:]
        second[-1] = x[0] + L
        out = np.empty(n)
        out[:-1] = control.follower_acceleration(model, COSINE, a, b, x[:-1], v[:-1], x[1:], x[-1], second, to_leader)
        out[-1] = control.ring_leader_acceleration(model, COSINE, a, b, x[-1], v[-1], x[0] + L, x[1] + L)
        return out

    J = np.zeros((2 * n, 2 * n))
    J[:n, n:] = np.eye(n)
    for k in range(2 * n):
        dx, dv = np.zeros(n), np.zeros(n)
        (dx if k < n else dv)[k % n] = eps
        J[n:, k] = (acc(x0 + dx, v0 + dv) - acc(x0 - dx, v0 - dv)) / (2 * eps)
    return J


@pytest.mark.parametrize("model", control.MODELS)
def test_jacobian_equals_numeric_derivative_of_control_laws(model):
    J = st.ring_jacobians(model, 0.8, 0.4, 12, float(COSINE.derivative(22.0)))
    assert np.allclose(J, _numeric_ring_jacobian(model, 0.8, 0.4), atol=1e-7)


def test_zero_mode_is_removed_exactly():
    A = st.ring_jacobians("ovm", 2.4, 0.0, 12, VP)
    full = np.linalg.eigvals(A)
    reduced = st.ring_spectrum("ovm", 2.4, 0.0, 12, VP)
    assert reduced.size == full.size - 1
    assert np.min(np.abs(full)) < 1e-12 and np.min(np.abs(reduced)) > 1e-3
    for lam in reduced:
        assert np.min(np.abs(full - lam)) < 1e-8


def test_batched_equals_scalar():
    a = np.array([0.4, 1.0, 2.4])
    b = np.array([0.0, 0.3, 0.1])
    batch = st.ring_max_real_part("tovm", a, b, 12, VP)
    assert batch.shape == (3,)
    for k in range(3):
        assert batch[k] == pytest.approx(st.ring_max_real_part("tovm", float(a[k]), float(b[k]), 12, VP), abs=1e-12)


# --------------------------------------------------------------------------- growth rates against the engine


def _deviation_energy(result, eq, ring_length):
    h = headways(result.position[:, 0], ring_length)
    return ((h - eq.headway) ** 2).sum(axis=1) + ((result.velocity[:, 0] - eq.velocity) ** 2).sum(axis=1)


def _measured_rate(result, eq, ring_length, t0):
    E = _deviation_energy(result, eq, ring_length)
    j = result.time >= t0
    return np.polyfit(result.time[j], np.log(E[j]), 1)[0] / 2.0


GROWTH_CASES = [  # (file, duration, fit from, perturbation half-range, continuous within 10 %?)
    ("sim1_1_ovm_a0p4", 150, 60, 1e-10, True),
    ("sim1_1_ovm_a1p6", 400, 100, 1e-8, True),
    ("sim1_1_ovm_a2p4", 300, 50, 1e-3, True),
    ("sim1_1_povm_a0p8", 180, 100, 1e-1, True),
    ("sim1_2_tovm_a0p6_b0p6", 120, 30, 1e-3, True),
    ("sim1_3_tovm_a0p8_b0p4", 300, 50, 1e-3, True),
    ("sim1_3_fovm_a0p8_b0p4", 400, 100, 1e-8, False),  # Euler shifts this weak mode by 15.5 %
]


@pytest.mark.parametrize("name, duration, t0, eps, cont_ok", GROWTH_CASES)
def test_growth_rate_matches_prediction(name, duration, t0, eps, cont_ok):
    s = load_scenario(
        PAPER / f"{name}.yaml",
        [
            f"simulation.duration={duration}",
            f"initial.perturbation.position=[0.0, {eps:.3e}]",
            f"initial.perturbation.velocity=[0.0, {eps:.3e}]",
        ],
    )
    p = Platoon.from_scenario(s)
    lin = st.linearise_about(st.platoon_terms(p.model, p.a, p.b, 12, True, 264.0), p.V, **RING)
    discrete = math.log(st.spectral_radius(lin, p.dt)) / p.dt
    continuous = float(st.eigenvalues(lin).real.max())
    measured = _measured_rate(engine.simulate(s), lin.equilibrium, 264.0, t0)
    assert measured == pytest.approx(discrete, rel=0.02)
    assert (abs(measured / continuous - 1) < 0.10) == cont_ok


def test_engine_equals_one_step_map_with_delay_line():
    """Triangular V is linear on (7, 37): the engine's deviations are exactly P^j z0, delay line included."""
    n, d = 4, 3
    s = resolve(
        {
            "name": "t",
            "road": {"type": "ring", "length": 88.0},
            "vehicles": {"count": n},
            "model": {"type": "tovm", "a": 1.0, "b": 0.3},
            "optimal_velocity": {"type": "triangular"},
            "initial": {"perturbation": {"position": [0.0, 0.5], "velocity": [0.0, 0.5], "seed": 4}},
            "simulation": {"dt": 0.1, "duration": 20.0},
            "network": {"leader": {"delay": 0.1 * d}, "predecessor": {"delay": 0.1}},
        }
    )
    p = Platoon.from_scenario(s)
    lin = st.linearise_about(
        st.platoon_terms("tovm", 1.0, 0.3, n, True, 88.0),
        p.V,
        {"leader": 0.1 * d, "predecessor": 0.1},
        ring_length=88.0,
    )
    eq = lin.equilibrium
    P, hist = st.one_step_map(lin, 0.1)
    r = engine.simulate(s)
    y0 = r.position[0, 0] - eq.position
    w0 = r.velocity[0, 0] - eq.velocity
    senders = dl.delayed_senders(lin)
    # before any message arrives the channel extrapolates at constant velocity: y(-l) = y(0) - l dt w(0)
    z = np.concatenate([y0, w0] + [y0[senders] - k * 0.1 * w0[senders] for k in range(1, hist // len(senders) + 1)])
    worst = 0.0
    for j in range(r.time.size):
        expected = eq.position + eq.velocity * j * 0.1 + z[:n]
        worst = max(worst, float(np.max(np.abs(r.position[j, 0] - expected))))
        z = P @ z
    assert worst < 1e-9


# --------------------------------------------------------------------------- delay: roots and equilibria


def test_delayed_equilibrium_balances_every_law():
    terms = st.platoon_terms("tovm", 0.8, 0.4, 12, True, 264.0)
    eq = st.equilibrium(terms, COSINE, {"leader": 1.5}, **RING)
    assert np.nansum(eq.headway) == pytest.approx(264.0)
    assert np.ptp(eq.headway) > 1.0  # no longer uniform
    assert np.allclose(COSINE(eq.gap), eq.velocity, atol=1e-10)  # every term at V(g) = v
    assert eq.velocity < 10.0


def test_povm_leader_delay_equilibrium_in_closed_form():
    """P-OVM: all perceive the same gap H with N H + V(H) tau = L; vehicle N-1's headway is H + v tau."""
    tau = 2.0
    eq = st.equilibrium(st.platoon_terms("povm", 0.8, 0.0, 12, True, 264.0), COSINE, {"leader": tau}, **RING)
    H = eq.headway[0]
    assert 12 * H + float(COSINE(H)) * tau == pytest.approx(264.0)
    assert eq.headway[10] == pytest.approx(H + eq.velocity * tau)


def test_chebyshev_roots_are_refined_roots_and_converge():
    lin = st.linearise_about(st.platoon_terms("ovm", 2.4, 0.0, 12, True, 264.0), COSINE, {"predecessor": 0.7}, **RING)
    r10, r24 = dl.rightmost_roots(lin, M=10), dl.rightmost_roots(lin, M=20)
    assert r10.max_real_part == pytest.approx(r24.max_real_part, abs=1e-10)
    for lam in r24.roots[:4]:
        Delta, _ = dl.characteristic(lin, lam)
        assert abs(np.linalg.det(Delta)) < 1e-8 * max(1.0, abs(lam)) ** 24
    # the discrete map converges to the delay equation as dt -> 0 (d = tau / dt exact here)
    disc = math.log(st.spectral_radius(lin, 0.005)) / 0.005
    assert disc == pytest.approx(r24.max_real_part, rel=0.02)


def test_povm_stays_linearly_stable_under_every_leader_delay():
    """Sampled: a in [0.05, 4], tau up to 60 s, continuous; discrete (dt = 0.1) up to 20 s."""
    for a in (0.05, 0.2, 0.8, 2.4, 4.0):
        terms = st.platoon_terms("povm", a, 0.0, 12, True, 264.0)
        for tau in (0.3, 1.0, 3.0, 8.0, 20.0, 60.0):
            lin = st.linearise_about(terms, COSINE, {"leader": tau}, **RING)
            assert dl.rightmost_roots(lin).max_real_part < 0
            if tau > 20.0:
                continue
            assert st.spectral_radius(lin, 0.1) < 1


def _symmetric_ring(n, a, tau, dt, duration, eps=1e-4):
    """OVM ring with every link delayed alike: the delayed equilibrium stays uniform, so the uniform start
    differs from it only by a uniform velocity offset, and the engine sees the small-signal modes."""
    return resolve(
        {
            "name": "t",
            "road": {"type": "ring", "length": 22.0 * n},
            "vehicles": {"count": n},
            "model": {"type": "ovm", "a": a},
            "initial": {"perturbation": {"position": [0.0, eps], "velocity": [0.0, eps], "seed": 3}},
            "simulation": {"dt": dt, "duration": duration},
            "network": {lk: {"delay": float(tau)} for lk in BOTH},
        }
    )


def _engine_rate(n, a, tau, dt):
    s = _symmetric_ring(n, a, tau, dt, 300.0)
    eq = st.equilibrium(
        st.platoon_terms("ovm", a, 0.0, n, True, 22.0 * n), COSINE, {lk: tau for lk in BOTH}, ring_length=22.0 * n
    )
    return _measured_rate(engine.simulate(s), eq, 22.0 * n, 100.0)


def test_critical_delay_continuous_engine_decays_below_grows_above():
    terms = st.platoon_terms("ovm", 1.2, 0.0, 3, True, 66.0)
    crit = dl.critical_delay(terms, COSINE, BOTH, {"ring_length": 66.0}, tau_max=3.0)
    assert crit.finite and 0.9 < crit.value < 1.1
    dt = 0.01  # the continuous-time tau* is a property of the delay equation: check it where dt is small
    assert _engine_rate(3, 1.2, round(0.8 * crit.value / dt) * dt, dt) < 0
    assert _engine_rate(3, 1.2, round(1.25 * crit.value / dt) * dt, dt) > 0


def test_critical_delay_discrete_is_exact_on_the_engine():
    terms = st.platoon_terms("ovm", 1.2, 0.0, 3, True, 66.0)
    kw = {"ring_length": 66.0}
    crit = dl.discrete_critical_delay(terms, COSINE, BOTH, kw, 0.1)
    assert crit.steps == 8
    for steps in (round(0.8 * crit.steps), crit.steps - 1, crit.steps, round(1.25 * crit.steps)):
        lin = st.linearise_about(terms, COSINE, {lk: steps * 0.1 for lk in BOTH}, **kw)
        predicted = math.log(st.spectral_radius(lin, 0.1)) / 0.1
        measured = _engine_rate(3, 1.2, steps * 0.1, 0.1)
        assert (measured > 0) == (steps >= crit.steps)
        assert measured == pytest.approx(predicted, rel=0.02)


def test_critical_delay_leader_link_tovm_nonuniform_equilibrium():
    """T-OVM, N = 3, leader link: the run from the uniform start settles at 0.8 tau* and not at 1.25 tau*."""
    terms = st.platoon_terms("tovm", 0.5, 0.2, 3, True, 66.0)
    kw = {"ring_length": 66.0}
    crit = dl.critical_delay(terms, COSINE, "leader", kw, tau_max=3.0)
    assert crit.finite
    dt = 0.01
    ratios = []
    for fac in (0.8, 1.25):
        tau = round(fac * crit.value / dt) * dt
        s = resolve(
            {
                "name": "t",
                "road": {"type": "ring", "length": 66.0},
                "vehicles": {"count": 3},
                "model": {"type": "tovm", "a": 0.5, "b": 0.2},
                "initial": {"perturbation": {"position": [0.0, 0.01], "velocity": [0.0, 0.01], "seed": 3}},
                "simulation": {"dt": dt, "duration": 300.0},
                "network": {"leader": {"delay": tau}},
            }
        )
        eq = st.equilibrium(terms, COSINE, {"leader": tau}, **kw)
        E = _deviation_energy(engine.simulate(s), eq, 66.0)
        ratios.append(E[-1] / E[0])
    assert ratios[0] < 1e-2 and ratios[1] > 0.1


def test_no_critical_delay_on_the_papers_ring_for_povm():
    terms = st.platoon_terms("povm", 0.8, 0.0, 12, True, 264.0)
    for link in BOTH:
        assert not dl.critical_delay(terms, COSINE, link, RING, tau_max=5.0, scan=6).finite
        assert not dl.discrete_critical_delay(terms, COSINE, link, RING, 0.1, max_steps=10).finite


# --------------------------------------------------------------------------- safe delay


@pytest.mark.parametrize(
    "name, a, b", [("sim1_1_povm_a0p4", 0.4, 0.0), ("sim1_1_povm_a0p4", 0.2, 0.0), ("sim1_2_tovm_a0p1_b0p5", 0.05, 0.1)]
)
def test_safe_delay_no_collision_below_collision_above(name, a, b):
    from platoon_ros.safe_delay import safe_delay

    sens = [f"model.a={a}"] + ([f"model.b={b}"] if "tovm" in name else [])  # P-OVM has no b
    s = load_scenario(PAPER / f"{name}.yaml", sens)
    r = safe_delay(s, a, b, "leader", max_steps=300)
    steps = int(r.steps[0])
    assert 0 < steps < 300
    assert r.min_headway_safe[0] >= 5.0 > r.min_headway_above[0]
    for d, collides in ((steps, False), (steps + 1, True)):
        run = engine.simulate(load_scenario(PAPER / f"{name}.yaml", [*sens, f"network.leader.delay={d * 0.1:.6f}"]))
        assert bool(run.collisions) == collides


def test_tovm_is_safer_than_povm_under_leader_delay():
    """On Simulation 1.1's initial condition P-OVM collides for a <= 0.6 at some leader delay below 15 s;
    T-OVM with b = 0.4 does not collide up to 30 s at any a tested."""
    from platoon_ros.safe_delay import safe_delay

    s = load_scenario(PAPER / "sim1_1_povm_a0p4.yaml")
    a = [0.2, 0.4, 0.6, 1.6]
    povm = safe_delay(s, a, 0.0, "leader", max_steps=300)
    assert list(povm.bounded) == [True, True, True, False]
    assert np.all(np.diff(povm.steps[:3]) > 0)  # more sensitivity tolerates more delay
    tovm = safe_delay(load_scenario(PAPER / "sim1_3_tovm_a0p8_b0p4.yaml"), a, 0.4, "leader", max_steps=300)
    assert not tovm.bounded.any()


def test_safe_delay_vectorised_equals_single():
    from platoon_ros.safe_delay import safe_delay

    s = load_scenario(PAPER / "sim1_1_povm_a0p4.yaml")
    many = safe_delay(s, [0.2, 0.4, 1.6], 0.0, "leader", max_steps=300)
    single = safe_delay(s, 0.2, 0.0, "leader", max_steps=300)
    assert many.steps[0] == single.steps[0]
    assert not many.bounded[2]  # a = 1.6: no collision up to 30 s


# --------------------------------------------------------------------------- string stability, open road

OPEN = sorted(p.stem for p in PAPER.glob("open_*.yaml"))


@pytest.mark.parametrize("name", OPEN)
def test_open_road_amplitudes_match_frequency_response(name, tmp_path):
    from platoon_ros import bag

    s = load_scenario(PAPER / f"{name}.yaml")
    p = Platoon.from_scenario(s)
    lin = st.linearise_about(st.platoon_terms(p.model, p.a, p.b, p.count, False), p.V, leader_velocity=p.leader.v0)
    A, period = p.leader.amplitude, p.leader.period
    lo, hi, within = ss.linear_range(lin, p.V, A, period, p.dt)
    assert within and lo > 7.0 and hi < 37.0  # the 5 m/s sinusoids stay on V_I's linear branch
    predicted = ss.predicted_amplitudes(lin, A, period, p.dt)
    bag.write_run(engine.simulate(s), tmp_path / "bag")
    rec = bag.read_run(tmp_path / "bag")
    h = headways(rec.position, None)[:, :-1]
    measured = ss.measured_amplitudes(rec.time, h, period, window=20.0)  # the last 20 s: after the transient
    assert np.allclose(measured, predicted, rtol=0.05)


def test_ovm_open_road_is_exactly_linear():
    """OVM has no slow modes: 40 s after the start the bag-free engine amplitude equals the discrete response."""
    s = load_scenario(PAPER / "open_ovm_a2p4_p10.yaml")
    p = Platoon.from_scenario(s)
    lin = st.linearise_about(st.platoon_terms("ovm", 2.4, 0.0, 10, False), p.V, leader_velocity=15.0)
    H = ss.headway_response(lin, 2 * math.pi / 10.0, 0.1)[0]
    r = engine.simulate(s)
    h = headways(r.position[:, 0], None)[:, :-1]
    t = r.time
    predicted = 22.0 + 5.0 * np.imag(H[None, :] * np.exp(1j * 2 * math.pi * t[:, None] / 10.0))
    late = t >= 40.0
    assert np.max(np.abs(h[late] - predicted[late])) < 1e-6


def test_string_stability_verdicts():
    """OVM is string stable iff a >= 2 V' (V_I' = 1); P-OVM's spacing shrinks toward the tail."""
    V = Platoon.from_scenario(load_scenario(PAPER / "open_ovm_a1p2_p10.yaml")).V
    omega = np.linspace(0.01, 4.0, 400)
    for a, stable in ((1.2, False), (2.4, True)):
        lin = st.linearise_about(st.platoon_terms("ovm", a, 0.0, 10, False), V, leader_velocity=15.0)
        assert (ss.head_to_tail(lin, omega).max() <= 1.0) == stable
    lin = st.linearise_about(st.platoon_terms("povm", 1.2, 0.0, 10, False), V, leader_velocity=15.0)
    assert ss.head_to_tail(lin, omega, 0.1).max() < 1.0


def test_leader_delay_only_changes_who_hears_the_leader():
    """OVM: a leader-link delay changes only follower N-1's spacing response."""
    V = Platoon.from_scenario(load_scenario(PAPER / "open_ovm_a1p2_p10.yaml")).V
    terms = st.platoon_terms("ovm", 1.2, 0.0, 10, False)
    base = st.linearise_about(terms, V, leader_velocity=15.0)
    delayed = st.linearise_about(terms, V, {"leader": 0.5}, leader_velocity=15.0)
    a0 = ss.predicted_amplitudes(base, 5.0, 10.0, 0.1)
    a1 = ss.predicted_amplitudes(delayed, 5.0, 10.0, 0.1)
    assert np.allclose(a0[:-1], a1[:-1], rtol=1e-9) and a1[-1] > a0[-1]
