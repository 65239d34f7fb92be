"""``platoon stability`` as a user runs it, its figures, and one delayed case on the ROS runtime (slow)."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import xml.etree.ElementTree as ET

import numpy as np
import pytest
import yaml
from conftest import CONFIG, PAPER, VENV_BIN, platoon_cli

from platoon_ros.model import delay as dl
from platoon_ros.model import stability as st
from platoon_ros.model.optimal_velocity import CosineOV
from platoon_ros.model.platoon import Platoon, headways

COSINE = CosineOV(7.0, 37.0, 20.0)


def _json(*args):
    proc = platoon_cli("stability", *args, "--json")
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def test_ring_report_text_and_json_agree_with_the_model():
    proc = platoon_cli("stability", str(PAPER / "sim1_1_ovm_a1p6.yaml"))
    assert proc.returncode == 0, proc.stderr
    assert "-> unstable" in proc.stdout and "Theorem 3.1" in proc.stdout
    r = _json(str(PAPER / "sim1_1_ovm_a1p6.yaml"))
    assert r["continuous"]["max_real_part"] == pytest.approx(
        st.ring_max_real_part("ovm", 1.6, 0.0, 12, math.pi / 3), abs=1e-12
    )
    assert r["continuous"]["verdict"] == "unstable" and r["discrete"]["verdict"] == "unstable"
    assert r["discrete"]["spectral_radius"] == pytest.approx(
        st.ring_spectral_radius("ovm", 1.6, 0, 12, math.pi / 3, 0.1), abs=1e-12
    )
    assert r["criterion"]["agrees_with_finite_N"] is True


def test_tovm_report_says_where_finite_n_disagrees():
    r = _json(str(PAPER / "sim1_3_tovm_a0p8_b0p4.yaml"))
    assert r["continuous"]["verdict"] == "stable"
    assert r["criterion"]["stable"] is False and r["criterion"]["agrees_with_finite_N"] is False
    proc = platoon_cli("stability", str(PAPER / "sim1_3_tovm_a0p8_b0p4.yaml"))
    assert "DISAGREES" in proc.stdout


def test_delayed_scenario_answers_for_that_delay():
    r = _json(str(PAPER / "sim1_1_povm_a0p8.yaml"), "--set", "network.leader.delay=1.5")
    assert r["delay"]["leader"] == {"seconds": 1.5, "steps": 15}
    assert r["equilibrium"]["uniform"] is False
    terms = st.platoon_terms("povm", 0.8, 0.0, 12, True, 264.0)
    lin = st.linearise_about(terms, COSINE, {"leader": 1.5}, ring_length=264.0)
    assert r["equilibrium"]["velocity"] == pytest.approx(lin.equilibrium.velocity, abs=1e-12)
    assert r["continuous"]["max_real_part"] == pytest.approx(dl.rightmost_roots(lin).max_real_part, abs=1e-10)
    assert r["discrete"]["spectral_radius"] == pytest.approx(st.spectral_radius(lin, 0.1), abs=1e-12)
    assert "Chebyshev" in r["continuous"]["method"] and r["discrete"]["state_dimension"] == 24 + 15


def test_critical_and_safe_delay_options(tmp_path):
    scen = tmp_path / "small.yaml"
    scen.write_text(
        yaml.safe_dump(
            {
                "road": {"type": "ring", "length": 66.0},
                "vehicles": {"count": 3},
                "model": {"type": "tovm", "a": 0.5, "b": 0.2},
            }
        )
    )
    r = _json(str(scen), "--critical-delay")
    cd = r["critical_delay"]["leader"]
    terms = st.platoon_terms("tovm", 0.5, 0.2, 3, True, 66.0)
    assert cd["continuous"] == pytest.approx(
        dl.critical_delay(terms, COSINE, "leader", {"ring_length": 66.0}).value, abs=1e-5
    )
    assert cd["discrete_steps"] == 11
    r = _json(str(PAPER / "sim1_1_povm_a0p4.yaml"), "--safe-delay")
    assert 0 < r["safe_delay"]["steps"][0] < 300


def test_open_road_report():
    r = _json(str(PAPER / "open_ovm_a1p2_p10.yaml"))
    assert r["road"] == "open" and "criterion" not in r
    s = r["string"]
    assert s["string_stable"] is False and s["head_to_tail_max"] > 1.0  # a = 1.2 < 2 V_I' = 2
    assert s["linear_range"] is True and len(s["predicted_headway_amplitude_discrete"]) == 9
    r = _json(str(PAPER / "open_povm_a2p4_p10.yaml"))
    assert r["string"]["string_stable"] is True


def test_measure_compares_a_bag_with_the_prediction(tmp_path):
    from platoon_ros import bag, engine
    from platoon_ros.scenario import load_scenario

    path = PAPER / "open_ovm_a2p4_p15.yaml"
    bag.write_run(engine.simulate(load_scenario(path)), tmp_path / "run")
    r = _json(str(path), "--measure", str(tmp_path / "run"))
    assert max(abs(e) for e in r["measured"]["relative_error"]) < 1e-6  # OVM: exactly linear, transient gone
    proc = platoon_cli("stability", str(PAPER / "sim1_1_povm_a0p8.yaml"), "--measure", str(tmp_path / "run"))
    assert proc.returncode == 2 and "only open-road" in proc.stderr


@pytest.mark.parametrize(
    "args, message",
    [
        (["no_such.yaml"], "no such file"),
        ([str(CONFIG / "ring_povm.yaml"), "--set", "model.a=-1"], "model.a"),
        ([str(CONFIG / "ring_povm.yaml"), "--set", "network.leader.delay=abc"], "network.leader.delay"),
        ([str(CONFIG / "ring_povm.yaml"), "--bogus"], "unrecognized arguments"),
        ([str(PAPER / "open_ovm_a1p2_p10.yaml"), "--measure", "/nonexistent/bag"], "no such file"),
        ([str(PAPER / "open_ovm_a1p2_p10.yaml"), "--set", "leader.v0=40"], "no follower gap has V(g)"),
    ],
)
def test_bad_input_is_one_line_exit_2(args, message):
    proc = platoon_cli("stability", *args)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr


def _check_figures(paths):
    for p in paths:
        assert p.stat().st_size > 1000
        if p.suffix == ".png":
            assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        else:
            assert ET.parse(p).getroot().tag.endswith("svg")


def test_neutral_lines_figure_and_data(tmp_path):
    from platoon_ros.plots import stability as figs

    _check_figures(figs.neutral_lines_figure(tmp_path / "s1"))
    vp, S, grids = figs.neutral_lines_data(resolution=41)
    # the finite-N zero contour lies below the closed-form line for b = 0 (finite N is more stable)
    j = np.argmin(np.abs(vp - math.pi / 3))
    column = grids[0.0][:, j]
    crossing = S[np.argmax(column < 0)]
    assert 1.8 < crossing < 2.0 * math.pi / 3


def test_stability_figures(tmp_path):
    from platoon_ros import safe_delay
    from platoon_ros.plots import stability as figs
    from platoon_ros.scenario import load_scenario

    paths = figs.heatmap_ab_figure(tmp_path / "ab", resolution=21)
    paths += figs.heatmap_ha_figure(tmp_path / "ha", COSINE, "ovm", resolution=21)
    cases = [dict(label="tovm N=3", model="tovm", b=0.2, N=3, ring_length=66.0, link="leader")]
    paths += figs.critical_delay_figure(tmp_path / "tau", COSINE, cases, [0.5, 0.9], tau_max=4.0)
    s = load_scenario(PAPER / "sim1_1_povm_a0p4.yaml")
    paths += figs.safe_delay_figure(tmp_path / "safe", {"P-OVM": safe_delay.safe_delay(s, [0.2, 1.6], 0.0)})
    V_I = Platoon.from_scenario(load_scenario(PAPER / "open_ovm_a1p2_p10.yaml")).V
    lin = st.linearise_about(st.platoon_terms("ovm", 1.2, 0.0, 10, False), V_I, leader_velocity=15.0)
    paths += figs.frequency_response_figure(tmp_path / "g", {"ovm": lin})
    assert len(paths) == 10
    _check_figures(paths)


def test_cli_plots_open_road(tmp_path):
    proc = platoon_cli("stability", str(PAPER / "open_povm_a1p2_p10.yaml"), "--plots", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    _check_figures([tmp_path / "frequency_response.png", tmp_path / "frequency_response.svg"])


# --------------------------------------------------------------------------- the ROS runtime (slow)


@pytest.mark.slow
@pytest.mark.parametrize("steps, grows", [(6, False), (10, True)])
def test_delayed_ring_on_ros_lockstep_matches_discrete_prediction(tmp_path, steps, grows):
    """N = 3 OVM ring, every link delayed (d* = 8 steps): the ROS graph's bag decays below d*, grows above,
    at the rate of the augmented one-step map."""
    from platoon_ros import bag

    tau = steps * 0.1
    scen = tmp_path / "delayed.yaml"
    scen.write_text(
        yaml.safe_dump(
            {
                "name": "delayed",
                "road": {"type": "ring", "length": 66.0},
                "vehicles": {"count": 3},
                "model": {"type": "ovm", "a": 1.2},
                "initial": {"perturbation": {"position": [0.0, 1.0e-4], "velocity": [0.0, 1.0e-4], "seed": 3}},
                "simulation": {"dt": 0.1, "duration": 200.0, "time_mode": "lockstep"},
                "network": {"leader": {"delay": tau}, "predecessor": {"delay": tau}},
            }
        )
    )
    out = tmp_path / "bag"
    proc = subprocess.Popen(
        [
            str(VENV_BIN / "platoon"),
            "run",
            str(scen),
            "--backend",
            "ros",
            "--out",
            str(out),
            "--vehicles-per-process",
            "3",
            "--no-progress",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        env={**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"},
    )
    try:
        _, err = proc.communicate(timeout=900)
        assert proc.returncode == 0, err
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGTERM)  # the launcher stops its children by pid
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.kill(proc.pid, signal.SIGKILL)
                proc.wait()
    run = bag.read_run(out)
    from platoon_ros import engine
    from platoon_ros.scenario import load_scenario

    ref = engine.simulate(load_scenario(scen))  # the ROS run is the engine's, bit for bit
    assert run.position.tobytes() == ref.position[:, 0].tobytes()
    assert run.velocity.tobytes() == ref.velocity[:, 0].tobytes()
    terms = st.platoon_terms("ovm", 1.2, 0.0, 3, True, 66.0)
    links = {"leader": tau, "predecessor": tau}
    lin = st.linearise_about(terms, COSINE, links, ring_length=66.0)
    eq = lin.equilibrium
    h = headways(run.position, 66.0)
    E = ((h - eq.headway) ** 2).sum(axis=1) + ((run.velocity - eq.velocity) ** 2).sum(axis=1)
    late = run.time >= 100.0
    measured = np.polyfit(run.time[late], np.log(E[late]), 1)[0] / 2.0
    predicted = math.log(st.spectral_radius(lin, 0.1)) / 0.1
    assert (measured > 0) == grows
    assert measured == pytest.approx(predicted, rel=0.02)


def test_discrete_answer_uses_the_channels_whole_steps():
    """delay 0.3 s at dt = 0.5 s: the channel delays by round(0.6) = 1 step, so discrete time uses 0.5 s."""
    r = _json(str(CONFIG / "ring_povm.yaml"), "--set", "simulation.dt=0.5", "--set", "network.leader.delay=0.3")
    assert r["delay"]["leader"]["steps"] == 1
    terms = st.platoon_terms("povm", 0.8, 0.0, 12, True, 264.0)
    at_step = st.linearise_about(terms, COSINE, {"leader": 0.5}, ring_length=264.0)
    assert r["discrete"]["spectral_radius"] == pytest.approx(st.spectral_radius(at_step, 0.5), abs=1e-12)
    exact = st.linearise_about(terms, COSINE, {"leader": 0.3}, ring_length=264.0)
    assert r["continuous"]["max_real_part"] == pytest.approx(dl.rightmost_roots(exact).max_real_part, abs=1e-10)


def test_critical_delay_map():
    grid = dl.critical_delay_map("tovm", [0.3, 0.9], [0.2], 3, COSINE, 66.0, "leader", tau_max=4.0)
    assert grid.shape == (1, 2)
    assert 0.9 < grid[0, 0] < grid[0, 1] < 4.0  # more sensitivity tolerates more delay here


def test_mixed_lagged_and_cacc_scenarios_report_the_numerical_analysis():
    """Mixed (vehicles.mix), a lag (dynamics.tau) and a law with memory and broadcast commands go through
    model.linear.analyse_scenario: the CLI prints what it computes, text and JSON."""
    from platoon_ros.model import linear
    from platoon_ros.scenario import load_scenario

    cases = [
        [str(PAPER / "sim1_1_ovm_a0p8.yaml"), "--set", "vehicles.mix={model: {type: povm, a: 0.8}, fraction: 0.5}"],
        [str(PAPER / "open_ovm_a1p2_p10.yaml"), "--set", "dynamics.tau=0.4"],
        [str(CONFIG / "ring_ovm.yaml"), "--set", "model={type: cacc_ploeg}", "--set", "network.predecessor.delay=0.2"],
    ]
    got = [_json(*args) for args in cases]
    for args, r in zip(cases, got):
        ref = linear.analyse_scenario(load_scenario(args[0], args[2::2])).as_dict()
        assert r["continuous"] == ref["continuous"] and r["discrete"] == ref["discrete"]
        assert r["string"] == ref["string"] and r["vehicles"] == ref["vehicles"]
    assert got[0]["mixed"] is True and {v["lag_tau"] for v in got[1]["vehicles"][:-1]} == {0.4}
    text = platoon_cli("stability", *cases[2])
    assert text.returncode == 0 and "spectral radius" in text.stdout and "cacc_ploeg" in text.stdout
    got = platoon_cli("stability", *cases[0], "--critical-delay")
    assert got.returncode == 2 and "only for the paper's laws" in got.stderr and got.stderr.count("\n") == 1


def test_paper_law_report_carries_the_numerical_analysis():
    r = _json(str(PAPER / "sim1_1_povm_a0p8.yaml"), "--set", "network.leader.delay=1.5")
    num = r["numerical"]
    assert num["discrete"]["spectral_radius"] == pytest.approx(r["discrete"]["spectral_radius"], abs=1e-9)
    assert num["continuous"]["max_real"] == pytest.approx(r["continuous"]["max_real_part"], abs=1e-8)
