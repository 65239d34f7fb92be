"""The analysis metrics against hand-built series with known answers, and against the engine's own checks."""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest
from conftest import PAPER, REPO, platoon_cli

from platoon_ros import analysis, bag, engine
from platoon_ros.scenario import load_scenario


def test_sinusoid_std_is_amplitude_over_root_two_and_peak_to_peak_twice_amplitude():
    t = np.arange(0, 10, 0.01)  # ten whole periods of 1 s, the peaks on the grid
    A = np.array([0.5, 2.0, 3.0])
    h = 22.0 + A * np.sin(2 * np.pi * t)[:, None]
    np.testing.assert_allclose(analysis.oscillation_std(h, t), A / math.sqrt(2), rtol=1e-12)
    np.testing.assert_allclose(analysis.peak_to_peak(h, t), 2 * A, rtol=1e-12)


def test_transient_cut_ignores_the_start():
    t = np.arange(0, 20, 0.01)
    h = np.where(t < 10, 100.0 * np.cos(t), 0.0) + 0.5 * np.sin(2 * np.pi * t)
    h = h[:, None]
    assert analysis.oscillation_std(h, t, transient=10.0)[0] == pytest.approx(0.5 / math.sqrt(2), rel=1e-9)
    assert analysis.oscillation_std(h, t, transient=0.0)[0] > 10
    assert analysis.peak_to_peak(h, t, transient=10.0)[0] == pytest.approx(1.0, rel=1e-9)


@pytest.mark.parametrize("sigma", [-0.3, 0.05, 0.7])
def test_growth_rate_of_an_exponential(sigma):
    t = np.arange(0, 30, 0.1)
    dev = np.exp(sigma * t)[:, None] * np.array([1.0, -2.0, 0.5])
    assert analysis.growth_rate(dev, t) == pytest.approx(sigma, rel=1e-9, abs=1e-12)
    assert analysis.growth_rate(dev, t, transient=12.0) == pytest.approx(sigma, rel=1e-9, abs=1e-12)


def test_growth_rate_of_a_decaying_oscillation_is_its_envelope():
    # a damped travelling wave over 12 vehicles: the energy decays like exp(2 sigma t)
    t = np.arange(0, 60, 0.1)
    k = np.arange(12)
    dev = np.exp(-0.2 * t)[:, None] * np.cos(0.9 * t[:, None] - 2 * np.pi * k / 12)
    assert analysis.growth_rate(dev, t, transient=10.0) == pytest.approx(-0.2, rel=1e-6)


def test_growth_rate_undefined_when_the_deviation_vanishes():
    t = np.arange(0, 5, 0.1)
    assert math.isnan(analysis.growth_rate(np.zeros((t.size, 3)), t))


def test_collisions_are_episodes_with_times_and_vehicles():
    t = np.arange(0, 10, 1.0)
    h = np.full((10, 3), 20.0)
    h[2:4, 1] = 4.0  # vehicle 2: one episode from t = 2
    h[7, 1] = -1.0  # and a second one at t = 7
    h[5, 0] = 4.99  # vehicle 1 at t = 5
    got = analysis.collisions(h, t, vehicle_length=5.0)
    assert got == [
        {"vehicle": 2, "step": 2, "time_s": 2.0, "headway_m": 4.0},
        {"vehicle": 1, "step": 5, "time_s": 5.0, "headway_m": 4.99},
        {"vehicle": 2, "step": 7, "time_s": 7.0, "headway_m": -1.0},
    ]
    assert analysis.collisions(np.full((4, 2), np.nan), t[:4], 5.0) == []


def test_minimum_headway_and_where():
    t = np.arange(5) * 0.5
    h = np.full((5, 4), 22.0)
    h[3, 2] = -3.0
    assert analysis.minimum(h, t) == (-3.0, 2, 1.5)


def test_time_to_converge_of_an_exponential_decay():
    t = np.round(np.arange(0, 20, 0.1), 10)
    dev = (5.0 * np.exp(-t))[:, None] * np.array([1.0, -0.5])
    eps = 0.1
    expected = t[np.argmax(5.0 * np.exp(-t) <= eps)]  # first grid time inside the band; it stays inside
    assert analysis.time_to_converge(dev, t, eps) == pytest.approx(expected)
    assert expected == pytest.approx(math.log(50), abs=0.1)
    growing = np.exp(t)[:, None]
    assert analysis.time_to_converge(growing, t, eps) is None
    assert analysis.time_to_converge(np.zeros((t.size, 2)), t, eps) == 0.0


def test_time_to_converge_needs_to_stay_inside():
    t = np.arange(0, 10, 1.0)
    dev = np.zeros((10, 1))
    dev[6] = 1.0  # leaves the band once at t = 6
    assert analysis.time_to_converge(dev, t, 0.5) == 7.0
    assert analysis.time_to_converge(dev, t, 0.5, hold=2.0) == 7.0
    assert analysis.time_to_converge(dev, t, 0.5, hold=2.5) is None  # inside for 2 s only


def test_jerk_and_max_abs():
    dt = 0.1
    t = np.arange(0, 5, dt)
    acc = np.column_stack([3.0 * t, -7.0 * t])
    np.testing.assert_allclose(analysis.jerk(acc, dt), np.tile([3.0, -7.0], (t.size - 1, 1)), rtol=1e-9)
    assert analysis.max_abs(acc) == (pytest.approx(7.0 * t[-1]), 1)


def _ring_scenario():
    return load_scenario(PAPER / "sim1_1_povm_a0p8.yaml")


def test_analyze_a_hand_built_ring_series():
    s = _ring_scenario()
    dt, n = 0.1, 12
    t = np.arange(0, 60 + dt / 2, dt)
    x = 22.0 * np.arange(1, n + 1)[None, :] + 10.0 * t[:, None]
    x[:, 5] += 1.5 * np.sin(2 * np.pi * t / 10.0)  # vehicle 6 oscillates, so h_5 and h_6 do
    v = np.gradient(x, dt, axis=0)
    a = np.zeros_like(x)
    m = analysis.analyze(analysis.series(s, t, x, v, a), transient=10.0, epsilon=0.1)
    assert m["equilibrium_headway_m"] == 22.0
    assert m["equilibrium_velocity_mps"] == pytest.approx(10.0)
    by = m["headway_std_by_vehicle_m"]
    assert by[4] == pytest.approx(1.5 / math.sqrt(2), rel=1e-3) and by[5] == pytest.approx(1.5 / math.sqrt(2), rel=1e-3)
    assert all(by[k] == pytest.approx(0.0, abs=1e-9) for k in range(12) if k not in (4, 5))
    assert m["headway_std_m"] == pytest.approx(2 * 1.5 / math.sqrt(2) / 12, rel=1e-3)
    assert m["headway_peak_to_peak_m"] == pytest.approx(3.0, rel=1e-3)
    assert m["min_headway_m"] == pytest.approx(20.5, abs=1e-3)
    assert m["collision_count"] == 0 and m["collisions"] == []
    assert m["converge_time_s"] is None  # the oscillation never dies
    assert m["amplification"] is None  # ring
    assert m["growth_rate_per_s"] is None  # the deviation energy is exactly 0 at the sine's zeros


def test_a_travelling_wave_of_constant_amplitude_has_zero_growth_rate():
    s = _ring_scenario()
    dt, n = 0.1, 12
    t = np.arange(0, 60 + dt / 2, dt)
    k = np.arange(n)
    x = 22.0 * (k + 1)[None, :] + 10.0 * t[:, None] + 1.5 * np.sin(2 * np.pi * t[:, None] / 10 - 2 * np.pi * k / n)
    m = analysis.analyze(analysis.series(s, t, x, np.gradient(x, dt, axis=0), np.zeros_like(x)))
    assert m["growth_rate_per_s"] == pytest.approx(0.0, abs=1e-9)
    assert m["stable"] is None  # neutral: neither grows nor decays
    amplitude = 2 * 1.5 * math.sin(math.pi / n)  # of the difference of neighbours' sines
    for std in m["headway_std_by_vehicle_m"]:
        assert std == pytest.approx(amplitude / math.sqrt(2), rel=1e-3)


def test_analyze_open_road_amplification_first_follower_to_last():
    s = load_scenario(PAPER / "open_povm_a1p2_p10.yaml")
    dt, n = 0.1, 10
    t = np.arange(0, 60 + dt / 2, dt)
    w = 2 * np.pi * t / 10.0
    x = np.empty((t.size, n))
    x[:, -1] = 22.0 * n + 15.0 * t  # leader
    # h_i = x_{i+1} - x_i: the first follower (vehicle 9) oscillates with amplitude 1, vehicle 1 with 3
    amp = np.linspace(3.0, 1.0, n - 1)
    for i in range(n - 2, -1, -1):
        x[:, i] = x[:, i + 1] - (22.0 + amp[i] * np.sin(w))
    m = analysis.analyze(analysis.series(s, t, x, np.gradient(x, dt, axis=0), np.zeros_like(x)))
    assert m["road"] == "open"
    assert m["headway_std_by_vehicle_m"][-1] is None  # the leader has no headway
    assert m["amplification"] == pytest.approx(3.0, rel=1e-3)
    assert m["headway_std_m"] == pytest.approx(np.mean(amp) / math.sqrt(2), rel=1e-3)


def test_analyze_engine_runs_agrees_with_engine_and_with_the_paper_picture():
    unstable = load_scenario(PAPER / "sim1_1_ovm_a0p8.yaml")
    stable = load_scenario(PAPER / "sim1_1_povm_a0p8.yaml")
    out = {}
    for name, s in (("ovm", unstable), ("povm", stable)):
        r = engine.simulate(s)
        out[name] = (
            r,
            analysis.analyze(analysis.series(s, r.time, r.position[:, 0], r.velocity[:, 0], r.acceleration[:, 0])),
        )
    r, m = out["ovm"]
    assert m["collision_count"] == len(r.collisions) > 0
    assert [(c["step"], c["vehicle"]) for c in m["collisions"]] == [(c[1], c[2]) for c in r.collisions]
    assert m["growth_rate_per_s"] > 0 and m["stable"] is False
    r, m = out["povm"]
    assert m["growth_rate_per_s"] < 0 and m["stable"] is True and m["collision_count"] == 0
    assert m["converge_time_s"] is not None and 10 < m["converge_time_s"] < 60
    assert m["max_abs_acceleration_mps2"] == pytest.approx(float(np.abs(r.acceleration).max()))


def test_every_json_key_is_documented():
    s = _ring_scenario()
    r = engine.simulate(s)
    m = analysis.analyze(analysis.series(s, r.time, r.position[:, 0], r.velocity[:, 0], r.acceleration[:, 0]))
    doc = (REPO / "docs" / "reference" / "metrics.md").read_text()
    section = doc[doc.index("## Keys") :]
    section = section[: section.index("\n## ", 4)]
    first_cells = re.findall(r"^\| (`[^|]*`) \|", section, flags=re.M)
    documented = {k for cell in first_cells for k in re.findall(r"`([a-z_0-9]+)`", cell)}
    assert set(m) | {"bag", "complete"} == documented


def _write_bag(tmp_path, name, **over):
    s = load_scenario(PAPER / name, [f"{k}={v}" for k, v in over.items()])
    out = tmp_path / name.replace(".yaml", "")
    bag.write_run(engine.simulate(s), out)
    return out


def test_analyze_cli_json_matches_the_library_and_compares_bags(tmp_path):
    a = _write_bag(tmp_path, "sim1_1_ovm_a0p8.yaml")
    b = _write_bag(tmp_path, "sim1_1_povm_a0p8.yaml")
    r = platoon_cli("analyze", str(a), str(b), "--json")
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout)
    assert [g["bag"] for g in got] == [str(a), str(b)]
    run = bag.read_run(a)
    expected = analysis.analyze(analysis.series(run.scenario, run.time, run.position, run.velocity, run.acceleration))
    assert {k: v for k, v in got[0].items() if k not in ("bag", "complete", "status", "reason")} == json.loads(
        json.dumps(expected)
    )
    assert got[0]["complete"] is True and (got[0]["status"], got[0]["reason"]) == ("ok", "")
    table = platoon_cli("analyze", str(a), str(b))
    assert table.returncode == 0, table.stderr
    lines = table.stdout.splitlines()
    assert a.name in lines[0] and b.name in lines[0]
    assert any(line.startswith("growth rate") for line in lines)
    assert "collision in sim1_1_ovm_a0p8" in table.stdout


@pytest.mark.parametrize(
    "args, needle",
    [
        (["/nonexistent/bag"], "no such file"),
        (["BAG", "--transient", "-1"], "--transient"),
        (["BAG", "--epsilon", "0"], "--epsilon"),
        (["BAG", "--vehicle", "40"], "--vehicle 40"),
        ([], "give at least one BAG"),
    ],
)
def test_analyze_bad_input_is_one_line_and_exit_2(tmp_path, args, needle):
    good = _write_bag(tmp_path, "sim1_1_povm_a0p4.yaml", **{"simulation.duration": 5.0})
    r = platoon_cli("analyze", *[str(good) if x == "BAG" else x for x in args])
    assert r.returncode == 2
    assert needle in r.stderr and len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr


def test_analyze_a_bag_cut_short_reads_what_is_there(tmp_path):
    s = load_scenario(PAPER / "sim1_1_povm_a0p8.yaml")
    out = tmp_path / "small_chunks"
    w = bag.BagWriter(out, chunk_size=4096)
    from platoon_ros import cdr
    from platoon_ros.scenario import dump

    w.add_topic(bag.SCENARIO_TOPIC, bag.STRING, bag.TRANSIENT_LOCAL)
    w.add_topic(bag.STATES_TOPIC, bag.PLATOON_STATE)
    w.write(bag.SCENARIO_TOPIC, 0, cdr.string(dump(s)))
    r = engine.simulate(s)
    for j in range(r.position.shape[0]):
        w.write(
            bag.STATES_TOPIC,
            j * 100_000_000,
            cdr.platoon_state(j * 100_000_000, j, r.position[j, 0], r.velocity[j, 0], r.acceleration[j, 0]),
        )
    w.close()
    f = out / f"{out.name}_0.mcap"
    data = f.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    res = platoon_cli("analyze", str(cut), "--json")
    assert res.returncode == 0, res.stderr
    m = json.loads(res.stdout)[0]
    assert m["complete"] is False and 10 < m["states"] < 601
    text = platoon_cli("analyze", str(cut))
    assert "cut short" in text.stdout


def test_run_metrics_of_a_batch_are_analyze_of_each_run_bit_for_bit():
    """``run_metrics`` over R runs at once (what ``platoon sweep`` computes) against ``analyze`` of
    each run alone, every metric and locator, on runs that differ in every value a batch may hold
    (sensitivity, channel, seed, start, ring length, V, a disturbance) and collide in some."""
    base = PAPER / "sim1_1_ovm_a0p8.yaml"
    sets = [
        [],
        ["model.a=2.0"],
        ["network.leader.delay=0.5", "network.seed=3"],
        ["network.leader.loss=0.4", "network.predecessor.jitter=0.1"],
        ["initial.perturbation.seed=8", "road.length=240.0", "initial.headway=20.0"],
        ["optimal_velocity.v_max=25.0", "disturbances=[{time: 15.0, vehicle: 4, set_velocity: 0.5}]"],
    ]
    ss = [load_scenario(base, ["simulation.duration=40", *items]) for items in sets]
    batch = engine.simulate_batch(ss)
    x = batch.position
    h = np.empty_like(x)
    lengths = np.array([s.road.length for s in ss])
    h[..., :-1] = x[..., 1:] - x[..., :-1]
    h[..., -1] = x[..., 0] + lengths - x[..., -1]
    h_eq = np.array([s.initial.headway for s in ss])
    m = analysis.run_metrics(batch.time, h, batch.acceleration, h_eq, 5.0, True)
    cols = analysis.table_columns(m)
    assert sum(c > 0 for c in cols["collision_count"]) >= 2
    same = lambda u, v: type(u) is type(v) and repr(u) == repr(v)  # noqa: E731
    for r, s in enumerate(ss):
        one = analysis.analyze(analysis.series(s, batch.time, x[:, r], batch.velocity[:, r], batch.acceleration[:, r]))
        for key, values in cols.items():
            assert same(values[r], one[key]), (r, key)
        assert m["std"][r].tolist() == one["headway_std_by_vehicle_m"]
        assert m["peak_to_peak"][r].tolist() == one["headway_peak_to_peak_by_vehicle_m"]
        assert int(m["min_column"][r]) + 1 == one["min_headway_vehicle"]
        assert float(batch.time[m["min_step"][r]]) == one["min_headway_time_s"]
        assert m["collisions"][r] == one["collisions"]
        assert int(m["max_abs_acceleration_column"][r]) + 1 == one["max_abs_acceleration_vehicle"]
        assert int(m["max_abs_jerk_column"][r]) + 1 == one["max_abs_jerk_vehicle"]
        # independent references: plain numpy over the run's own arrays
        hr = h[:, r]
        assert one["min_headway_m"] == hr.min() and one["collision_count"] == len(batch.run(r).collisions)
        assert one["max_abs_acceleration_mps2"] == np.abs(batch.acceleration[:, r]).max()


def test_growth_rate_is_the_least_squares_slope_numpy_polyfit_finds():
    """The written-out least squares (one definition for a run and a batch) against numpy's polyfit
    of ln E on t, on an engine run and on a noisy exponential."""
    rng = np.random.default_rng(3)
    t = np.arange(0, 40, 0.1)
    noisy = np.exp(0.05 * t + 0.2 * rng.standard_normal(t.size))[:, None] * np.array([1.0, 0.3])
    s = _ring_scenario()
    r = engine.simulate(s)
    dev = analysis.series(s, r.time, r.position[:, 0], r.velocity[:, 0], r.acceleration[:, 0]).headway - 22.0
    for d, time in ((noisy, t), (dev, r.time)):
        m = analysis.window(time, 10.0)
        want = np.polyfit(time[m], np.log(np.sum(d[m] ** 2, axis=1)), 1)[0] / 2
        assert analysis.growth_rate(d, time, 10.0) == pytest.approx(want, rel=1e-11, abs=1e-15)


def test_convergence_times_of_a_batch_from_excursions_placed_by_hand():
    """The backward scan (chunks from the end, doubling, across the transient's edge, on a shrinking
    set of runs) against the definition: one past each run's last step outside the band, by hand."""
    t = np.arange(601) / 10.0
    last = [None, 0, 5, 99, 100, 101, 300, 536, 537, 544, 545, 549, 550, 590, 600]  # None: never outside
    dev = np.zeros((t.size, len(last), 3))
    for r, step in enumerate(last):
        if step is not None:
            dev[: step + 1 : 7, r, r % 3] = 0.3  # excursions up to the last one, in one column
            dev[step, r, (r + 1) % 3] = -0.25
    h_eq = np.linspace(20.0, 24.0, len(last))
    h = h_eq[None, :, None] + dev
    m = analysis.run_metrics(t, h, np.zeros_like(h), h_eq, 5.0, True, locate=False)
    want = [
        0.0 if s is None else (None if s + 1 >= t.size or t[-1] - t[s + 1] < 5.0 - 1e-9 else float(t[s + 1]))
        for s in last
    ]
    assert m["converge_time"] == want
    assert want[:3] == [0.0, 0.1, 0.6] and want[-4:] == [55.0, None, None, None]  # the hold: 5 s inside at the end
    for r, s in enumerate(last):  # one run alone: the same
        assert analysis.time_to_converge(dev[:, r], t, 0.1, hold=5.0) == want[r]
