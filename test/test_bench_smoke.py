"""The benchmark runs end to end on tiny sizes and writes a well-formed table and JSON.

Not a timed test: it checks that every section produced its numbers (positive, finite, from real
runs: the rclpy floor, the ROS graph, SUMO over TraCI and libsumo, the engine, a bag), that the
targets and ratios were computed from them, and that bad flags end in one line and status 2.
"""

import json
import math
import statistics
import subprocess
import sys

from conftest import REPO

BENCH = REPO / "bench" / "run.py"


def run_bench(*args, timeout=300):
    return subprocess.run([sys.executable, str(BENCH), *args], capture_output=True, text=True, timeout=timeout)


def test_quick_benchmark_writes_every_measurement_table_and_json(tmp_path):
    done = run_bench("--quick", "--out", str(tmp_path))
    assert done.returncode == 0, done.stderr[-3000:]
    result = json.loads((tmp_path / "results.json").read_text())
    assert result["quick"] is True and not result["errors"]
    rows = {m["key"]: m for m in result["measurements"]}
    for key in (
        "floor.rclpy_round_trip",
        "floor.waitset_round_trip",
        "engine.single",
        "engine.sweep_povm",
        "analysis.total",
        "analysis.read",
        "peer.traci_n12",
        "peer.traci_subscriptions_n12",
        "peer.libsumo_n12",
        "peer.libsumo_no_control_n12",
        "runtime.n12_k12_norec",
        "runtime.n12_k12_rec",
        "startup.n12_k12_rec",
        "startup.n12_k12_norec",
    ):
        m = rows[key]
        assert m["value"] is not None and math.isfinite(m["value"]) and m["value"] > 0, m
        assert m["value"] == statistics.median(m["samples"])
    # the graph ran every step of both lengths, and the recorded run left a real bag
    runs = rows["runtime.n12_k12_rec"]["extra"]["runs"]
    assert [r["steps_done"] for r in runs] == [21, 41]
    assert all(r["bag_bytes"] > 0 for r in runs)
    assert all(r["bag_bytes"] == 0 for r in rows["runtime.n12_k12_norec"]["extra"]["runs"])
    # SUMO kept the ring intact: every vehicle still had its leader at the end
    assert "ring intact at the end: True" in rows["peer.traci_n12"]["note"]
    # targets and ratios come from this run's numbers
    targets = {t["target"]: t for t in result["targets"]}
    rec = next(t for name, t in targets.items() if name.startswith("recording cost, N = 12, 1 vehicle"))
    want = (
        100
        * (rows["runtime.n12_k12_rec"]["value"] - rows["runtime.n12_k12_norec"]["value"])
        / rows["runtime.n12_k12_norec"]["value"]
    )  # one repeat: the median of one pair is that pair
    assert math.isclose(rec["measured"], want) and rec["met"] is (want < 10.0)
    ratio = next(r for r in result["ratios"] if r["key"] == "runtime.n12_k12_rec")
    assert math.isclose(ratio["vs_traci"], rows["runtime.n12_k12_rec"]["value"] / rows["peer.traci_n12"]["value"])
    assert math.isclose(
        ratio["vs_floor"], rows["runtime.n12_k12_rec"]["value"] / rows["floor.rclpy_round_trip"]["value"]
    )
    # a configuration under another environment is its own row, and ran under it
    normal = rows["runtime.n3_k3_norec_sched_normal"]
    assert normal["value"] > 0 and "PLATOON_SCHED=normal" in normal["label"]
    # CPU by thread, read from /proc while the graph stepped: the world's and the vehicles' own
    # threads and Fast DDS's, summing to the total
    threads = rows["threads.n12_k12"]
    shares = threads["extra"]["shares"]
    assert shares["world main"] > 0 and shares["vehicle main"] > 0
    assert any(name.startswith("vehicle dds.") for name in shares)
    assert math.isclose(threads["value"], sum(shares.values()))
    md = (tmp_path / "RESULTS.md").read_text()
    assert "### CPU by thread, N = 12, 1 vehicle process(es), no recording" in md
    for heading in ("## Machine", "## Targets (issue 7)", "## Ratios (same run)", "## Every measurement"):
        assert heading in md
    assert result["machine"]["cpu"] in md and f"{result['machine']['cores']} cores" in md
    table = [line for line in md.splitlines() if line.startswith("| floor |")]
    assert len(table) == 4 and all(line.count("|") == 8 for line in table)


def test_bad_flags_are_one_line_and_status_2(tmp_path):
    done = run_bench("--only", "floor,nonsense", "--out", str(tmp_path))
    assert done.returncode == 2 and "nonsense" in done.stderr and len(done.stderr.strip().splitlines()) == 1
    done = run_bench("--repeats", "3", "--out", str(tmp_path))
    assert done.returncode == 2 and "--repeats" in done.stderr and len(done.stderr.strip().splitlines()) == 1
    done = run_bench("--quick")
    assert done.returncode == 2 and "--out" in done.stderr and len(done.stderr.strip().splitlines()) == 1
    f = tmp_path / "file"
    f.write_text("x")
    done = run_bench("--quick", "--out", str(f))
    assert done.returncode == 2 and "not a directory" in done.stderr


def test_render_keeps_the_hand_run_sections_of_results_md(tmp_path):
    """RESULTS.md is regenerated from results.json, but its "## Hand-run figures ..." sections are
    written by hand: a rewrite keeps each of them whole, in order, after the machine section."""
    (tmp_path / "results.json").write_text((REPO / "bench" / "results.json").read_text())
    hand = [
        "## Hand-run figures, 2026-01-02 (one)",
        "",
        "first, | a table | row |",
        "### a sub-heading inside it",
        "more",
        "",
        "## Hand-run figures, 2026-01-01 (two)",
        "second",
    ]
    old = ["# platoon_ros benchmark results", "", "## Machine", "- old", "", *hand, "", "## Targets (issue 7)", "old"]
    (tmp_path / "RESULTS.md").write_text("\n".join(old) + "\n")
    done = run_bench("--render", "--out", str(tmp_path))
    assert done.returncode == 0, done.stderr
    md = (tmp_path / "RESULTS.md").read_text().splitlines()
    start = md.index(hand[0])
    assert md[start : start + len(hand)] == hand
    assert md.index("## Machine") < start < md.index("## Targets (issue 7)")
    assert "- old" not in md and "old" not in md  # the generated sections are new
    done = run_bench("--render", "--out", str(tmp_path))  # and again: nothing doubles
    assert (tmp_path / "RESULTS.md").read_text().splitlines().count(hand[0]) == 1
