"""Figures of runs: real PNG and SVG files, with the axes labelled and the data drawn."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import matplotlib.image as mpimg
import numpy as np
import pytest
from conftest import PAPER, platoon_cli

from platoon_ros import analysis, bag, engine
from platoon_ros.model import spec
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
    _check(paths, "headway $h_i$ [m]", "time t [s]", "vehicle i", "OVM a = 0.8", "P-OVM a = 0.8", "Figure X")


def test_velocity_profile_of_a_chosen_vehicle(tmp_path, ring):
    _check(
        runs.velocity_profiles([(ring, "run")], 6, tmp_path / "v6"),
        "velocity $v_{6}$ [m/s]",
        "time t [s]",
        "equilibrium",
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


# --- the research figures: rendered labels, no overlaps -----------------------------------------

import re  # noqa: E402

from matplotlib.text import Text  # noqa: E402

from platoon_ros.plots import research  # noqa: E402


def _texts(fig) -> list[tuple[Text, object]]:
    """Every text drawn: titles, axis and colour-bar labels, legends, and the tick labels of the ticks
    inside each axis' view (matplotlib keeps invisible off-view ticks as Text too), each with its panel."""
    fig.canvas.draw()
    ticks, shown = set(), []
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis) + ((ax.zaxis,) if hasattr(ax, "zaxis") else ()):
            lo, hi = sorted(axis.get_view_interval())
            span = (hi - lo) * 1e-9
            for tick in axis.get_major_ticks() + axis.get_minor_ticks():
                labels = (tick.label1, tick.label2)
                ticks.update(id(t) for t in labels)
                if ax.get_visible() and lo - span <= tick.get_loc() <= hi + span:
                    shown += [(t, ax) for t in labels if t.get_visible() and t.get_text().strip()]
    others = [
        (t, t.axes)
        for t in fig.findobj(Text)
        if id(t) not in ticks and t.get_visible() and t.get_text().strip() and (t.axes is None or t.axes.get_visible())
    ]
    return others + shown


def _outside_math(text: str) -> str:
    return re.sub(r"\$[^$]*\$", "", text)


def _capture(monkeypatch) -> list:
    """Keep every figure the research module saves, drawn, with its text boxes (the real save still runs)."""
    seen = []
    real = research.save

    def keep(fig, stem, dpi=None):
        seen.append([(t.get_text(), t.get_window_extent(), id(owner)) for t, owner in _texts(fig)])
        return real(fig, stem, dpi)

    monkeypatch.setattr(research, "save", keep)
    return seen


def _assert_readable(boxes, across_panels_only: bool = False) -> None:
    """No unrendered subscript; no two texts' boxes overlapping (by more than a pixel). A 3-D panel
    places its own rotated labels, whose upright boxes cross its ticks: ``across_panels_only`` then
    compares only texts of different panels (boxes are (text, extent, owner axes id))."""
    for text, *_ in boxes:
        assert "_{" not in _outside_math(text), f"unrendered subscript in {text!r}"
        assert not re.search(r"\b[a-zA-Z]_[a-zA-Z0-9]\b", _outside_math(text)), f"literal subscript in {text!r}"
    for n, (t1, b1, *o1) in enumerate(boxes):
        for t2, b2, *o2 in boxes[n + 1 :]:
            if across_panels_only and o1 == o2:
                continue
            overlap_w = min(b1.x1, b2.x1) - max(b1.x0, b2.x0)
            overlap_h = min(b1.y1, b2.y1) - max(b1.y0, b2.y0)
            assert overlap_w <= 1.0 or overlap_h <= 1.0, f"{t1!r} overlaps {t2!r}"


def test_paper_multi_panel_figures_have_no_overlapping_labels(tmp_path, ring, monkeypatch):
    """The paper's four-panel velocity profiles, headway surfaces and the OV function (2 panels)."""
    seen = []
    real = runs.save

    def keep(fig, stem, dpi=None):
        seen.append([(t.get_text(), t.get_window_extent(), id(owner)) for t, owner in _texts(fig)])
        return real(fig, stem, dpi)

    monkeypatch.setattr(runs, "save", keep)
    other = _series("sim1_1_povm_a0p8.yaml")
    panels = [(ring, "a = 0.4"), (other, "a = 0.8"), (ring, "a = 1.6"), (other, "a = 2.4")]
    runs.velocity_profiles(panels, 6, tmp_path / "v", "Figure 13: Velocity profile of the 6th vehicle, OVM")
    V = make_optimal_velocity(spec.OptimalVelocity("cosine", {"h_min": 7.0, "h_max": 37.0, "v_max": 20.0}), 5.0)
    runs.ov_function(V, tmp_path / "ov", 5.0, 60.0, "Figure f1: Optimal velocity function")
    runs.headway_surfaces(panels, tmp_path / "h", "Figure 11: Headway profile of OVM")
    _assert_readable(seen[0])
    _assert_readable(seen[1])
    _assert_readable(seen[2], across_panels_only=True)


def test_heatmaps_four_panels_render_without_overlaps(tmp_path, ring, monkeypatch):
    seen = _capture(monkeypatch)
    other = _series("sim1_1_povm_a0p8.yaml")
    panels = [(ring, "OVM a = 0.8"), (other, "P-OVM a = 0.8"), (ring, "OVM again"), (other, "P-OVM again")]
    paths = research.headway_heatmaps(panels, tmp_path / "heat", "four heat maps")
    _check(paths, "headway $h_i$ [m]", "time $t$ [s]", "vehicle $i$", "OVM a = 0.8", "four heat maps")
    paths = research.headway_heatmaps(panels, tmp_path / "heat2", "own scales", shared_scale=False)
    _check(paths, "own scales")
    for boxes in seen:
        _assert_readable(boxes)
    labels = [t for t, *_ in seen[0]]
    assert labels.count("headway $h_i$ [m]") == 1  # one shared colour bar
    assert [t for t, *_ in seen[1]].count("headway $h_i$ [m]") == 4


def test_the_heat_map_colours_are_the_headways(tmp_path, ring, monkeypatch):
    """The one panel's colour mesh holds exactly the run's headways (vehicle by time), bit for bit."""
    from matplotlib.collections import QuadMesh

    figs = []
    real = research.save
    monkeypatch.setattr(research, "save", lambda fig, stem, dpi=None: (figs.append(fig), real(fig, stem, dpi))[1])
    research.headway_heatmaps([(ring, "x")], tmp_path / "one")
    (mesh,) = [c for c in figs[0].axes[0].collections if isinstance(c, QuadMesh)]
    stride = max(1, ring.time.size // research.HEATMAP_COLUMNS)
    expected = ring.headway[::stride].T  # rows: vehicles 1..N, columns: time
    got = np.asarray(mesh.get_array()).reshape(expected.shape)
    assert np.array_equal(got, expected)
    assert float(expected.max() - expected.min()) > 1.0  # the unstable OVM ring: the map has contrast


def test_spectra_gamma_amplification_and_series_figures(tmp_path, monkeypatch):
    seen = _capture(monkeypatch)
    lam = np.array([-0.5 + 1j, -0.5 - 1j, 0.1 + 0.3j])
    mu = np.exp(lam * 0.1)
    _check(
        research.eigenvalue_spectra({"a": (lam, mu), "b": (lam * 2, None)}, tmp_path / "eig", 0.1, "spectra"),
        r"$\mathrm{Re}\,\lambda$ [1/s]",
        "spectra",
    )
    w = np.geomspace(0.01, 10, 50)
    _check(
        research.gamma_curves({"ovm": (w, 1 / (1 + w)), "x": (w, 1 + 0 * w)}, tmp_path / "g"), r"$|\Gamma(i\omega)|$"
    )
    _check(
        research.amplification_by_vehicle({"ovm": [3.0, 2.0, 1.0], "povm": [0.1, 0.5, 1.0]}, tmp_path / "amp"),
        r"$\sigma(h_i)\, /\, \sigma(h_{N-1})$",
    )
    _check(
        research.series_against([0, 0.5, 1], [("rate", {"sim": [0.1, None, -0.1]})], tmp_path / "s", "fraction"),
        "fraction",
    )
    for boxes in seen:
        _assert_readable(boxes)


def test_overlap_check_catches_overlapping_labels():
    """The check above fails on a figure whose panels' labels do collide (no constrained layout)."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(3, 2))
    for ax in axes.flat:
        ax.set_xlabel("a long label for time")
        ax.set_title("a long title of the panel")
    boxes = [(t.get_text(), t.get_window_extent(), id(owner)) for t, owner in _texts(fig)]
    plt.close(fig)
    with pytest.raises(AssertionError, match="overlaps"):
        _assert_readable(boxes)
    with pytest.raises(AssertionError, match="subscript"):
        _assert_readable([("h_{N-1}", boxes[0][1])])


def test_run_figures_labels_are_mathtext(tmp_path, ring):
    paths = runs.headway_series(ring, tmp_path / "hs")
    _check(paths, "headway $h_i$ [m]", "$h_{1}$")
    assert "headway h_i" not in paths[1].read_text()


def test_research_figures_are_written_at_100_dpi(tmp_path):
    """The research figures go into reports and the docs: their PNGs carry 100 dpi (small files)."""
    from PIL import Image

    w = np.geomspace(0.01, 10.0, 50)
    paths = research.gamma_curves({"law": (w, 1.0 / (1.0 + w))}, tmp_path / "g", "one curve")
    png = next(p for p in paths if p.suffix == ".png")
    with Image.open(png) as im:
        assert im.info["dpi"] == pytest.approx((100.0, 100.0), abs=0.1)
