"""Figures of runs: real PNG and SVG files, with the axes labelled and the data drawn."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import matplotlib.image as mpimg
import numpy as np
import pytest
from conftest import PAPER, platoon_cli

from platoon_ros import analysis, bag, engine
from platoon_ros.model.optimal_velocity import make_optimal_velocity
from platoon_ros.plots import runs
from platoon_ros.scenario import load_scenario


def _series(name: str, **over) -> analysis.Series:
    s = load_scenario(PAPER / name, [f"{k}={v}" for k, v in over.items()])
    r = engine.simulate(s)
    return analysis.series(s, r.time, r.position[:, 0], r.velocity[:, 0], r.acceleration[:, 0])


def _check(paths, *labels):
    png, svg = paths
    assert png.suffix == ".png" and svg.suffix == ".svg"
    img = mpimg.imread(png)
    assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 200
    assert float(np.std(img[..., :3])) > 0.01  # not a blank canvas
    text = svg.read_text()
    ET.fromstring(text)  # well-formed XML
    for label in labels:
        assert label in text, f"{label!r} not drawn in {svg.name}"


@pytest.fixture(scope="module")
def ring():
    return _series("sim1_1_ovm_a0p8.yaml")


def test_headway_surfaces_four_panels(tmp_path, ring):
    other = _series("sim1_1_povm_a0p8.yaml")
    paths = runs.headway_surfaces(
        [(ring, "OVM a = 0.8"), (other, "P-OVM a = 0.8"), (ring, "c"), (other, "d")], tmp_path / "surf", "Figure X"
    )
    _check(paths, "headway h_i [m]", "time t [s]", "vehicle i", "OVM a = 0.8", "P-OVM a = 0.8", "Figure X")


def test_velocity_profile_of_a_chosen_vehicle(tmp_path, ring):
    _check(
        runs.velocity_profiles([(ring, "run")], 6, tmp_path / "v6"), "velocity v_6 [m/s]", "time t [s]", "equilibrium"
    )
    with pytest.raises(ValueError, match="vehicle 13"):
        runs.velocity_profiles([(ring, "run")], 13, tmp_path / "bad")


def test_space_time_ring_and_open_road(tmp_path, ring):
    _check(runs.space_time(ring, tmp_path / "st_ring"), "x mod L [m]", "velocity [m/s]", "time t [s]")
    open_road = _series("open_ovm_a1p2_p10.yaml")
    _check(runs.space_time(open_road, tmp_path / "st_open"), "position x [m]")


def test_ov_function_and_fundamental_diagram(tmp_path):
    s = load_scenario(PAPER / "open_ovm_a1p2_p10.yaml")
    V = make_optimal_velocity(s.optimal_velocity, 5.0)
    _check(
        runs.ov_function(V, tmp_path / "f2", 5.0, 60.0),
        "optimal velocity V(h) [m/s]",
        "headway h [m]",
        "density k [veh/km]",
        "flow q [veh/h]",
    )


def test_analyze_plot_writes_the_run_figures(tmp_path):
    s = load_scenario(PAPER / "sim1_1_povm_a0p8.yaml", ["simulation.duration=20"])
    b = bag.write_run(engine.simulate(s), tmp_path / "bag")
    r = platoon_cli("analyze", str(b), "--plot", str(tmp_path / "plots"), "--vehicle", "3")
    assert r.returncode == 0, r.stderr
    d = tmp_path / "plots" / "sim1_1_povm_a0p8"
    for stem in ("headway_surface", "velocity_v3", "space_time", "headways"):
        _check([d / f"sim1_1_povm_a0p8_{stem}.png", d / f"sim1_1_povm_a0p8_{stem}.svg"])
    assert str(tmp_path / "plots") in r.stdout


def test_demo_ends_with_the_analysis_summary_and_the_plot_paths(tmp_path):
    r = platoon_cli("demo", "--backend", "inprocess", "--out", str(tmp_path / "demo"), timeout=300)
    assert r.returncode == 0, r.stderr
    tail = r.stdout[r.stdout.index("Analysis (platoon analyze") :]
    assert "growth rate [1/s]" in tail and "collisions" in tail
    growth = [line for line in tail.splitlines() if line.startswith("growth rate")][0].split()
    assert float(growth[-2]) > 0 > float(growth[-1])  # OVM grows, P-OVM decays at a = 0.8
    pngs = [line.strip() for line in tail.splitlines() if line.strip().endswith(".png")]
    assert len(pngs) == 4
    for p in pngs:
        from pathlib import Path

        _check([Path(p), Path(p).with_suffix(".svg")])
    assert r.stdout.rstrip().splitlines()[-1].strip() == pngs[-1]  # the plot paths end the output
