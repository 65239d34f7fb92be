"""The sweep file, its axes and plan, the --keep-bags predicate and the engine's batch contract,
against hand-computed values; bad sweep files end in one line and exit status 2."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from conftest import CONFIG

from platoon_ros import cli, engine, scenario
from platoon_ros.sweep import plan as sweep_plan
from platoon_ros.sweep import predicate, spec
from platoon_ros.untrusted import load_yaml

RING = str(CONFIG / "ring_povm.yaml")


def parse(text: str) -> spec.SweepSpec:
    return spec.parse(load_yaml(text), CONFIG)


def test_linspace_axis_is_start_plus_k_steps():
    sp = parse("scenario: ring_povm.yaml\naxes: {model.a: {linspace: [0.2, 2.4, 12]}}")
    (axis,) = sp.axes
    assert axis.kind == "linspace" and len(axis.values) == 12
    assert axis.values[0] == 0.2 and axis.values[-1] == 2.4  # the ends exactly
    hand = [0.2 * (k + 1) for k in range(12)]
    assert max(abs(v - h) for v, h in zip(axis.values, hand)) < 1e-12


def test_grid_points_are_the_product_with_the_last_axis_fastest_and_repeats_innermost():
    sp = parse(
        "scenario: ring_povm.yaml\naxes: {model.a: [0.5, 1.0], network.leader.delay: [0.0, 0.2, 0.4]}\nrepeats: 2"
    )
    p = sweep_plan.make_plan(sp, base_seed=7)
    assert p.points == [(0.5, 0.0), (0.5, 0.2), (0.5, 0.4), (1.0, 0.0), (1.0, 0.2), (1.0, 0.4)]
    assert p.runs == 12
    assert [p.point_of(r) for r in (0, 1, 2, 11)] == [
        ((0.5, 0.0), 0),
        ((0.5, 0.0), 1),
        ((0.5, 0.2), 0),
        ((1.0, 0.4), 1),
    ]
    # repeat r runs with the base scenario's channel seed + r
    assert p.overrides(0) == ["model.a=0.5", "network.leader.delay=0.0", "network.seed=7"]
    assert p.overrides(11) == ["model.a=1.0", "network.leader.delay=0.4", "network.seed=8"]
    assert sorted(r for b in p.batches for r in b) == list(range(12))


def test_one_repeat_keeps_the_scenarios_own_seed():
    sp = parse("scenario: ring_povm.yaml\nset: {network.seed: 41}\naxes: {model.a: [0.5]}")
    p = sweep_plan.make_plan(sp, base_seed=41)
    assert p.overrides(0) == ["network.seed=41", "model.a=0.5"]


def test_latin_hypercube_puts_one_sample_in_every_stratum_of_every_axis():
    k = 10
    sp = parse(
        f"scenario: ring_povm.yaml\nsamples: {k}\nseed: 3\n"
        "axes: {model.a: {lhs: [0.5, 1.5]}, network.leader.delay: {lhs: [0.0, 2.0]}}"
    )
    pts = sweep_plan.points(sp)
    assert len(pts) == k
    for j, (low, high) in enumerate([(0.5, 1.5), (0.0, 2.0)]):
        strata = sorted(int((p[j] - low) / (high - low) * k) for p in pts)
        assert strata == list(range(k))  # each of the k equal strata holds exactly one sample
    assert sweep_plan.points(sp) == pts  # the seed fixes the draw
    other = parse(
        f"scenario: ring_povm.yaml\nsamples: {k}\nseed: 4\n"
        "axes: {model.a: {lhs: [0.5, 1.5]}, network.leader.delay: {lhs: [0.0, 2.0]}}"
    )
    assert sweep_plan.points(other) != pts


def test_uniform_draws_follow_the_documented_generator_and_combine_with_the_grid():
    sp = parse(
        "scenario: ring_povm.yaml\nsamples: 4\nseed: 11\n"
        "axes: {network.leader.delay: [0.0, 0.5], model.a: {uniform: [0.5, 1.5]}}"
    )
    u = np.random.default_rng(11).random(4)  # the documented draw: low + (high - low) u
    hand = [0.5 + 1.0 * x for x in u]
    pts = sweep_plan.points(sp)
    assert pts == [(d, a) for d in (0.0, 0.5) for a in hand]


def test_set_values_read_back_bit_for_bit():
    for v in (0.1 + 0.2, 1e-05, 2.4, 3, True, "tovm", -0.0, 1e300, [0.1, 2]):
        assert load_yaml(sweep_plan.yaml_text(v)) == v


def test_a_run_resolves_as_platoon_run_with_the_same_set_options():
    sp = parse("scenario: ring_povm.yaml\naxes: {model.a: {linspace: [0.2, 2.4, 12]}}")
    p = sweep_plan.make_plan(sp, 1)
    r = 5
    mine = scenario.resolve(sp.scenario, p.overrides(r))
    assert mine == scenario.load_scenario(RING, [f"model.a={p.points[r][0]!r}"])


def test_stand_in_batch_runs_equal_each_run_alone_bit_for_bit():
    ss = [scenario.load_scenario(RING, [f"model.a={a}", "simulation.duration=10"]) for a in (0.5, 1.3)]
    ss.append(scenario.load_scenario(RING, ["network.leader.loss=0.2", "network.seed=3", "simulation.duration=10"]))
    batch = engine.simulate_batch(ss)
    assert len(batch) == 3
    for r, s in enumerate(ss):
        one, alone = batch.run(r), engine.simulate(s)
        assert one.scenario == s
        for name in ("position", "velocity", "acceleration"):
            assert getattr(one, name).tobytes() == getattr(alone, name).tobytes()


@pytest.mark.parametrize(
    "text, row, expected",
    [
        ("collisions > 0", {"collision_count": 2}, True),
        ("collisions > 0", {"collision_count": 0}, False),
        ("model.a < 1 and not collision_count == 0", {"model.a": 0.5, "collision_count": 1}, True),
        (
            "(model.a >= 2 or min_headway_m <= 5.5) and stable == false",
            {"model.a": 1.0, "min_headway_m": 5.5, "stable": False},
            True,
        ),
        ("linear_verdict == 'unstable'", {"linear_verdict": "stable"}, False),
        ("growth_rate_per_s > 0", {"growth_rate_per_s": None}, False),
        ("growth_rate_per_s == null", {"growth_rate_per_s": None}, True),
        ("amplification != null", {"amplification": 1.2}, True),
    ],
)
def test_keep_bags_predicates(text, row, expected):
    cols = {
        "collision_count",
        "model.a",
        "min_headway_m",
        "stable",
        "linear_verdict",
        "growth_rate_per_s",
        "amplification",
    }
    assert predicate.parse(text, cols)(row) is expected


@pytest.mark.parametrize(
    "text, needle",
    [
        ("__import__('os').system('true')", "cannot read"),
        ("collisions os.system", "expected one of"),
        ("collisions >", "ends too early"),
        ("nope > 1", "unknown column 'nope'"),
        ("collisions > 0 and", "ends too early"),
        ("(collisions > 0", "ends too early"),
        ("(collisions > 0 x", "not closed"),
        ("collisions > 0 extra", "unexpected 'extra'"),
        ("collisions ; 1", "cannot read"),
        ("(" * 40 + "collisions > 0" + ")" * 40, "nested deeper"),
    ],
)
def test_bad_predicates_are_one_line_input_errors(text, needle):
    with pytest.raises(predicate.PredicateError) as err:
        predicate.parse(text, {"collision_count"})
    assert needle in str(err.value) and "\n" not in str(err.value)


BAD = [
    ("[1, 2]", "must be a mapping of keys"),
    ("scenario: ring_povm.yaml\nspeed: 3", "unknown key 'speed'"),
    ("axes: {model.a: [1]}", "scenario: missing"),
    ("scenario: nowhere.yaml", "nowhere.yaml"),
    ("scenario: 3", "must be a path or a scenario mapping"),
    ("scenario: ring_povm.yaml\naxes: [model.a]", "axes: must be a mapping"),
    ("scenario: ring_povm.yaml\naxes: {model.a: []}", "an empty list"),
    ("scenario: ring_povm.yaml\naxes: {model.a: {linspace: [0, 1]}}", "must be [start, stop, count]"),
    ("scenario: ring_povm.yaml\naxes: {model.a: {linspace: [0, 1, 0]}}", "linspace count: 0"),
    ("scenario: ring_povm.yaml\naxes: {model.a: {linspace: [0, .inf, 3]}}", "must be a finite number"),
    ("scenario: ring_povm.yaml\naxes: {model.a: {grid: [0, 1]}}", "unknown axis kind"),
    ("scenario: ring_povm.yaml\naxes: {model.a: {uniform: [2, 1]}}\nsamples: 3", "low must be below high"),
    ("scenario: ring_povm.yaml\naxes: {model.a: {lhs: [0, 1]}}", "samples: missing"),
    ("scenario: ring_povm.yaml\naxes: {model.a: [1]}\nsamples: 3", "samples: given without"),
    ("scenario: ring_povm.yaml\nrepeats: 0", "repeats: 0: must be a whole number"),
    ("scenario: ring_povm.yaml\nrepeats: 2\naxes: {network.seed: [1, 2]}", "network.seed cannot also be"),
    ("scenario: ring_povm.yaml\nset: {model.a: 1}\naxes: {model.a: [1]}", "also fixed by set"),
    ("scenario: ring_povm.yaml\naxes: {'model..a': [1]}", "must be a dotted scenario key"),
    (
        "scenario: ring_povm.yaml\naxes: {model.a: {linspace: [0, 1, 1000000]}, model.b: {linspace: [0, 1, 11]}}",
        "runs (points x repeats): at most",
    ),
    ("scenario: ring_povm.yaml\naxes: {model.a: [1, 2\n", "sweep file"),
    ("scenario: ring_povm.yaml\naxes: {model.zzz: [1]}", "unknown key"),
    ("scenario: ring_povm.yaml\naxes: {model.a: [0.8, -1]}", "run 1 (model.a=-1"),
    ("scenario: ring_povm.yaml\nset: {vehicles.count: 0}", "base scenario"),
]


@pytest.mark.parametrize("text, needle", BAD, ids=[str(i) for i in range(len(BAD))])
def test_bad_sweep_files_get_one_line_and_exit_2(tmp_path, capsys, text, needle):
    f = tmp_path / "bad.yaml"
    f.write_text(text)
    (tmp_path / "ring_povm.yaml").write_text((CONFIG / "ring_povm.yaml").read_text())
    out = tmp_path / "out"
    assert cli.main(["sweep", str(f), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("platoon sweep: error: ") and needle in err, err
    assert not out.exists()  # nothing written for a bad file


@pytest.mark.parametrize(
    "flags, needle",
    [
        (["--workers", "0"], "--workers 0: must be in 1..512"),
        (["--scheduler", "8786; rm -rf /"], "must be an address such as tcp://HOST:PORT"),
        (["--scheduler", "tcp://127.0.0.1:1", "--workers", "2"], "not both"),
        (["--keep-bags", "collisions >> 0"], "--keep-bags"),
        (["--keep-bags=speed > 1"], "unknown column 'speed'"),
    ],
)
def test_bad_sweep_options_get_one_line_and_exit_2(tmp_path, capsys, flags, needle):
    f = tmp_path / "ok.yaml"
    f.write_text(f"scenario: {RING}\naxes: {{model.a: [0.8]}}")
    assert cli.main(["sweep", str(f), "--out", str(tmp_path / "out"), *flags]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and needle in err, err
    assert not (tmp_path / "out").exists()


def test_the_workers_resolution_equals_the_set_path_for_every_run():
    from platoon_ros.sweep import work

    sp = parse(
        "scenario: ring_povm.yaml\nset: {simulation.duration: 20, model: {type: tovm, a: 0.6, b: 0.4}}\n"
        "axes: {model.b: [0.1, 0.3], network.leader.delay: {linspace: [0.0, 0.3, 3]}}\nrepeats: 2"
    )
    p = sweep_plan.make_plan(sp, 1)
    fixed = [f"{k}={sweep_plan.yaml_text(v)}" for k, v in sp.fixed]
    runs = list(range(p.runs))
    mine = work.resolve_runs(sp.scenario, fixed, [p.assignments(r) for r in runs])
    assert mine == [scenario.resolve(sp.scenario, p.overrides(r)) for r in runs]
    assert [s.network.seed for s in mine[:2]] == [1, 2] and mine[0].model.type == "tovm"


# runs of one batch that differ in every kind of value the engine vectorises, and runs of other
# batches (other laws, the open road, N = 2 where one headway column is analysed)
VARIED = [
    ["simulation.duration=30", "model.a=0.2"],
    ["simulation.duration=30", "model.a=1.7", "network.seed=5"],
    ["simulation.duration=30", "network.leader.delay=0.4", "network.predecessor.jitter=0.1"],
    ["simulation.duration=30", "network.leader.loss=0.3", "network.seed=4"],
    ["simulation.duration=30", "initial.perturbation.seed=9", "initial.headway=20.0", "road.length=240.0"],
    ["simulation.duration=30", "optimal_velocity.v_max=24.0", "model.a=0.5"],
    ["simulation.duration=30", "disturbances=[{time: 12.0, vehicle: 3, set_velocity: 2.0}]"],
    ["simulation.duration=30", "dynamics.tau=0.3", "model.a=0.9"],
]


def varied_runs():
    ss = [scenario.load_scenario(RING, items) for items in VARIED]
    ss += [scenario.load_scenario(CONFIG / "ring_ovm.yaml", [f"model.a={a}"]) for a in (0.4, 0.9, 2.0)]  # collisions
    ss += [scenario.load_scenario(CONFIG / "open_tovm_delay.yaml", [f"model.a={a}"]) for a in (0.3, 1.1)]
    ss += [
        scenario.load_scenario(CONFIG / "open_tovm_delay.yaml", ["vehicles.count=2", "disturbances=[]", f"model.b={b}"])
        for b in (0.2, 0.7)
    ]
    return ss


def same_bits(x, y) -> bool:
    """Equal values of the same type; floats bit for bit (repr tells -0.0 and every last bit apart)."""
    return type(x) is type(y) and repr(x) == repr(y)


@pytest.mark.parametrize("chunk_values", [None, 1])  # the default blocks, and blocks of 2 runs
def test_batch_metrics_equal_analyze_of_each_run_bit_for_bit(monkeypatch, chunk_values):
    from platoon_ros.sweep import work

    if chunk_values is not None:
        monkeypatch.setattr(work, "CHUNK_VALUES", chunk_values)
    ss = varied_runs()
    batch = engine.simulate_batch(ss)
    assert len({engine.batch_key(s) for s in ss}) == 4  # several engine batches in one sweep batch
    fast = work.batch_metrics(ss, batch)
    assert sum(fast["collision_count"]) > 0 and any(fast["amplification"])
    for r, s in enumerate(ss):
        ref = work.metrics(s, batch.run(r))
        for key in work.METRICS:
            assert same_bits(fast[key][r], ref[key]), (r, key, fast[key][r], ref[key])


def test_the_fast_scenario_hash_equals_the_hash_of_the_resolved_mapping():
    """The worker writes a derived run's hash from its batch's JSON text with the values replaced:
    it must equal SHA-256 of the run's own mapping, on sensitivity axes with repeats and on an axis
    that is resolved in full."""
    import hashlib
    import json

    from platoon_ros.sweep import work

    for text in (
        "scenario: ring_povm.yaml\nset: {simulation.duration: 5, model: {type: tovm, a: 0.6, b: 0.4}}\n"
        "axes: {model.a: [0.5, 1, 1.5], model.b: {linspace: [0.1, 0.3, 2]}}\nrepeats: 3",
        "scenario: ring_povm.yaml\nset: {simulation.duration: 5}\naxes: {network.leader.delay: [0, 0.2]}\nrepeats: 2",
        "scenario: ring_povm.yaml\nset: {simulation.duration: 5}\naxes: {network.predecessor.jitter: [0, 0.1], "
        "network.leader.loss: [0.1, 0.3], network.predecessor.delay: [0.2], model.a: [0.5, 1.5]}",
    ):
        sp = parse(text)
        p = sweep_plan.make_plan(sp, 1)
        fixed = [f"{k}={sweep_plan.yaml_text(v)}" for k, v in sp.fixed]
        runs = list(range(p.runs))
        cols = work.run_batch(
            sp.scenario, fixed, runs, [p.point_of(r)[1] for r in runs], [p.assignments(r) for r in runs], False
        )
        want = [
            hashlib.sha256(
                json.dumps(scenario.resolve(sp.scenario, p.overrides(r)).to_dict(), sort_keys=True).encode()
            ).hexdigest()[:16]
            for r in runs
        ]
        assert cols["scenario_hash"] == want and len(set(want)) == p.runs


def test_with_values_equals_a_full_resolution_and_refuses_as_it_does():
    """The sweep's fast path (``scenario.with_values`` on the first run's typed scenario) gives what
    ``scenario.resolve`` of the raw mapping with the same values gives, field for field, and the
    same one-line error for a bad value; keys it cannot check alone fall back (None)."""
    raw = {"road": {"type": "ring"}, "model": {"type": "tovm", "a": 0.6, "b": 0.4}, "simulation": {"duration": 5}}
    first = scenario.resolve(raw)
    for a, b, seed in ((0.2, 0.1, 7), (2.4, 0.9, 0), (1, 0.5, 123)):
        got = scenario.with_values(first, [("model.a", a), ("model.b", b), ("network.seed", seed)])
        want = scenario.resolve({**raw, "model": {"type": "tovm", "a": a, "b": b}, "network": {"seed": seed}})
        assert got == want and got.to_dict() == want.to_dict()
        assert type(got.model.params["a"]) is float  # an int axis value is a float, as resolve makes it
    for delay, jitter, loss, p_delay in ((0.2, 0.05, 0.1, 0.0), (1, 0, 0.5, 0.3), (0.0, 0.2, 0, 2)):
        items = [("network.leader.delay", delay), ("network.leader.jitter", jitter), ("network.leader.loss", loss)]
        items += [("network.predecessor.delay", p_delay), ("model.a", 0.8), ("network.seed", 3)]
        got = scenario.with_values(first, items)
        net = {"leader": {"delay": delay, "jitter": jitter, "loss": loss}, "predecessor": {"delay": p_delay}, "seed": 3}
        want = scenario.resolve({**raw, "model": {"type": "tovm", "a": 0.8, "b": 0.4}, "network": net})
        assert got == want and got.to_dict() == want.to_dict() and got.network.leader.delay == delay
        assert type(got.network.predecessor.delay) is float and type(got.network.leader.loss) is float
    for items in (
        [("model.a", -1.0)],
        [("model.a", "x")],
        [("network.seed", -2)],
        [("network.seed", 1.5)],
        [("network.leader.delay", -0.1)],
        [("network.predecessor.jitter", "x")],
        [("network.leader.loss", 1.0)],
        [("network.predecessor.loss", True)],
        [("network.leader.delay", float("inf"))],
        [("network.predecessor.loss", 1.0), ("network.leader.delay", -1)],  # resolve's order: the leader first
        [("network.leader.delay", -1), ("model.a", -1.0)],  # the model before the network
    ):
        with pytest.raises(scenario.ScenarioError) as fast:
            scenario.with_values(first, items)
        bad = copy.deepcopy(raw)
        for key, value in items:
            work_set(bad, key, value)
        with pytest.raises(scenario.ScenarioError) as full:
            scenario.resolve(bad)
        assert str(fast.value) == str(full.value) and "\n" not in str(fast.value)
    # keys other fields derive from or are checked against: resolved in full
    assert scenario.with_values(first, [("road.length", 300.0)]) is None
    assert scenario.with_values(first, [("network.leader.delay", None)]) is None
    assert scenario.with_values(first, [("model.type", "ovm")]) is None
    assert scenario.with_values(first, [("network.seed", None)]) is None
    mixed = scenario.resolve({**raw, "vehicles": {"overrides": [{"ids": [2], "model": {"type": "ovm"}}]}})
    assert scenario.with_values(mixed, [("model.a", 1.0)]) is None


def work_set(raw, key, value):
    from platoon_ros.sweep import work

    work.set_dotted(raw, key, value)


def test_the_workers_fast_resolution_equals_the_set_path_on_a_sensitivity_axis_with_repeats():
    from platoon_ros.sweep import work

    sp = parse("scenario: ring_povm.yaml\nset: {simulation.duration: 5}\naxes: {model.a: [0.5, 1, 1.5]}\nrepeats: 2")
    p = sweep_plan.make_plan(sp, 1)
    fixed = [f"{k}={sweep_plan.yaml_text(v)}" for k, v in sp.fixed]
    mine = work.resolve_runs(sp.scenario, fixed, [p.assignments(r) for r in range(p.runs)])
    want = [scenario.resolve(sp.scenario, p.overrides(r)) for r in range(p.runs)]
    assert mine == want and [work.scenario_hash(s) for s in mine] == [work.scenario_hash(s) for s in want]
    assert len({work.scenario_hash(s) for s in mine}) == p.runs == 6


def test_a_batch_is_one_engine_batch_and_only_shape_axes_split_batches():
    """Runs of a batch share ``engine.batch_key`` (one numpy batch on the worker); axes the engine
    vectorises (sensitivity, delay, loss, seeds) do not cut batches, shape axes (steps, the law) do."""
    sp = parse(
        "scenario: ring_povm.yaml\nset: {}\nbatch_size: 1000\nrepeats: 2\n"
        "axes: {simulation.duration: [4, 5], model.type: [povm, ovm], network.leader.delay: [0, 0.3], "
        "model.a: [0.5, 1.5], network.leader.loss: [0, 0.2]}"
    )
    p = sweep_plan.make_plan(sp, 1)
    assert len(p.batches) == 4 and sorted(r for b in p.batches for r in b) == list(range(p.runs)) == list(range(64))
    for runs in p.batches:
        keys = {engine.batch_key(scenario.resolve(sp.scenario, p.overrides(r))) for r in runs}
        assert len(keys) == 1
    assert not sweep_plan.shapes("network.leader.delay") and not sweep_plan.shapes("optimal_velocity.v_max")
    assert sweep_plan.shapes("vehicles.mix.fraction") and sweep_plan.shapes("simulation.dt")


def test_tasks_hold_about_a_second_of_batches_and_every_worker_several_tasks():
    """``driver.task_groups`` by hand: 1000 batches of 256 runs at 0.35 ms a run (0.0896 s a batch)
    go 12 to a task (11 make 0.986 s, under TASK_SECONDS); 40 batches on 2 workers go 3 to a task
    (at least 8 tasks a worker); a resumed sweep's pending batches keep their order, each once."""
    from platoon_ros.sweep import driver

    sp = parse("scenario: ring_povm.yaml\naxes: {model.a: {linspace: [0.2, 2.4, 256000]}}\nbatch_size: 256")
    p = sweep_plan.make_plan(sp, 1)
    assert len(p.batches) == 1000 and driver.TASK_SECONDS == 1.0 and driver.TASKS_PER_WORKER == 8
    big = driver.task_groups(p, list(range(1000)), 2, 0.35e-3)
    assert [len(g) for g in big] == [12] * 83 + [4] and sum(big, []) == list(range(1000))
    few = driver.task_groups(p, list(range(40)), 2, 0.35e-3)
    assert [len(g) for g in few] == [3] * 13 + [1]
    assert driver.task_groups(p, list(range(40)), 5, 0.35e-3) == [[i] for i in range(40)]
    pending = [0, 2, 3, 7, 8, 9, 500, 999]
    assert driver.task_groups(p, pending, 1, 0.35e-3) == [[i] for i in pending]
    assert driver.task_groups(p, pending, 1, 1.0) == [[i] for i in pending]  # a batch over a second: alone
