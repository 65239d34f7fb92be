"""The Python API (``platoon_ros.api``) against the CLI a user runs, and the example study.

The references are independent of the API: ``platoon run``/``analyze --json``/``stability --json``
as subprocesses, and headways computed here from positions by hand.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from conftest import CONFIG, REPO, platoon_cli

from platoon_ros import api
from platoon_ros.errors import InputError

RING = CONFIG / "ring_povm.yaml"


def _table(stdout: str) -> list[dict]:
    lines = stdout.strip().splitlines()
    head = lines[0].split("\t")
    return [dict(zip(head, line.split("\t"))) for line in lines[1:]]


def _example_rows(tmp_path, *args: str, timeout: float) -> list[dict]:
    """``examples/experiment.py --a 0.6,1.4 ARGS`` run as a user runs it: its table, checked for its four rows."""
    got = subprocess.run(
        [sys.executable, str(REPO / "examples" / "experiment.py"), "--a", "0.6,1.4", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=tmp_path,
    )
    assert got.returncode == 0, got.stderr
    rows = _table(got.stdout)
    assert [(r["model"], float(r["a"])) for r in rows] == [("ovm", 0.6), ("ovm", 1.4), ("povm", 0.6), ("povm", 1.4)]
    return rows


@pytest.mark.slow  # nine CLI processes
def test_example_study_prints_what_the_cli_computes(tmp_path):
    rows = _example_rows(tmp_path, timeout=120)
    bags = []
    for r in rows:
        out = tmp_path / f"{r['model']}_{r['a']}"
        sets = ["--set", f"model.type={r['model']}", "--set", f"model.a={r['a']}"]
        ran = platoon_cli("run", str(RING), *sets, "--out", str(out))
        assert ran.returncode == 0, ran.stderr
        bags.append(str(out))
        st = platoon_cli("stability", str(RING), *sets, "--json")
        assert st.returncode == 0, st.stderr
        cont = json.loads(st.stdout)["continuous"]
        assert float(r["max_real_part"]) == cont["max_real_part"]  # the same bits, printed by repr
        assert r["predicted"] == cont["verdict"]
    an = platoon_cli("analyze", "--json", *bags)
    assert an.returncode == 0, an.stderr
    for r, m in zip(rows, json.loads(an.stdout)):
        assert float(r["growth_rate_per_s"]) == m["growth_rate_per_s"]
        assert r["measured"] == {True: "stable", False: "unstable", None: "neutral"}[m["stable"]]
    # the paper's claim the study shows: OVM grows the wave on this ring, P-OVM damps it
    assert [r["measured"] for r in rows] == ["unstable", "unstable", "stable", "stable"]


@pytest.mark.slow  # a local Dask cluster in a subprocess, then eight runs here
def test_example_as_one_sweep_prints_the_rows_of_single_api_runs(tmp_path):
    """`examples/experiment.py --sweep DIR`: the study as one api.sweep (a real local Dask cluster,
    one worker). Every row printed equals api.analyze(api.run(...)) and api.stability(...) of that
    run's scenario, run here one at a time; the table is the sweep's own results.parquet."""
    import pyarrow.parquet as pq

    rows = _example_rows(tmp_path, "--sweep", str(tmp_path / "sw"), timeout=180)
    assert pq.read_table(tmp_path / "sw" / "results.parquet").num_rows == 4
    for r in rows:
        s = api.load_scenario(RING, {"model.type": r["model"], "model.a": float(r["a"])})
        one = api.analyze(api.run(s))
        assert float(r["growth_rate_per_s"]) == one["growth_rate_per_s"], r  # printed by repr: the same bits
        assert r["measured"] == {True: "stable", False: "unstable", None: "neutral"}[one["stable"]]
        cont = api.stability(s)["continuous"]
        assert float(r["max_real_part"]) == cont["max_real_part"] and r["predicted"] == cont["verdict"]
    assert [r["measured"] for r in rows] == ["unstable", "unstable", "stable", "stable"]


def test_api_sweep_of_a_mapping_and_its_bad_input(tmp_path):
    done = api.sweep(
        {"scenario": str(RING), "set": {"simulation.duration": 5}, "axes": {"model.a": [0.8]}},
        tmp_path / "o",
        workers=1,
    )
    assert done.table == tmp_path / "o" / "results.parquet" and done.runs == 1 and done.computed == 1
    (row,) = done.rows()
    one = api.analyze(api.run(api.load_scenario(RING, {"simulation.duration": 5, "model.a": 0.8})))
    assert row["model.a"] == 0.8 and row["min_headway_m"] == one["min_headway_m"]
    for bad, says in (
        (42, "give a sweep file path or a mapping"),
        ({"axes": {"model.a": [1]}}, "scenario: missing"),
        ({"scenario": str(RING), "nope": 1}, "unknown key 'nope'"),
    ):
        with pytest.raises(InputError) as info:
            api.sweep(bad, tmp_path / "bad")
        assert says in str(info.value) and "\n" not in str(info.value)
    with pytest.raises(InputError, match="--workers"):
        api.sweep({"scenario": str(RING)}, tmp_path / "bad", workers=0)
    assert not (tmp_path / "bad").exists()


def test_run_returns_the_bag_bit_for_bit_and_analyze_equals_the_cli(tmp_path):
    s = api.load_scenario(RING, ["model.a=1.2", "simulation.duration=20.0"])
    run = api.run(s, out=tmp_path / "bag")
    assert run.ok and run.exit_status == 0 and run.bag == tmp_path / "bag"
    back = api.read_run(tmp_path / "bag")
    for name in ("time", "position", "velocity", "acceleration", "headway"):
        a, b = getattr(run, name), getattr(back, name)
        assert a.shape == (201, 12) if name != "time" else a.shape == (201,)
        assert a.tobytes() == b.tobytes(), name
    # headways by hand: the vehicle ahead's position minus one's own, the leader's wrapped on the ring
    x = back.position
    ahead = np.concatenate([x[:, 1:], x[:, :1] + 264.0], axis=1)
    assert np.allclose(back.headway, ahead - x, rtol=0, atol=1e-9)
    assert back.time[-1] == 20.0 and back.time[1] == 0.1
    cli = json.loads(platoon_cli("analyze", "--json", str(tmp_path / "bag")).stdout)[0]
    assert api.analyze(back) == cli
    assert api.analyze(run) == cli


def test_run_without_out_keeps_no_bag_and_stability_matches_the_cli():
    s = api.load_scenario({"name": "mini", "vehicles": {"count": 6}, "road": {"type": "ring", "length": 132.0}})
    run = api.run(s)
    assert run.bag is None and run.count == 6 and run.position.shape[1] == 6
    rep = api.stability(s)
    assert rep["N"] == 6 and rep["road"] == "ring" and rep["criterion"]["V_prime"] > 0
    cli = platoon_cli("stability", str(RING), "--json")
    assert cli.returncode == 0
    assert api.stability(RING) == json.loads(cli.stdout)


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda: api.load_scenario(42), "give a file path or a mapping"),
        (lambda: api.load_scenario(RING, {"model.a": math.nan}), "not a plain finite value"),
        (lambda: api.load_scenario(RING, {"model.nope": 1}), "model.nope"),
        (lambda: api.load_scenario("/nonexistent/s.yaml"), "/nonexistent/s.yaml"),
        (lambda: api.run(RING, backend="gazebo"), "backend 'gazebo'"),
        (lambda: api.run(RING, domain_id=3), "no ROS options"),
        (lambda: api.run(RING, backend="ros", colour=1), "unknown option(s) colour"),
        (lambda: api.run(RING, backend="ros", step_timeout=-3.0), "step"),
        (lambda: api.read_run("/nonexistent/bag"), "/nonexistent/bag"),
        (lambda: api.analyze("/nonexistent/bag", transient=-1.0), "transient"),
        (
            # a lag: only the numerical linearisation covers it, which has no critical delays
            lambda: api.stability(api.load_scenario(RING, {"dynamics.tau": 0.5}), critical_delays=True),
            "critical delays",
        ),
    ],
)
def test_bad_input_is_one_line_input_error(call, message):

    with pytest.raises(InputError) as info:
        call()
    assert message in str(info.value) and "\n" not in str(info.value)


def test_an_out_holding_a_file_the_tool_did_not_write_is_refused_and_kept(tmp_path):
    (tmp_path / "notes.txt").write_text("mine", encoding="utf-8")
    for force in (False, True):
        with pytest.raises(InputError) as info:
            api.run(RING, out=tmp_path, force=force)
        assert str(tmp_path) in str(info.value) and "\n" not in str(info.value)
    assert (tmp_path / "notes.txt").read_text(encoding="utf-8") == "mine"
    api.run(RING, out=tmp_path / "bag")
    with pytest.raises(InputError):  # a bag there already: only with force
        api.run(RING, out=tmp_path / "bag")
    again = api.run(RING, out=tmp_path / "bag", force=True)  # a bag this tool wrote: replaced with --force
    assert again.bag == tmp_path / "bag" and api.read_run(tmp_path / "bag").complete


def test_import_platoon_ros_stays_light_and_reexports_the_api():
    code = (
        "import sys, platoon_ros; light = 'numpy' not in sys.modules and 'rclpy' not in sys.modules; "
        "from platoon_ros import api; print(light, platoon_ros.run is api.run, platoon_ros.Run is api.Run)"
    )
    got = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert got.stdout.split() == ["True", "True", "True"], got.stderr


@pytest.mark.slow
def test_ros_backend_run_equals_the_engine_bit_for_bit():
    s = api.load_scenario(RING, ["simulation.duration=3.0", "vehicles.count=4", "road.length=88.0"])
    ros = api.run(s, backend="ros", time_mode="lockstep")
    ref = api.run(s)
    assert ros.status == "ok" and ros.exit_status == 0 and ros.complete and ros.bag is None
    for name in ("time", "position", "velocity", "acceleration"):
        assert getattr(ros, name).tobytes() == getattr(ref, name).tobytes(), name


def test_stability_of_a_law_beyond_the_paper_equals_the_cli():
    cli = platoon_cli("stability", str(RING), "--set", "model={type: idm}", "--json")
    assert cli.returncode == 0, cli.stderr
    rep = api.stability(api.load_scenario(RING, {"model": {"type": "idm"}}))
    assert rep == json.loads(cli.stdout) and rep["method"].startswith("numerical linearisation")
    with pytest.raises(InputError, match="critical delays: only for the paper's laws"):
        api.stability(api.load_scenario(RING, {"model": {"type": "idm"}}), critical_delays=True)
