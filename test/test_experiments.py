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
from platoon_ros.model import linear
from platoon_ros.model.controllers import get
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
    for name in ("ring_wave", "penetration", "table1x"):
        exp = res["experiments"][name]
        assert exp["checks"] and all(c["holds"] for c in exp["checks"])
        for paths in exp["figures"].values():
            for p in paths:
                assert (out / p).stat().st_size > 1000
            assert any(p.endswith(".png") and p in report for p in paths)
    assert report.count("**Where this disagrees with its source:**") == 3
    assert len(list((out / "bags" / "table1x").iterdir())) == 9  # 3 laws x 3 impairments in quick mode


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


def test_penetration_linear_verdicts_match_the_closed_form_and_model_linear(quick):
    _, res = quick
    rows = {r["fraction"]: r for r in res["experiments"]["penetration"]["numbers"]["rows"]}
    assert sorted(rows) == [0.0, 0.5, 1.0]
    s = load_scenario(_exp("penetration_povm_in_ovm"))
    V = make_optimal_velocity(s.optimal_velocity, 5.0)
    vp = float(V.derivative(22.0))
    assert vp == pytest.approx(math.pi / 3, abs=1e-9)  # the paper's V'(22)
    bando = _ovm_ring_max_real(0.8, vp, 12)
    assert bando > 0 and 0.8 < 2 * vp  # Bando: unstable as a < 2 V'(h)
    assert rows[0.0]["linear_max_real_per_s"] == pytest.approx(bando, abs=1e-6)
    assert rows[0.0]["growth_rate_per_s"] > 0 and rows[1.0]["growth_rate_per_s"] < 0
    # the module's own OVM/P-OVM linearisation against model.linear on the homogeneous rings
    for model, ids in (("ovm", []), ("povm", list(range(1, 12)))):
        an = linear.analyse(get(model), {"a": 0.8}, V, 12, 264.0, 0.1, vehicle_length=5.0)
        A, P = penetration.ov_mix_matrices(0.8, vp, 12, ids, 0.1)
        cont = penetration.without_translation(np.linalg.eigvals(A), 0.0)
        disc = penetration.without_translation(np.linalg.eigvals(P), 1.0)
        assert cont.real.max() == pytest.approx(an.max_real, abs=1e-6)
        assert np.abs(disc).max() == pytest.approx(an.spectral_radius, abs=1e-9)
    assert rows[1.0]["linear_max_real_per_s"] == pytest.approx(
        linear.analyse(get("povm"), {"a": 0.8}, V, 12, 264.0, 0.1, vehicle_length=5.0).max_real, abs=1e-6
    )
    for r in rows.values():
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
    assert n["window_s"] == [300.0, 600.0] and n["kick_window_s"] == [200.0, 230.0]
    assert n["velocity_std_mps"]["idm"] > 2.0  # a stop-and-go wave: about 3 m/s
    assert n["min_velocity_mps"]["idm"] < 0.1  # some vehicle stops
    # vehicle 12's braking to a stop at 200 s starts a wave in the automated ring too ...
    assert n["kick_velocity_std_mps"]["idm_with_follower_stopper"] > 0.5
    assert n["kick_min_velocity_mps"]["idm_with_follower_stopper"] < 0.1
    # ... which FollowerStopper dissipates
    assert n["velocity_std_mps"]["idm_with_follower_stopper"] < 0.01
    assert n["min_velocity_mps"]["idm_with_follower_stopper"] == pytest.approx(3.0, abs=0.05)  # at v_des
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
