"""``platoon sweep`` on its default local Dask cluster (one worker): the table, its columns and
values, --keep-bags, the output directory's rules, resume of a finished sweep, and the plot."""

from __future__ import annotations

import hashlib
import json
import os

import pyarrow.parquet as pq
import pytest
from conftest import CONFIG

from platoon_ros import cli, scenario, stability_report
from platoon_ros.commands.analyze import analyze_bag
from platoon_ros.sweep import sweep

RING = CONFIG / "ring_povm.yaml"
SWEEP = f"""scenario: {RING}
set: {{simulation.duration: 12}}
axes:
  model.a: [0.5, 1.2]
  network.leader.loss: [0.0, 0.3]
repeats: 2
batch_size: 3
"""


@pytest.fixture(scope="module")
def done(tmp_path_factory):
    d = tmp_path_factory.mktemp("sweep")
    (d / "s.yaml").write_text(SWEEP)
    outcome = sweep(d / "s.yaml", d / "out", workers=1, keep_bags="model.a > 1 and repeat == 1")
    return d, outcome, pq.read_table(outcome.table)


def test_the_table_has_a_row_per_run_with_axes_seeds_hash_metrics_and_linear_verdict(done):
    d, outcome, table = done
    assert outcome.runs == 8 and outcome.batches == 3 and outcome.computed == 3 and outcome.resumed == 0
    assert table.column_names[:6] == ["run", "model.a", "network.leader.loss", "repeat", "seed", "scenario_hash"]
    for name in (
        "growth_rate_per_s",
        "headway_std_m",
        "min_headway_m",
        "collision_count",
        "amplification",
        "converge_time_s",
        "linear_verdict",
        "linear_max_real_part_per_s",
    ):
        assert name in table.column_names
    rows = table.to_pylist()
    assert [r["run"] for r in rows] == list(range(8))
    # run order: grid (last axis fastest), repeats innermost; repeat r has the scenario's seed (1) + r
    assert [(r["model.a"], r["network.leader.loss"], r["repeat"], r["seed"]) for r in rows[:4]] == [
        (0.5, 0.0, 0, 1),
        (0.5, 0.0, 1, 2),
        (0.5, 0.3, 0, 1),
        (0.5, 0.3, 1, 2),
    ]
    for r in rows:
        s = scenario.load_scenario(
            RING,
            [
                "simulation.duration=12",
                f"model.a={r['model.a']}",
                f"network.leader.loss={r['network.leader.loss']}",
                f"network.seed={r['seed']}",
            ],
        )
        text = json.dumps(s.to_dict(), sort_keys=True)  # the resolved mapping a bag stores
        assert r["scenario_hash"] == hashlib.sha256(text.encode()).hexdigest()[:16]
        rep = stability_report.analyse(s)
        assert r["linear_verdict"] == rep["continuous"]["verdict"]
        assert r["linear_max_real_part_per_s"] == rep["continuous"]["max_real_part"]
        assert r["linear_discrete_verdict"] == rep["discrete"]["verdict"]
    # P-OVM a = 0.5 with N = 12 on this ring is linearly stable and a = 1.2 too (a > V'(h) = pi/6)
    assert {r["linear_verdict"] for r in rows} == {"stable"}


def test_keep_bags_writes_the_chosen_runs_and_their_metrics_equal_the_rows(done):
    d, outcome, table = done
    rows = table.to_pylist()
    chosen = [r["run"] for r in rows if r["model.a"] > 1 and r["repeat"] == 1]
    assert chosen == [5, 7]
    assert sorted(p.name for p in (d / "out" / "bags").iterdir()) == ["run-000005", "run-000007"]
    for run in chosen:
        _, m = analyze_bag(str(d / "out" / "bags" / f"run-{run:06d}"), 10.0, 0.1)
        for key in (
            "growth_rate_per_s",
            "headway_std_m",
            "min_headway_m",
            "collision_count",
            "converge_time_s",
            "amplification",
            "max_abs_acceleration_mps2",
            "headway_peak_to_peak_m",
        ):
            assert m[key] == rows[run][key], key


def test_a_finished_sweep_run_again_computes_nothing_and_writes_the_same_rows(done, tmp_path):
    d, outcome, table = done
    again = sweep(d / "s.yaml", d / "out", workers=1)
    assert (again.computed, again.resumed) == (0, 3)
    assert pq.read_table(again.table).equals(table)


def test_out_is_refused_when_it_holds_something_else_and_force_removes_only_what_the_sweep_wrote(
    done, tmp_path, capsys
):
    d, _, _ = done
    foreign = tmp_path / "out"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    assert cli.main(["sweep", str(d / "s.yaml"), "--out", str(foreign)]) == 2
    assert "is not empty and holds no sweep" in capsys.readouterr().err
    assert cli.main(["sweep", str(d / "s.yaml"), "--out", str(foreign), "--force"]) == 2
    assert "notes.txt" in capsys.readouterr().err
    assert (foreign / "notes.txt").read_text() == "mine"
    # another sweep file into an existing sweep's DIR: refused without --force
    other = tmp_path / "other.yaml"
    other.write_text(SWEEP.replace("[0.5, 1.2]", "[0.5, 1.3]"))
    before = sorted(os.listdir(d / "out" / "batches"))
    assert cli.main(["sweep", str(other), "--out", str(d / "out")]) == 2
    assert "holds a different sweep" in capsys.readouterr().err
    assert sorted(os.listdir(d / "out" / "batches")) == before


def test_plot_draws_a_metric_over_two_axes(done, capsys):
    d, _, _ = done
    assert cli.main(["sweep", "plot", str(d / "out"), "--metric", "min_headway_m"]) == 0
    paths = capsys.readouterr().out.split()
    assert [p.rsplit(".", 1)[1] for p in paths] == ["png", "svg"]
    with open(paths[0], "rb") as f:
        assert f.read(8) == b"\x89PNG\r\n\x1a\n"
    assert cli.main(["sweep", "plot", str(d / "out"), "--metric", "linear_verdict"]) == 2
    assert "not a numeric column" in capsys.readouterr().err
    assert cli.main(["sweep", "plot", str(d / "out"), "--x", "model.b"]) == 2
    assert "no such column" in capsys.readouterr().err


def test_the_local_clusters_workers_run_without_the_profiler_and_with_the_allocator_settings():
    """What the sweep's own cluster gives its worker processes (read inside each worker): no
    statistical profiler, a slower event-loop tick, glibc's trim and mmap thresholds raised."""
    from distributed import Client

    from platoon_ros.sweep import driver

    def settings() -> dict:  # nested: pickled by value (a worker cannot import this test module)
        import os

        import dask

        keys = ("distributed.worker.profile.enabled", "distributed.admin.tick.interval")
        env = ("MALLOC_TRIM_THRESHOLD_", "MALLOC_MMAP_THRESHOLD_")
        return {**{k: dask.config.get(k) for k in keys}, **{k: os.environ.get(k) for k in env}, "pid": os.getpid()}

    cluster = driver.local_cluster(2)
    try:
        with Client(cluster) as client:
            got = client.run(settings)
    finally:
        cluster.close()
    assert len(got) == 2 and len({s["pid"] for s in got.values()} | {os.getpid()}) == 3
    for s in got.values():
        assert s["distributed.worker.profile.enabled"] is False and s["distributed.admin.tick.interval"] == "500ms"
        assert (s["MALLOC_TRIM_THRESHOLD_"], s["MALLOC_MMAP_THRESHOLD_"]) == (str(1 << 30), str(1 << 25))
