"""``platoon run --duration`` and ``analyze`` on a run shorter than its transient, as a user runs them."""

from __future__ import annotations

import json

from conftest import CONFIG, platoon_cli

from platoon_ros import bag

RING = CONFIG / "ring_povm.yaml"


def test_duration_is_the_simulation_duration(tmp_path):
    out = tmp_path / "short"
    proc = platoon_cli("run", str(RING), "--backend", "inprocess", "--duration", "2.5", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    run = bag.read_run(out)
    assert run.scenario.simulation.duration == 2.5
    dt = run.scenario.simulation.dt
    assert list(run.step) == list(range(round(2.5 / dt) + 1))  # steps 0..25 at dt 0.1


def test_duration_wins_over_a_set_and_a_bad_one_names_the_key(tmp_path):
    out = tmp_path / "both"
    proc = platoon_cli(
        "run",
        str(RING),
        "--backend",
        "inprocess",
        "--set",
        "simulation.duration=9",
        "--duration",
        "1",
        "--out",
        str(out),
    )
    assert proc.returncode == 0, proc.stderr
    assert bag.read_run(out).scenario.simulation.duration == 1.0
    bad = platoon_cli("run", str(RING), "--backend", "inprocess", "--duration", "-1", "--out", str(tmp_path / "bad"))
    assert bad.returncode == 2
    assert len(bad.stderr.strip().splitlines()) == 1 and "simulation.duration" in bad.stderr, bad.stderr
    assert not (tmp_path / "bad").exists()


def _metrics(out) -> dict:
    proc = platoon_cli("analyze", str(out), "--json")
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)[0]


def test_a_run_shorter_than_the_transient_has_undefined_windowed_metrics(tmp_path):
    short, long_ = tmp_path / "short", tmp_path / "long"
    for out, seconds in ((short, "5"), (long_, "12")):
        proc = platoon_cli("run", str(RING), "--backend", "inprocess", "--duration", seconds, "--out", str(out))
        assert proc.returncode == 0, proc.stderr
    m = _metrics(short)  # 5 s < the default transient of 10 s
    for key in ("headway_std_m", "headway_peak_to_peak_m", "growth_rate_per_s", "stable", "amplification"):
        assert m[key] is None, key
    assert m["headway_std_by_vehicle_m"] == [None] * m["vehicles"]
    assert m["min_headway_m"] is not None  # whole-run metrics stay defined
    table = platoon_cli("analyze", str(short), str(long_)).stdout
    std_row = next(line for line in table.splitlines() if line.startswith("headway std [m]")).split()
    assert std_row[-2] == "-" and std_row[-1] != "-", table  # the short run "-", the 12 s run a number
    assert _metrics(long_)["headway_std_m"] is not None
    # the same bag with a transient it reaches: defined again
    again = json.loads(platoon_cli("analyze", str(short), "--json", "--transient", "2").stdout)[0]
    assert isinstance(again["headway_std_m"], float)
