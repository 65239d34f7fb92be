"""``platoon experiments``: the quick run's numbers against independent references (a hand-built
scalar IDM run, the OVM ring's dispersion relation, the closed-form OVM transfer function, model.linear
on the homogeneous rings), and in the full run the ring-road wave forming and vanishing."""

from __future__ import annotations

import cmath
import json
import math

import numpy as np
import pytest
from conftest import platoon_cli

from platoon_ros import bag
from platoon_ros.experiments import penetration
from platoon_ros.model.optimal_velocity import make_optimal_velocity
from platoon_ros.scenario import load_scenario


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("exp") / "quick"
    r = platoon_cli("experiments", "--quick", "--out", str(out), timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    return out, json.loads((out / "results.json").read_text())


def test_quick_run_writes_report_figures_and_bags(quick):
    out, res = quick
    assert res["all_hold"] is True and res["quick"] is True
    report = (out / "report.md").read_text()
    for name in ("ring_wave", "penetration", "table1x", "stability"):
        exp = res["experiments"][name]
        assert exp["checks"] and all(c["holds"] for c in exp["checks"])
        for paths in exp["figures"].values():
            for p in paths:
                assert (out / p).stat().st_size > 1000
            assert any(p.endswith(".png") and p in report for p in paths)
    assert report.count("**Where this disagrees with its source:**") == 4
    # 3 laws x 3 impairments in quick mode, and the cells run again in the linear range
    reruns = res["experiments"]["table1x"]["numbers"]["linear_range_reruns"]
    assert len(list((out / "bags" / "table1x").iterdir())) == 9 + len(reruns)
    assert len(list((out / "bags" / "stability").iterdir())) == 9  # 3 laws x (ring, open road at 2 periods)


def _idm_accel(s, v, v_lead, p):
    s_star = p["s0"] + max(0.0, v * p["T"] + v * (v - v_lead) / (2.0 * math.sqrt(p["a_max"] * p["decel"])))
    return p["a_max"] * (1.0 - (v / p["v0"]) ** p["delta"] - (s_star / s) ** 2)


def test_ring_wave_bag_equals_a_hand_built_scalar_idm_run(quick):
    """The 22-vehicle IDM ring integrated by hand (Euler velocity, Heun position, plain floats)
    from the bag's first state matches the recorded run over its first 60 s."""
    out, _ = quick
    run = bag.read_run(out / "bags" / "ring_wave" / "ring_wave_idm")
    p = dict(run.scenario.model.params)
    L, n, length, dt = 230.0, 22, 5.0, 0.1
    x = [float(v) for v in run.position[0]]
    v = [float(u) for u in run.velocity[0]]
    steps = 600
    for j in range(steps):
        a = []
        for i in range(n):
            lead_x = x[i + 1] if i + 1 < n else x[0] + L
            lead_v = v[i + 1] if i + 1 < n else v[0]
            a.append(_idm_accel(lead_x - x[i] - length, v[i], lead_v, p))
        nv = [v[i] + a[i] * dt for i in range(n)]
        x = [x[i] + 0.5 * (v[i] + nv[i]) * dt for i in range(n)]
        v = nv
    np.testing.assert_allclose(run.position[steps], x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(run.velocity[steps], v, rtol=0, atol=1e-9)


def _ovm_ring_max_real(a: float, vp: float, n: int) -> float:
    """Bando's ring: lambda^2 + a lambda - a V' (e^{i theta} - 1) = 0, theta = 2 pi k / N, k = 1..N-1."""
    best = -math.inf
    for k in range(1, n):
        c = a * vp * (cmath.exp(2j * math.pi * k / n) - 1.0)
        disc = cmath.sqrt(a * a + 4.0 * c)
        best = max(best, ((-a + disc) / 2).real, ((-a - disc) / 2).real)
    return best


def _exp(name: str):
    from platoon_ros.experiments.common import config_dir

    return config_dir() / f"{name}.yaml"


def ov_mix_matrices(a: float, v_prime: float, n: int, povm: list[int], dt: float) -> tuple[np.ndarray, np.ndarray]:
    """The linearised OVM/P-OVM ring about the uniform flow, built by hand: (continuous A, the engine's map P).

    Deviations y_i, w_i; OVM: w_i' = a V' (y_{i+1} - y_i) - a w_i; P-OVM: a V' (y_N - y_i) / (N - i) - a w_i
    (vehicle N, the ring leader, follows vehicle 1 by OVM: y_{N+1} = y_1). The engine's step: forward
    Euler velocity, Heun position: w' = w + dt u, y' = y + dt w + dt^2 u / 2."""
    K = np.zeros((n, n))
    for i in range(1, n + 1):
        r = i - 1
        if i in povm and i < n:
            K[r, n - 1] += a * v_prime / (n - i)
            K[r, r] -= a * v_prime / (n - i)
        else:
            K[r, i % n] += a * v_prime
            K[r, r] -= a * v_prime
    eye = np.eye(n)
    A = np.block([[np.zeros((n, n)), eye], [K, -a * eye]])
    P = np.block([[eye + 0.5 * dt * dt * K, (dt - 0.5 * dt * dt * a) * eye], [dt * K, (1.0 - a * dt) * eye]])
    return A, P


def without_translation(ev: np.ndarray, value: float) -> np.ndarray:
    """The eigenvalues without the ring's translation mode (the one nearest ``value``: 0, or 1 for the map)."""
    return np.delete(ev, int(np.argmin(np.abs(ev - value))))


def _oracle(a: float, vp: float, n: int, povm: list[int], dt: float) -> tuple[float, float]:
    """(max real part, spectral radius) of the hand-built OVM/P-OVM ring."""
    A, P = ov_mix_matrices(a, vp, n, povm, dt)
    return float(without_translation(np.linalg.eigvals(A), 0.0).real.max()), float(
        np.abs(without_translation(np.linalg.eigvals(P), 1.0)).max()
    )


def test_analyse_scenario_on_every_penetration_fraction_matches_the_hand_built_ring():
    """model.linear.analyse_scenario on the mixed ring, fraction by fraction, against the closed form."""
    s0 = load_scenario(_exp("penetration_povm_in_ovm"))
    vp = float(make_optimal_velocity(s0.optimal_velocity, 5.0).derivative(22.0))
    assert vp == pytest.approx(math.pi / 3, abs=1e-9)  # the paper's V'(22)
    seen = set()
    for f in penetration.FRACTIONS:
        s = load_scenario(_exp("penetration_povm_in_ovm"), [f"vehicles.mix.fraction={f!r}"])
        ids = penetration.povm_ids(s)
        seen.add(tuple(ids))
        an = penetration.linear(s)
        cont, rho = _oracle(0.8, vp, 12, ids, 0.1)
        assert an.max_real == pytest.approx(cont, abs=1e-6), f
        assert an.spectral_radius == pytest.approx(rho, abs=1e-9), f
        assert an.discrete_growth == pytest.approx(math.log(rho) / 0.1, abs=1e-8), f
    assert len(seen) == len(penetration.FRACTIONS)  # every fraction is a different mix


def test_penetration_linear_verdicts_match_the_closed_form(quick):
    _, res = quick
    rows = {r["fraction"]: r for r in res["experiments"]["penetration"]["numbers"]["rows"]}
    assert sorted(rows) == [0.0, 0.5, 1.0]
    vp = math.pi / 3
    bando = _ovm_ring_max_real(0.8, vp, 12)
    assert bando > 0 and 0.8 < 2 * vp  # Bando: unstable as a < 2 V'(h)
    assert rows[0.0]["linear_max_real_per_s"] == pytest.approx(bando, abs=1e-6)
    assert rows[0.0]["growth_rate_per_s"] > 0 and rows[1.0]["growth_rate_per_s"] < 0
    for f, r in rows.items():
        cont, rho = _oracle(0.8, vp, 12, r["povm_vehicles"], 0.1)
        assert r["linear_max_real_per_s"] == pytest.approx(cont, abs=1e-6)
        assert r["linear_spectral_radius"] == pytest.approx(rho, abs=1e-9)
        assert r["simulation_verdict"] == r["linear_verdict"]


def test_table1x_ovm_against_the_closed_form_transfer_function(quick):
    """OVM's headway transfer, predecessor to follower, in the engine's discrete time:
    G(z) = a V' / (2 (z-1)^2 / (dt^2 (z+1)) + 2 a (z-1) / (dt (z+1)) + a V'); head to tail over 9 followers: G^8."""
    _, res = quick
    cell = res["experiments"]["table1x"]["numbers"]["cells"]["ovm"]["none"]
    s = load_scenario(_exp("open_ovm"))
    V = make_optimal_velocity(s.optimal_velocity, 5.0)
    a, vp, dt = 1.2, float(V.derivative(22.0)), 0.1
    z = cmath.exp(1j * 2 * math.pi / 10 * dt)
    G = a * vp / (2 * (z - 1) ** 2 / (dt * dt * (z + 1)) + 2 * a * (z - 1) / (dt * (z + 1)) + a * vp)
    assert cell["linear_head_to_tail_at_omega"] == pytest.approx(abs(G) ** 8, rel=1e-9)
    assert abs(G) ** 8 > 1  # OVM amplifies at p = 10 s, a = 1.2
    # the measured amplification is near the linear one (the triangular V's kink bends it a little)
    assert cell["amplification"] == pytest.approx(abs(G) ** 8, rel=0.1)
    povm = res["experiments"]["table1x"]["numbers"]["cells"]["povm"]["none"]
    assert povm["headway_std_m"] < cell["headway_std_m"] and povm["amplification"] < 1


def _discrete_operators(z: complex, dt: float, tau: float) -> tuple[complex, complex]:
    """The engine's step in z: velocity D1 X and applied acceleration D2 X of a position X (Euler velocity,
    Heun position), and the command U = D2 X / L(z) behind a first-order lag L = c z / (z - (1 - c))."""
    d1 = 2 * (z - 1) / (dt * (z + 1))
    d2 = 2 * (z - 1) ** 2 / (dt * dt * (z + 1))
    if tau == 0:
        return d1, d2
    c = 1 - math.exp(-dt / tau)
    return d1, d2 / (c * z / (z - (1 - c)))


def test_table1x_lagged_ovm_gets_the_discrete_lag_closed_form(quick):
    """OVM with tau = 0.5 s: G(z) = a V' / (D2 / L(z) + a D1 + a V'), head to tail G^8."""
    _, res = quick
    cell = res["experiments"]["table1x"]["numbers"]["cells"]["ovm"]["lag_0p5"]
    a, vp, dt = (
        1.2,
        float(make_optimal_velocity(load_scenario(_exp("open_ovm")).optimal_velocity, 5.0).derivative(22.0)),
        0.1,
    )
    d1, u = _discrete_operators(cmath.exp(1j * 2 * math.pi / 10 * dt), dt, 0.5)
    g = a * vp / (u + a * d1 + a * vp)
    assert cell["linear_head_to_tail_at_omega"] == pytest.approx(abs(g) ** 8, rel=1e-9)
    assert cell["linear_discrete_verdict"] == "stable"
    # the lag makes OVM amplify more, in the run as in the closed form
    none = res["experiments"]["table1x"]["numbers"]["cells"]["ovm"]["none"]
    assert cell["amplification"] > none["amplification"] and abs(g) ** 8 > none["linear_head_to_tail_at_omega"]


@pytest.mark.parametrize("tau", [0.0, 0.5])
def test_acc_prediction_of_the_experiments_is_the_closed_form(tau):
    """ACC, u = k_s (s - s0 - h v) + k_v (v_{i+1} - v_i), with and without lag, at the forcing frequency:
    G = (k_s + k_v D1) / (D2 / L + (k_s h + k_v) D1 + k_s), head to tail G^8 (no run needed)."""
    from platoon_ros.experiments.common import head_to_tail_at, linear_analysis

    s = load_scenario(_exp("open_acc"), [f"dynamics.tau={tau}"])
    p = s.model
    ks, kv, h, dt = p["k_s"], p["k_v"], p["h"], 0.1
    d1, u = _discrete_operators(cmath.exp(1j * 2 * math.pi / 10 * dt), dt, tau)
    g = (ks + kv * d1) / (u + (ks * h + kv) * d1 + ks)
    assert head_to_tail_at(linear_analysis(s), 2 * math.pi / 10) == pytest.approx(abs(g) ** 8, rel=1e-9)


def test_stability_experiment_rings_against_the_hand_built_ring(quick):
    """The 'stability' rings (N = 10, L = 220 m, a = 1.2, triangular V): the OVM and P-OVM rings' linear
    numbers against the hand-built ring, and the simulated growth rate with the linear sign."""
    _, res = quick
    rows = {r["ring"]: r for r in res["experiments"]["stability"]["numbers"]["rings"]}
    assert sorted(rows) == ["idm", "ovm", "povm"]
    vp = float(make_optimal_velocity(load_scenario(_exp("open_ovm")).optimal_velocity, 5.0).derivative(22.0))
    assert _ovm_ring_max_real(1.2, vp, 10) == pytest.approx(rows["ovm"]["linear_continuous_max_real_per_s"], abs=1e-6)
    for law, ids in (("ovm", []), ("povm", list(range(1, 10)))):
        cont, rho = _oracle(1.2, vp, 10, ids, 0.1)
        assert rows[law]["linear_continuous_max_real_per_s"] == pytest.approx(cont, abs=1e-6)
        assert rows[law]["linear_headway_growth_per_s"] == pytest.approx(math.log(rho) / 0.1, abs=1e-8)
        assert rows[law]["family_dimension"] == 0
    assert rows["ovm"]["simulation_verdict"] == "unstable" and rows["povm"]["simulation_verdict"] == "stable"
    for r in rows.values():
        assert r["agrees"] is True, r["ring"]
        # the fitted rate is the linear one to within the fit's error over 110 s
        assert r["simulated_growth_per_s"] == pytest.approx(r["linear_headway_growth_per_s"], abs=0.07)


def test_stability_experiment_open_road_in_the_linear_range_against_the_closed_form(quick):
    """OVM forced at its linear peak and at p = 10 s with a 0.1 m/s leader oscillation: the linear
    |h_1 / h_N-1| is the closed form |G(z)|^8 (see the Table 1 test), and the measured amplification of
    the run (std ratio over whole periods) and its fitted gain are that value to 1 %; above 1 at both."""
    _, res = quick
    ovm = {r["law"]: r for r in res["experiments"]["stability"]["numbers"]["open_road"]}["ovm"]
    vp = float(make_optimal_velocity(load_scenario(_exp("open_ovm")).optimal_velocity, 5.0).derivative(22.0))
    a, dt = 1.2, 0.1
    assert not ovm["linear_string_stable"] and ovm["linear_peak"] > 1
    for which in ("peak", "paper"):
        f = ovm[which]
        z = cmath.exp(1j * f["omega"] * dt)
        G = a * vp / (2 * (z - 1) ** 2 / (dt * dt * (z + 1)) + 2 * a * (z - 1) / (dt * (z + 1)) + a * vp)
        assert f["linear"] == pytest.approx(abs(G) ** 8, rel=1e-9)
        assert f["measured_amplification"] == pytest.approx(abs(G) ** 8, rel=0.01)
        assert f["fitted_gain"] == pytest.approx(abs(G) ** 8, rel=0.01)
        assert f["side_agrees"] and f["string_agrees"]
    assert ovm["peak"]["period"] == pytest.approx(2 * math.pi / ovm["linear_peak_omega"], abs=0.05)


def test_only_and_bad_names(tmp_path):
    r = platoon_cli("experiments", "--only", "nope", "--out", str(tmp_path / "x"))
    assert r.returncode == 2 and "nope" in r.stderr and "Traceback" not in r.stderr
    r = platoon_cli("experiments", "--only", "penetration", "--quick", "--out", str(tmp_path / "p"))
    assert r.returncode == 0, r.stderr
    res = json.loads((tmp_path / "p" / "results.json").read_text())
    assert list(res["experiments"]) == ["penetration"]
    r = platoon_cli("experiments", "--only", "penetration", "--quick", "--out", str(tmp_path / "p"))
    assert r.returncode == 2 and "not empty" in r.stderr


@pytest.mark.slow
def test_full_ring_wave_forms_and_follower_stopper_removes_it(tmp_path):
    out = tmp_path / "full"
    r = platoon_cli("experiments", "--only", "ring_wave", "--out", str(out), timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    n = json.loads((out / "results.json").read_text())["experiments"]["ring_wave"]["numbers"]
    assert n["before_window_s"] == [300.0, 400.0] and n["after_window_s"] == [550.0, 700.0]
    std, slowest = n["velocity_std_mps"], n["min_velocity_mps"]
    # the drivers' own wave, no disturbance: about 3 m/s, some vehicle stops, in both runs before 400 s
    assert std["before"]["idm"] > 2.0 and slowest["before"]["idm"] < 0.1
    assert n["same_before"] and std["before"]["fs"] == std["before"]["idm"]
    # v_des: the control's mean speed before engagement, rounded to 0.01 m/s
    idm = bag.read_run(out / "bags" / "ring_wave" / "ring_wave_idm")
    before = (idm.time >= 300.0 - 1e-9) & (idm.time < 400.0 - 1e-9)
    assert n["v_des_mps"] == round(float(np.mean(idm.velocity[before])), 2) == 2.31
    fs = bag.read_run(out / "bags" / "ring_wave" / "ring_wave_follower_stopper")
    assert [e["step"] for e in fs.events if e["kind"] == "controller_switched"] == [4000]
    # FollowerStopper dissipates the wave; the control keeps it
    assert std["after"]["fs"] < 0.01 and std["after"]["idm"] > 2.0
    assert slowest["after"]["fs"] == pytest.approx(n["v_des_mps"], abs=0.05)  # the ring drives at v_des
    # the wave grows from the linear instability the analysis predicts
    assert n["linear_idm_ring"]["verdict"] == "unstable" and n["linear_idm_ring"]["max_real_per_s"] > 0.01


@pytest.mark.slow
def test_ros_backend_gives_the_in_process_numbers_bit_for_bit(tmp_path):
    """The quick penetration experiment (mixed OVM/P-OVM rings) on the ROS graph: the same bags' states
    and the same results.json numbers as in process."""
    ros, local = tmp_path / "ros", tmp_path / "local"
    r = platoon_cli(
        "experiments", "--only", "penetration", "--quick", "--backend", "ros", "--out", str(ros), timeout=900
    )
    assert r.returncode == 0, r.stdout + r.stderr
    r = platoon_cli("experiments", "--only", "penetration", "--quick", "--out", str(local))
    assert r.returncode == 0, r.stderr
    a, b = (json.loads((d / "results.json").read_text())["experiments"]["penetration"] for d in (ros, local))
    assert a["numbers"] == b["numbers"]
    assert json.loads((ros / "results.json").read_text())["backend"] == "ros"
    for name in ("penetration_f000", "penetration_f050", "penetration_f100"):
        x, y = (bag.read_run(d / "bags" / "penetration" / name) for d in (ros, local))
        assert np.array_equal(x.position, y.position) and np.array_equal(x.velocity, y.velocity)


def test_the_command_lists_every_experiment():
    from platoon_ros import experiments
    from platoon_ros.commands.experiments import EXPERIMENT_NAMES

    assert tuple(experiments.EXPERIMENTS) == EXPERIMENT_NAMES
    with pytest.raises(ValueError, match="unknown experiment"):
        experiments.reproduce("/nonexistent-never-written", only=["nope"])
