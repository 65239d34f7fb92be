"""``platoon paper --backend inprocess``: every experiment, figure and Table 1, and every claim holds."""

from __future__ import annotations

import csv
import json
import re

import pytest
from conftest import PAPER, platoon_cli

from platoon_ros import paper


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper") / "out"
    r = platoon_cli("paper", "--out", str(out), timeout=600)
    return out, r


def test_paper_completes_and_every_claim_holds(paper_run):
    out, r = paper_run
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr
    claims = json.loads((out / "claims.json").read_text())
    assert claims["all_hold"] is True
    gating = [c for c in claims["claims"] if c["gating"]]
    assert {c["id"] for c in gating} == {
        "ovm_stability",
        "povm_stability",
        "tovm_criterion",
        "tovm_beats_fovm",
        "open_road_ordering",
    }
    assert all(c["holds"] for c in gating), [c for c in gating if not c["holds"]]
    report = (out / "report.md").read_text()
    assert "**Verdict: every claim holds**" in report
    assert report.count("Supported by this run: **yes**") >= 5
    for c in gating:
        assert c["text"] in report
    assert "HOLDS" in r.stdout and "report:" in r.stdout


def test_paper_writes_every_figure_and_bag(paper_run):
    out, _ = paper_run
    claims = json.loads((out / "claims.json").read_text())
    assert claims["missing_figures"] == []
    for spec in paper.FIGURES:
        for ext in ("png", "svg"):
            f = out / "figures" / f"fig_{spec.id}.{ext}"
            assert f.is_file() and f.stat().st_size > 5000, f
        assert f"figures/fig_{spec.id}.png" in (out / "report.md").read_text()
    bags = sorted(p.name for p in (out / "bags").iterdir())
    assert len(bags) == 32
    # the bags are real rosbag2 bags that an independent reader opens
    from rosbags.highlevel import AnyReader

    with AnyReader([out / "bags" / "sim1_1_ovm_a0p4"]) as reader:
        states = [c for c in reader.connections if c.topic == "/world/states"]
        assert sum(1 for _ in reader.messages(connections=states)) == 601


def test_table1_beside_the_paper_with_ratios(paper_run):
    out, _ = paper_run
    rows = list(csv.DictReader(open(out / "table1.csv")))
    assert len(rows) == 8
    metrics = json.loads((out / "metrics.json").read_text())
    for row in rows:
        a, p = float(row["a"]), int(row["period_s"])
        assert float(row["paper_m"]) == paper.PAPER_TABLE1[(a, p)]
        ours = metrics[f"open_povm_a{str(a).replace('.', 'p')}_p{p}"]["headway_std_m"]
        assert float(row["ours_m"]) == pytest.approx(ours, rel=1e-5)
        assert float(row["ratio"]) == pytest.approx(ours / paper.PAPER_TABLE1[(a, p)], rel=1e-5)
    report = (out / "report.md").read_text()
    assert "Where they differ" in report
    assert re.search(r"\| 1\.2 \| 5 \| 0\.5055 \| \d+\.\d{4} \| \d+\.\d{3} \|", report)


def _metrics(out):
    return json.loads((out / "metrics.json").read_text())


def _scenarios():
    return paper.load_scenarios(paper.paper_config_dir())


def test_claims_can_fail(paper_run):
    out, _ = paper_run
    scenarios = _scenarios()
    m = _metrics(out)
    m["sim1_1_ovm_a2p4"]["growth_rate_per_s"] = 0.05  # as if OVM at 2.4 grew
    m["open_povm_a2p4_p10"]["headway_std_m"] = 99.0  # as if a = 2.4 oscillated more at p = 10
    m["sim1_3_fovm_a0p2_b0p4"]["growth_rate_per_s"] = -0.05
    claims = {c.id: c for c in paper.evaluate_claims(m, scenarios)}
    assert not claims["ovm_stability"].holds
    assert not claims["open_road_ordering"].holds
    assert not claims["tovm_beats_fovm"].holds
    assert claims["povm_stability"].holds and claims["tovm_criterion"].holds


def test_tovm_claim_fails_when_the_simulation_contradicts_the_criterion(paper_run):
    out, _ = paper_run
    m = _metrics(out)
    m["sim1_2_tovm_a0p1_b0p5"]["growth_rate_per_s"] = 0.02  # criterion says stable
    claims = {c.id: c for c in paper.evaluate_claims(m, _scenarios())}
    assert not claims["tovm_criterion"].holds


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--backend", "nope"], "invalid choice"),
        ([], "required"),
    ],
)
def test_paper_usage_errors(args, needle):
    r = platoon_cli("paper", *args)
    assert r.returncode == 2 and needle in r.stderr and "Traceback" not in r.stderr


def test_paper_refuses_a_non_empty_out(tmp_path):
    (tmp_path / "x").write_text("keep me")
    r = platoon_cli("paper", "--out", str(tmp_path))
    assert r.returncode == 2 and "not empty" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert (tmp_path / "x").read_text() == "keep me"


@pytest.mark.slow
def test_paper_on_the_ros_backend(tmp_path):
    r = platoon_cli(
        "paper",
        "--out",
        str(tmp_path / "ros"),
        "--backend",
        "ros",
        timeout=3000,
        env={"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"},
    )
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    claims = json.loads((tmp_path / "ros" / "claims.json").read_text())
    assert claims["backend"] == "ros" and claims["all_hold"]
    # every bag the claims were read from equals, bit for bit, the engine's run of its file
    from platoon_ros import bag, engine
    from platoon_ros.scenario import load_scenario

    files = sorted(PAPER.glob("*.yaml"))
    assert len(files) == 32
    for f in files:
        s = load_scenario(f)
        rec, ref = bag.read_run(tmp_path / "ros" / "bags" / s.name), engine.simulate(s)
        assert rec.complete and len(rec.step) == ref.position.shape[0], f.name
        for name in ("position", "velocity", "acceleration"):
            assert getattr(rec, name).tobytes() == getattr(ref, name)[:, 0].tobytes(), (f.name, name)
