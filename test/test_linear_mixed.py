"""model.linear.analyse_platoon / analyse_scenario: mixed platoons, memory, broadcast commands,
actuator lag and delays.

Oracles: the homogeneous analyses (``linear.analyse``, ``model.stability``) and ``model.delay``'s
Chebyshev roots (an independent method for the delay equation); the real engine (StepKernel,
channel, Fleet with ``vehicles.overrides``) whose deviations follow the exact one-step map where
every law is linear; classical closed forms (Bando, Treiber-Kesting for IDM, the CTH condition for
ACC with lag, derived in docs/design/linear-stability.md).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from platoon_ros.errors import InputError
from platoon_ros.model import controllers, linear
from platoon_ros.model import delay as dl
from platoon_ros.model import stability as st
from platoon_ros.model.fleet import Fleet
from platoon_ros.model.kernel import StepKernel, run_batch
from platoon_ros.model.optimal_velocity import CosineOV, TriangularOV
from platoon_ros.scenario import resolve

COSINE = CosineOV(7.0, 37.0, 20.0)  # V(22) = 10, V'(22) = pi / 3
VP = math.pi / 3
V_I = TriangularOV(30.0, 5.0 / 37.0, 5.0 / 7.0, 5.0)  # linear between 7 and 37 m, V_I' = 1
DT = 0.1


def law(name: str, **k) -> tuple:
    return controllers.get(name), k


# --------------------------------------------------------------------------- homogeneous: the other analyses


@pytest.mark.parametrize(
    "model, k, delay",
    [
        ("ovm", {"a": 0.8}, None),
        ("povm", {"a": 0.8}, {"leader": 0.5}),
        ("tovm", {"a": 0.5, "b": 0.2}, {"leader": 0.5, "predecessor": 0.3}),
        ("fovm", {"a": 0.8, "b": 0.4}, {"predecessor": 0.2}),
        ("ovm", {"a": 1.2}, {"leader": 0.9, "predecessor": 0.9}),
    ],
)
def test_paper_ring_equals_stability_and_chebyshev_roots(model, k, delay):
    """Discrete: model.stability's map; continuous with delays: model.delay's Chebyshev generator roots."""
    r = linear.analyse_platoon([law(model, **k)] * 12, COSINE, 264.0, DT, delay)
    terms = st.platoon_terms(model, k["a"], k.get("b", 0.0), 12, True, 264.0)
    lin = st.linearise_about(terms, COSINE, delay, ring_length=264.0)
    assert np.max(np.abs(r.equilibrium.position - lin.equilibrium.position)) < 1e-9
    assert r.spectral_radius == pytest.approx(st.spectral_radius(lin, DT), abs=1e-9)
    assert r.max_real == pytest.approx(dl.rightmost_roots(lin).max_real_part, abs=1e-8)
    assert r.zero_mode_deflated and r.verdict == ("stable" if r.max_real < 0 else "unstable")


@pytest.mark.parametrize(
    "model, k, delay",
    [("ovm", {"a": 1.2}, None), ("tovm", {"a": 1.2, "b": 0.4}, {"leader": 0.5}), ("fovm", {"a": 1.2, "b": 0.4}, {})],
)
def test_open_road_equals_the_homogeneous_analysis(model, k, delay):
    new = linear.analyse_platoon([law(model, **k)] * 10, V_I, None, DT, delay, leader_velocity=15.0)
    old = linear.analyse(controllers.get(model), k, V_I, 10, None, DT, delay, leader_velocity=15.0)
    assert new.spectral_radius == pytest.approx(old.spectral_radius, abs=1e-5)  # Jordan chains: ill-conditioned
    for t in ("continuous", "discrete"):
        for key in ("head_to_tail", "predecessor", "leader"):
            assert getattr(new.string[t], key).value == pytest.approx(getattr(old.string[t], key).value, abs=1e-9)


# --------------------------------------------------------------------------- the engine follows the exact map

MIXED_RING = {
    "name": "t",
    "road": {"type": "ring", "length": 120.0},
    "vehicles": {
        "count": 6,
        "overrides": [
            {"ids": [2], "model": {"type": "ovm", "a": 1.5}, "dynamics": {"tau": 0.4}},
            {"ids": [4], "model": {"type": "acc"}, "dynamics": {"tau": 0.2}},
            {"ids": [5], "model": {"type": "cacc_path", "spacing": 14.0}},
        ],
    },
    "model": {"type": "cacc_ploeg", "h": 0.6},
    "optimal_velocity": {"type": "triangular"},
    "dynamics": {"tau": 0.3},
    "initial": {"headway": 20.0, "perturbation": {"position": [0.0, 0.3], "velocity": [0.0, 0.3], "seed": 4}},
    "simulation": {"dt": DT, "duration": 12.0},
}


def _initial_deviation(r: linear.PlatoonAnalysis, x0: np.ndarray, v0: np.ndarray) -> np.ndarray:
    """The state S_0 as the kernel starts: alpha, u and memory 0; the channel's virtual history
    x(-l) = x(0) - l dt v(0), v(-l) = v(0), alpha = u = 0 (``model.channel``)."""
    eq, m = r.equilibrium, r.platoon.dynamic.size
    y0, w0 = (x0 - eq.position)[:m], (v0 - eq.velocity)[:m]
    parts = [y0, w0, np.zeros(m), np.zeros(m), -eq.memory]
    for f in ("position", "velocity", "acceleration", "command"):
        for k in range(m):
            d = int(r.delay_steps[k])
            if d and r.jacobian.delivered[f][np.r_[0:m, r.platoon.n : r.platoon.n + len(r.platoon.memory)], k].any():
                ell = np.arange(1, d + 1)
                parts.append({"position": y0[k] - ell * DT * w0[k], "velocity": np.full(d, w0[k])}.get(f, np.zeros(d)))
    return np.concatenate(parts)


@pytest.mark.parametrize("delay", [{}, {"leader": 0.2, "predecessor": 0.3}])
def test_engine_follows_the_one_step_map_of_a_mixed_lagged_platoon(delay):
    """Ploeg's CACC (memory, the predecessor's command, its own acceleration), OVM (V_I linear), ACC
    and the PATH CACC (the leader's command) on one ring, each with its own lag, links delayed: the
    real kernel's deviations are P^j S_0 (every law is linear there; the clip is inactive)."""
    s = resolve(
        MIXED_RING
        | {
            "network": {
                "leader": {"delay": delay.get("leader", 0.0)},
                "predecessor": {"delay": delay.get("predecessor", 0.0)},
            }
        }
    )
    kernel = StepKernel(s)
    run_batch(kernel, Fleet(kernel.p, dict(kernel.p.params), 1))
    r = linear.analyse_scenario(s)
    assert r.equilibrium.residual < 1e-9 and not r.platoon.homogeneous
    assert [m.lag for m in r.platoon.members] == [
        0.3,
        0.4,
        0.3,
        0.2,
        0.3,
        0.3,
    ]  # an override without dynamics keeps the scenario's
    eq = r.equilibrium
    z = _initial_deviation(r, kernel.position[0, 0], kernel.velocity[0, 0])
    assert z.size == r.discrete.P.shape[0]
    worst = 0.0
    for j in range(kernel.position.shape[0]):
        worst = max(worst, float(np.max(np.abs(kernel.position[j, 0] - (eq.position + eq.velocity * j * DT + z[:6])))))
        z = r.discrete.P @ z
    assert worst < 1e-9


def test_engine_open_road_follows_the_discrete_response_of_a_mixed_platoon():
    """The leader's v0 + A sin(omega t): the steady headways are h* + A Im(H e^{i omega t}), H from the
    mixed, lagged, delayed discrete response."""
    n, A, period = 6, 1.0, 10.0
    s = resolve(
        {
            "name": "t",
            "road": {"type": "open"},
            "vehicles": {
                "count": n,
                "overrides": [
                    {"ids": [2, 3], "model": {"type": "ovm", "a": 1.5}, "dynamics": {"tau": 0.5}},
                    {"ids": [4], "model": {"type": "acc"}},
                ],
            },
            "model": {"type": "cacc_ploeg"},
            "optimal_velocity": {"type": "triangular"},
            "dynamics": {"tau": 0.2},
            "leader": {"type": "sinusoid", "v0": 15.0, "amplitude": A, "period": period},
            "initial": {"headway": 22.0},
            "simulation": {"dt": DT, "duration": 90.0},
            "network": {"leader": {"delay": 0.2}, "predecessor": {"delay": 0.1}},
        }
    )
    kernel = StepKernel(s)
    run_batch(kernel, Fleet(kernel.p, dict(kernel.p.params), 1))
    r = linear.analyse_scenario(s, string=False)
    assert r.verdict == "stable" and r.discrete_verdict == "stable"
    from platoon_ros.model import linear_systems as sy

    Y = sy.response_discrete(r.discrete, 2 * math.pi / period, DT, int(r.delay_steps[-1]))[0]
    t = np.arange(kernel.position.shape[0]) * DT
    predicted = r.equilibrium.headway[:-1] + A * np.imag(
        (Y[1:] - Y[:-1])[None, :] * np.exp(2j * math.pi * t[:, None] / period)
    )
    late = t >= 70.0
    assert np.max(np.abs(np.diff(kernel.position[:, 0], axis=1)[late] - predicted[late])) < 1e-6


# --------------------------------------------------------------------------- classical results


@pytest.mark.parametrize("scale, stable", [(1.01, True), (0.99, False)])
def test_bando_a_greater_than_2_vprime(scale, stable):
    n = 100
    r = linear.analyse_platoon([law("ovm", a=2 * VP * scale)] * n, COSINE, 22.0 * n, DT)
    assert (r.verdict == "stable") == stable and (r.discrete_verdict == "stable") == stable


def idm_partials(
    v: float, T: float, s0: float = 2.0, a: float = 1.0, b: float = 1.5, v0: float = 30.0, delta: float = 4.0
):
    """IDM at its equilibrium at speed v, by hand: s_e = (s0 + vT) / sqrt(1 - (v/v0)^delta);
    f_s = 2 a s*^2 / s^3, f_v = -a (delta v^(delta-1) / v0^delta + 2 s* T / s^2),
    f_dv = -a s* v / (s^2 sqrt(a b)) with dv = v_i - v_{i+1} (the approaching rate)."""
    star = s0 + v * T
    s = star / math.sqrt(1.0 - (v / v0) ** delta)
    f_s = 2.0 * a * star**2 / s**3
    f_v = -a * (delta * v ** (delta - 1) / v0**delta + 2.0 * star * T / s**2)
    f_dv = -a * star * v / (s**2 * math.sqrt(a * b))
    return s, f_s, f_v, f_dv


def treiber_kesting(v: float, T: float) -> float:
    """>= 0 iff string stable: f_v^2 / 2 + f_v f_dv - f_s (dv = v_i - v_{i+1}; with dv' = v_{i+1} - v_i,
    f_dv' = -f_dv, this is the textbook f_v^2/2 - f_dv' f_v - f_s)."""
    _, f_s, f_v, f_dv = idm_partials(v, T)
    return f_v**2 / 2 + f_v * f_dv - f_s


def test_idm_treiber_kesting_criterion():
    """IDM (T = 1 s) behind a leader at v: string stable iff the criterion holds; the predecessor peak
    is max |(f_s + f_dv' s) / (s^2 - (f_v - f_dv') s + f_s)| over s = i omega."""
    from scipy.optimize import brentq

    T = 1.0
    vc = brentq(lambda v: treiber_kesting(v, T), 1.0, 25.0)
    for v in (0.9 * vc, 1.1 * vc):
        r = linear.analyse_platoon([law("idm", T=T)] * 8, V_I, None, DT, leader_velocity=v)
        s, f_s, f_v, f_dv = idm_partials(v, T)
        assert r.equilibrium.headway[0] - 5.0 == pytest.approx(s, abs=1e-9)
        w = 1j * np.geomspace(1e-3, 20.0, 200001)
        closed = np.abs((f_s - f_dv * w) / (w * w - (f_v + f_dv) * w + f_s)).max()
        peak = r.string["continuous"].predecessor
        assert peak.value == pytest.approx(closed, abs=1e-6)
        assert peak.stable == (treiber_kesting(v, T) >= 0)
    assert (0.9 * vc, 1.1 * vc) and treiber_kesting(0.9 * vc, T) * treiber_kesting(1.1 * vc, T) < 0


def acc_lag_condition(h: float, k_s: float, k_v: float, tau: float) -> bool:
    """CTH ACC with lag tau, G(s) = (k_v s + k_s) / (tau s^3 + s^2 + (k_v + k_s h) s + k_s): |G(i omega)| <= 1
    for every omega iff C >= 0 and 2 tau (K - sqrt C) <= 1, K = k_v + k_s h, C = K^2 - k_v^2 - 2 k_s
    (k_v = 1/h, k_s = lambda/h gives Rajamani's h >= 2 tau)."""
    K = k_v + k_s * h
    C = K * K - k_v * k_v - 2 * k_s
    return C >= 0 and 2 * tau * (K - math.sqrt(C)) <= 1


@pytest.mark.parametrize("h, stable", [(2 * 0.5 * 1.02, True), (2 * 0.5 * 0.98, False)])
def test_acc_with_lag_rajamani_h_2tau(h, stable):
    """Plexe's ACC (k_v = 1/h, k_s = lambda/h, lambda = 0.1) with lag tau = 0.5 s: string stable iff h >= 2 tau."""
    lam, tau = 0.1, 0.5
    k = {"h": h, "s0": 2.0, "k_s": lam / h, "k_v": 1.0 / h}
    assert acc_lag_condition(h, k["k_s"], k["k_v"], tau) == stable
    r = linear.analyse_platoon([law("acc", **k)] * 8, V_I, None, DT, lags=[tau] * 8, leader_velocity=15.0)
    assert r.string["continuous"].predecessor.stable == stable
    w = 1j * np.geomspace(1e-3, 20.0, 200001)
    G = (k["k_v"] * w + k["k_s"]) / (tau * w**3 + w * w + (k["k_v"] + k["k_s"] * h) * w + k["k_s"])
    assert r.string["continuous"].predecessor.value == pytest.approx(np.abs(G).max(), abs=1e-6)


def test_acc_default_gains_lag_flip():
    """The default ACC (h = 1.2, k_s = 0.2, k_v = 0.7) has C < 0 (unstable at low frequency) and stays so;
    k_s = 0.5: C > 0, string stable up to tau* = 1 / (2 (K - sqrt C)) and not beyond."""
    k = {"h": 1.2, "s0": 2.0, "k_s": 0.5, "k_v": 0.7}
    K = 0.7 + 0.5 * 1.2
    tau_c = 1.0 / (2.0 * (K - math.sqrt(K * K - 0.49 - 1.0)))
    for tau, stable in ((0.97 * tau_c, True), (1.03 * tau_c, False)):
        assert acc_lag_condition(1.2, 0.5, 0.7, tau) == stable
        r = linear.analyse_platoon([law("acc", **k)] * 6, V_I, None, DT, lags=[tau] * 6, leader_velocity=15.0)
        assert r.string["continuous"].predecessor.stable == stable
    assert not acc_lag_condition(1.2, 0.2, 0.7, 0.0)


# --------------------------------------------------------------------------- every law, JSON


@pytest.mark.parametrize("name", sorted(controllers.registry()))
def test_every_registered_law_gives_a_json_report(name):
    """Ring (cacc_path with its constant spacing: L = N (spacing + l)) and open road, with lag and delay."""
    L = 12 * 10.0 if name == "cacc_path" else 264.0
    lv = 10.0 if name == "follower_stopper" else 15.0
    for r in (
        linear.analyse_platoon([law(name)] * 12, COSINE, L, DT, {"predecessor": 0.2}, [0.3] * 12),
        linear.analyse_platoon([law(name)] * 8, V_I, None, DT, {"leader": 0.2}, [0.3] * 8, leader_velocity=lv),
    ):
        out = json.loads(json.dumps(r.as_dict(), allow_nan=False))
        # the PATH CACC's commands form a loop of gain 1 on a ring: continuous time does not define them
        loop = name == "cacc_path" and out["ring"]
        assert out["vehicles"][0]["law"] == name
        assert out["continuous"]["verdict"] in (("not defined",) if loop else ("stable", "unstable", "neutral"))
        assert (out["continuous"]["max_real"] is None) == loop
        assert out["discrete"]["verdict"] in ("stable", "unstable", "neutral")
        assert out["equilibrium"]["residual"] < 1e-9
        assert (out["string"] is None) == out["ring"]


# --------------------------------------------------------------------------- against simulation

RING_CASES = [  # (model, N, L, lag): a stable and an unstable point where the law has one
    ({"type": "ovm", "a": 0.8}, 12, 264.0, 0.0),
    ({"type": "ovm", "a": 2.4}, 12, 264.0, 0.0),
    ({"type": "povm", "a": 0.8}, 12, 264.0, 0.0),
    ({"type": "tovm", "a": 0.5, "b": 0.1}, 12, 264.0, 0.0),
    ({"type": "tovm", "a": 0.6, "b": 0.6}, 12, 264.0, 0.0),
    ({"type": "fovm", "a": 0.8, "b": 0.4}, 12, 264.0, 0.0),
    ({"type": "idm", "T": 1.0}, 22, 230.0, 0.0),  # the Sugiyama / FLOW ring
    ({"type": "idm"}, 12, 264.0, 0.0),
    ({"type": "acc"}, 12, 264.0, 0.0),
    ({"type": "acc"}, 12, 264.0, 1.5),
    ({"type": "cacc_ploeg"}, 12, 264.0, 0.0),
    ({"type": "cacc_ploeg"}, 12, 264.0, 1.5),
    # mixed: P-OVM vehicles in OVM traffic (the penetration-rate experiment), an ACC among IDM drivers
    ({"type": "ovm", "a": 0.8, "mix": {"model": {"type": "povm", "a": 0.8}, "fraction": 0.3}}, 12, 264.0, 0.0),
    ({"type": "ovm", "a": 0.8, "mix": {"model": {"type": "povm", "a": 0.8}, "fraction": 0.7}}, 12, 264.0, 0.0),
    ({"type": "idm", "T": 1.0, "mix": {"model": {"type": "acc"}, "fraction": 0.1}}, 22, 230.0, 0.0),
]


@pytest.mark.slow
@pytest.mark.parametrize("model, n, L, lag", RING_CASES)
def test_ring_growth_sign_matches_the_engine(model, n, L, lag):
    """The engine from a 1 cm / 1 cm/s perturbation: the measured growth rate of the headway deviations
    (analysis.growth_rate) has the sign of the linear one and is within a factor 1.5 of the map's."""
    from platoon_ros.analysis import growth_rate

    s = resolve(
        {
            "name": "t",
            "road": {"type": "ring", "length": L},
            "vehicles": {"count": n, "mix": model.get("mix")},
            "model": {k: v for k, v in model.items() if k != "mix"},
            "optimal_velocity": {"type": "cosine"},
            "dynamics": {"tau": lag},
            "initial": {"headway": L / n, "perturbation": {"position": [0, 0.01], "velocity": [0, 0.01], "seed": 3}},
            "simulation": {"dt": DT, "duration": 150.0},
        }
    )
    r = linear.analyse_scenario(s)
    kernel = StepKernel(s)
    rng = np.random.default_rng(3)  # the equilibrium, perturbed by up to 1 cm and 1 cm/s
    kernel.position[0, 0] = r.equilibrium.position + rng.uniform(0, 0.01, n)
    kernel.velocity[0, 0] = r.equilibrium.velocity + rng.uniform(0, 0.01, n)
    run_batch(kernel, Fleet(kernel.p, dict(kernel.p.params), 1))
    x = kernel.position[:, 0]
    h = np.empty_like(x)
    h[:, :-1] = np.diff(x, axis=1)
    h[:, -1] = x[:, 0] + L - x[:, -1]
    t = np.arange(x.shape[0]) * DT
    # from 30 s on, while a growing deviation stays below ~1 m (linear), a decaying one above rounding
    g = r.discrete_growth
    end = min(150.0, 30.0 + math.log(100.0 if g > 0 else 1e6) / abs(g))
    keep = t <= end
    measured = growth_rate((h - r.equilibrium.headway)[keep], t[keep], transient=30.0)
    assert r.verdict == r.discrete_verdict != "neutral"
    assert np.sign(measured) == np.sign(r.discrete_growth)
    assert 1 / 1.5 < measured / r.discrete_growth < 1.5


OPEN_CASES = [  # (model, leader v0, lag, overrides)
    ({"type": "ovm", "a": 1.2}, 15.0, 0.0, []),
    ({"type": "ovm", "a": 2.4}, 15.0, 0.0, []),
    ({"type": "povm", "a": 1.2}, 15.0, 0.0, []),
    ({"type": "tovm", "a": 0.5, "b": 0.1}, 15.0, 0.0, []),
    ({"type": "tovm", "a": 1.2, "b": 0.4}, 15.0, 0.0, []),
    ({"type": "fovm", "a": 1.2, "b": 0.4}, 15.0, 0.0, []),
    ({"type": "idm", "T": 1.0}, 5.0, 0.0, []),
    ({"type": "idm", "T": 1.0}, 20.0, 0.0, []),
    ({"type": "acc", "h": 1.02, "k_s": 0.1 / 1.02, "k_v": 1 / 1.02}, 15.0, 0.5, []),
    ({"type": "acc", "h": 0.8, "k_s": 0.1 / 0.8, "k_v": 1 / 0.8}, 15.0, 0.5, []),
    ({"type": "cacc_ploeg"}, 15.0, 0.0, []),
    ({"type": "cacc_ploeg"}, 15.0, 0.5, []),
    ({"type": "cacc_path"}, 15.0, 0.0, []),
    ({"type": "follower_stopper"}, 10.0, 0.0, []),
    ({"type": "ovm", "a": 1.2}, 15.0, 0.0, [{"ids": [2, 4], "model": {"type": "povm", "a": 1.2}}]),
]


@pytest.mark.slow
@pytest.mark.parametrize("model, v0, lag, overrides", OPEN_CASES)
def test_string_verdict_matches_the_measured_amplification(model, v0, lag, overrides):
    """Open road, the leader v0 + A sin(omega t) at the frequency where the discrete head-to-tail ratio
    peaks (within 2 pi / 100 .. 2 rad/s): the engine's measured |h_1| / |h_{N-1}| equals the predicted
    ratio there (2 %), and exceeds 1 exactly when the verdict is 'string unstable'."""
    from platoon_ros.model import linear_systems as sy
    from platoon_ros.model.linear_string import ratios

    n, A = 8, 0.05
    base = {
        "name": "t",
        "road": {"type": "open"},
        "vehicles": {"count": n, "overrides": overrides},
        "model": model,
        "optimal_velocity": {"type": "triangular"},
        "dynamics": {"tau": lag},
        "initial": {"headway": 22.0},
        "simulation": {"dt": DT, "duration": 10.0},
        "leader": {"type": "sinusoid", "v0": v0, "amplitude": A, "period": 10.0},
    }
    r = linear.analyse_scenario(resolve(base))
    grid = np.geomspace(2 * math.pi / 100, 2.0, 300)

    def htt(w: np.ndarray) -> np.ndarray:
        return ratios(sy.response_discrete(r.discrete, w, DT, int(r.delay_steps[-1])))["head_to_tail"]

    omega = float(grid[np.argmax(htt(grid))])
    predicted = float(htt(np.array([omega]))[0])
    period = 2 * math.pi / omega
    periods = max(2, int(60.0 / period) + 1)
    s = resolve(
        base
        | {
            "simulation": {"dt": DT, "duration": round((200.0 + periods * period) / DT) * DT},
            "leader": {"type": "sinusoid", "v0": v0, "amplitude": A, "period": period},
        }
    )
    kernel = StepKernel(s)
    rng = np.random.default_rng(1)  # start at the equilibrium (0.1 mm off)
    kernel.position[0, 0] = r.equilibrium.position + rng.uniform(0, 1e-4, n)
    kernel.velocity[0, 0, :-1] = r.equilibrium.velocity
    run_batch(kernel, Fleet(kernel.p, dict(kernel.p.params), 1))
    t = np.arange(kernel.position.shape[0]) * DT
    last = t >= t[-1] - periods * period
    h = np.diff(kernel.position[last, 0], axis=1)
    measured = float(np.std(h[:, 0]) / np.std(h[:, -1]))
    if model["type"] == "follower_stopper":  # its equilibrium is on the kink s = dx_2: not linear there
        assert r.as_dict()["kinks"] == list(range(1, n)) and abs(measured / predicted - 1) > 0.02
        return
    assert not r.as_dict()["kinks"]
    assert measured == pytest.approx(predicted, rel=0.02)
    if measured > 1.0 + 1e-3:  # a measured amplification: the verdict must be 'string unstable'
        assert not r.string["discrete"].stable
    if r.string["discrete"].stable:
        assert measured <= 1.0 + 1e-3


def test_response_and_gamma_curves_for_plots():
    """The API the experiments' figures use: gamma() equals the peaks the analysis reports."""
    r = linear.analyse_platoon([law("ovm", a=1.2)] * 10, V_I, None, DT, leader_velocity=15.0)
    peak = r.string["discrete"].head_to_tail
    g = r.gamma(np.array([peak.omega]), discrete=True)
    assert g["head_to_tail"][0] == pytest.approx(peak.value, abs=1e-12)
    assert g["predecessor"].shape == (1, 9) and r.discrete_eigenvalues.size == r.discrete.P.shape[0]
    assert np.abs(r.discrete_eigenvalues).max() == pytest.approx(r.spectral_radius, abs=0)
    with pytest.raises(InputError, match="open road"):
        linear.analyse_platoon([law("ovm", a=1.2)] * 12, COSINE, 264.0, DT).gamma([0.5], True)


README_TABLE = [  # model, a, b, max Re (README / docs/results/stability.md)
    ("povm", 0.4, 0.0, -0.2000),
    ("povm", 2.4, 0.0, -0.1097),
    ("tovm", 0.5, 0.1, 0.0920),
    ("tovm", 0.1, 0.5, -0.1094),
    ("tovm", 1.0, 0.2, 0.0138),
    ("tovm", 0.8, 0.4, -0.0270),
    ("fovm", 0.2, 0.4, 0.0511),
]


@pytest.mark.parametrize("model, a, b, readme", README_TABLE)
def test_paper_table_by_the_mixed_analysis(model, a, b, readme):
    """P-OVM / T-OVM / F-OVM on the paper's ring: the analytic model.stability numbers."""
    k = {"a": a} if model == "povm" else {"a": a, "b": b}
    r = linear.analyse_platoon([law(model, **k)] * 12, COSINE, 264.0, DT)
    assert r.max_real == pytest.approx(st.ring_max_real_part(model, a, b, 12, VP), abs=1e-8)
    assert r.spectral_radius == pytest.approx(st.ring_spectral_radius(model, a, b, 12, VP, DT), abs=1e-9)
    assert round(r.max_real, 4) == readme


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"laws": [law("ovm")]}, "count = 1"),
        ({"lags": [0.1] * 3}, "lags = [0.1, 0.1, 0.1]: must be 12 finite numbers"),
        ({"lags": [-0.1] * 12}, "must be 12 finite numbers of seconds >= 0"),
        ({"laws": [law("ovm", a=-1.0)] * 12}, "parameter a = -1.0"),
        ({"laws": [law("idm", c=1.0)] * 12}, "unknown parameter 'c'"),
        ({"delay": {"leeder": 0.5}}, "delay link 'leeder'"),
        ({"ring_length": None}, "leader_velocity"),
        ({"dt": -0.1}, "dt = -0.1"),
        ({"laws": [law("cacc_path")] * 12}, "no speed on the uniform ring"),
    ],
)
def test_bad_input_is_one_line(kwargs, message):
    args = {"laws": [law("ovm", a=1.0)] * 12, "V": COSINE, "ring_length": 264.0, "dt": DT} | kwargs
    with pytest.raises(InputError) as err:
        linear.analyse_platoon(**args)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_lagged_ring_closed_form_and_not_mixed():
    """OVM ring with lag T: per mode T lambda^3 + lambda^2 + a lambda - a V'(e - 1) = 0; a T-OVM ring (its
    leader on the closure a + b, 0) is not 'mixed'."""
    T, a, n = 0.5, 2.4, 12
    r = linear.analyse_platoon([law("ovm", a=a)] * n, COSINE, 264.0, DT, lags=[T] * n)
    modes = [np.exp(2j * math.pi * j / n) for j in range(1, n)]
    worst = max(float(np.roots([T, 1.0, a, -a * VP * (e - 1.0)]).real.max()) for e in modes)
    assert r.max_real == pytest.approx(worst, abs=1e-8) and r.verdict == "unstable"
    assert not r.as_dict()["mixed"]
    assert not linear.analyse_platoon([law("tovm", a=0.8, b=0.4)] * n, COSINE, 264.0, DT).as_dict()["mixed"]
    mixed = [law("ovm", a=a)] * (n - 1) + [law("povm", a=a)]
    assert linear.analyse_platoon(mixed, COSINE, 264.0, DT).as_dict()["mixed"]
