"""world.engine sumo on the in-process backend: SUMO (libsumo 1.28) advances the kernel's state.

The reference is the internal world (the paper's integrator, ``model.world.advance``), which SUMO
must equal within 1e-6 m on every state of the paper's ring without background traffic
(docs/design/sumo-world.md). Then the highway's cut-ins against a hand computation of the fallback
law, and bad input: one line, exit status 2.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from conftest import CONFIG, PAPER, platoon_cli

from platoon_ros import engine
from platoon_ros.errors import InputError
from platoon_ros.scenario import load_scenario

HIGHWAY = CONFIG / "sumo_highway.yaml"
NET = CONFIG / "sumo_highway.net.xml"
TOL = 1e-6


def _equal_worlds(path, overrides):
    internal = engine.simulate(load_scenario(path, overrides))
    sumo = engine.simulate(load_scenario(path, [*overrides, "world.engine=sumo"]))
    assert internal.world is None and sumo.world is not None  # SUMO really advanced the second
    assert sumo.position.shape == internal.position.shape
    dx = np.abs(sumo.position - internal.position).max()
    dv = np.abs(sumo.velocity - internal.velocity).max()
    assert dx <= TOL and dv <= TOL, (dx, dv)
    np.testing.assert_array_equal(sumo.position[0], internal.position[0])
    return internal, sumo, dx


def test_paper_ring_ovm_in_sumo_equals_the_internal_world():
    internal, sumo, dx = _equal_worlds(PAPER / "sim1_1_ovm_a1p6.yaml", [])
    # SUMO's own arithmetic (a = (v' - v) / dt, then (v + a dt / 2) dt): not the same bits, so not a copy
    assert dx > 0
    # the ring is closed in SUMO: the vehicles went round it, more than one lap
    assert (sumo.position[-1] - sumo.position[0]).min() > internal.scenario.road.length


def test_paper_ring_povm_in_sumo_equals_the_internal_world():
    _equal_worlds(PAPER / "sim1_1_povm_a0p8.yaml", [])


def test_ring_with_a_leader_delay_in_sumo_equals_the_internal_world():
    _equal_worlds(PAPER / "sim1_1_povm_a2p4.yaml", ["network.leader.delay=0.5", "simulation.duration=40"])


def test_open_road_tovm_with_leader_delay_and_brake_on_the_sumo_highway_equals_the_open_road():
    """config/open_tovm_delay.yaml (0.3 s leader delay, a set_velocity disturbance) on the open road
    and on the SUMO highway without traffic: the same states."""
    internal = engine.simulate(load_scenario(CONFIG / "open_tovm_delay.yaml"))
    on = ["world.engine=sumo", "road.type=sumo", f"road.net={NET}", "road.route=[entry, hw]"]
    sumo = engine.simulate(load_scenario(CONFIG / "open_tovm_delay.yaml", on))
    assert np.abs(sumo.position - internal.position).max() <= TOL
    assert np.abs(sumo.velocity - internal.velocity).max() <= TOL
    assert sumo.velocity[200, 0, 5] == pytest.approx(5.0, abs=TOL)  # the disturbance reached SUMO


def test_the_traci_path_of_sumo_gui_gives_libsumos_bits():
    """--sumo-gui drives SUMO through TraCI (a socket) instead of libsumo: here the headless ``sumo``
    binary through TraCI, which must give the very states libsumo gives."""
    from platoon_ros.model.fleet import Fleet
    from platoon_ros.model.kernel import StepKernel, run_batch
    from platoon_ros.model.platoon import Platoon
    from platoon_ros.sumo.world import SumoWorld

    s = load_scenario(CONFIG / "ring_povm.yaml", ["world.engine=sumo", "simulation.duration=10"])
    p = Platoon.from_scenario(s)
    world = SumoWorld(s, traci=True)
    assert world.api.__name__ == "traci"
    kernel = StepKernel(s, world_engine=world)
    try:
        run_batch(kernel, Fleet(p, dict(p.params), 1))
    finally:
        world.close()
    assert not world.tmp.exists()  # its temporary net and routes are gone
    libsumo = engine.simulate(s)
    assert kernel.position.tobytes() == libsumo.position.tobytes()
    assert kernel.velocity.tobytes() == libsumo.velocity.tobytes()


def _ov_triangular(h, length=5.0, v_max=30.0, rho_c=5.0 / 37.0, rho_max=5.0 / 7.0):
    """The paper's triangular V_I, written out: occupancy rho = length / h; v_max up to rho_c,
    0 from rho_max, v_max rho_c (rho - rho_max) / (rho (rho_c - rho_max)) between."""
    rho = length / h
    if rho <= rho_c:
        return v_max
    if rho >= rho_max:
        return 0.0
    return v_max * rho_c * (rho - rho_max) / (rho * (rho_c - rho_max))


def test_highway_cut_ins_are_recorded_and_the_fallback_follows_the_sensed_vehicle():
    s = load_scenario(HIGHWAY, ["simulation.duration=12"])
    r = engine.simulate(s)
    cuts = [e for e in r.world.events if e[1] == "cut_in"]
    assert cuts, "no cut-in in the shipped highway's first 12 s"
    assert any(len(t.ids) for t in r.world.traffic)  # the background traffic was there
    assert len(r.world.traffic) == r.position.shape[0]  # one snapshot per state
    step, _, vid, gap, detail = cuts[0]
    assert "cut in ahead of vehicle" in detail and 0 < gap < 100
    # P-OVM's fallback (OVM, same a) on the sensed gap, by hand: a [V(gap) - v]
    v = r.velocity[step, 0, vid - 1]
    expected = s.model["a"] * (_ov_triangular(gap) - v)
    assert r.acceleration[step, 0, vid - 1] == pytest.approx(expected, rel=1e-9, abs=1e-9)
    # the policy matters: with keep, P-OVM looks at its leader only and commands something else
    keep = engine.simulate(load_scenario(HIGHWAY, ["simulation.duration=12", "world.cut_in_policy=keep"]))
    np.testing.assert_array_equal(keep.acceleration[:step], r.acceleration[:step])
    assert keep.acceleration[step, 0, vid - 1] != r.acceleration[step, 0, vid - 1]


def test_highway_bag_has_traffic_and_cut_ins_and_analyze_reports_them(tmp_path):
    out = tmp_path / "hw"
    quick = ["--set", "world.seed=10", "--set", "simulation.duration=7.5"]  # seed 10: cut-ins from 4.3 s
    done = platoon_cli("run", str(HIGHWAY), "--backend", "inprocess", "--out", str(out), *quick)
    assert done.returncode == 0, done.stderr
    from rosbags.rosbag2 import Reader

    from platoon_ros.codec.public import typestore

    store = typestore()
    traffic, cut_ins = 0, []
    with Reader(out) as reader:
        for conn, _, raw in reader.messages():
            if conn.topic == "/world/traffic":
                msg = store.deserialize_cdr(raw, conn.msgtype)
                assert len(msg.ids) == len(msg.speed) == len(msg.lanes)
                traffic += 1
            elif conn.topic == "/world/events":
                msg = store.deserialize_cdr(raw, conn.msgtype)
                if msg.kind == "cut_in":
                    assert msg.category == 5
                    cut_ins.append(msg.vehicle_id)
    assert traffic == 76 and cut_ins
    shown = platoon_cli("analyze", str(out))
    assert shown.returncode == 0, shown.stderr
    assert f"cut-ins in hw: {len(cut_ins)} (world.cut_in_policy fallback)" in shown.stdout
    assert "ran ovm" in shown.stdout


BAD = [
    ("world.engine=bogus", "world.engine = 'bogus': must be one of internal, sumo"),
    ("road.route=[hw, entry]", "road.route[1] = 'entry': not reachable from 'hw'"),
    ("road.route=[nowhere]", "road.route[0] = 'nowhere': no such edge"),
    ("road.route=[]", "road.route = []: must be a list of 1..10000 edge ids"),
    ("road.lanes=[3]", "road.lanes = [3]: edge 'entry' has 3 lane(s)"),
    ("road.lanes=[0, 3]", "road.lanes = [0, 3]: edge 'entry' has 3 lane(s)"),
    ("road.lanes=[]", "road.lanes = []: must be a list of distinct lane indices"),
    ("road.lanes=[1, 1]", "road.lanes = [1, 1]: must be a list of distinct lane indices"),
    ("road.lanes=[-1]", "road.lanes = [-1]: must be a list of distinct lane indices"),
    ("road.lanes=right", "road.lanes = 'right': must be a list of distinct lane indices"),
    ("road.lane=0", "road.lane and road.lanes: give one"),
    ("road.net=missing.net.xml", "missing.net.xml': no such file"),
    ("simulation.dt=0.0005", "world.engine sumo steps whole milliseconds"),
    ("world.traffic_flow=-1", "world.traffic_flow = -1: must be a number of vehicles per hour"),
    ("world.engine=internal", "world.traffic_flow = 4800.0: only with world.engine sumo"),
    ("world.cut_in_policy=maybe", "world.cut_in_policy = 'maybe': must be one of fallback, keep"),
    ("world.seed=-3", "world.seed = -3: must be a whole number"),
    ("model={type: cacc_ploeg}", "a law with memory cannot take a cut-in's sensed predecessor"),
]


@pytest.mark.parametrize("override, message", BAD)
def test_bad_sumo_input_is_one_line(override, message):
    with pytest.raises(InputError) as err:
        load_scenario(HIGHWAY, [override])
    assert message in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize("override, message", [BAD[0], BAD[2], BAD[5]])
def test_bad_sumo_input_exits_2_with_one_line_and_writes_nothing(tmp_path, override, message):
    done = platoon_cli("run", str(HIGHWAY), "--backend", "inprocess", "--out", str(tmp_path / "b"), "--set", override)
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1 and message in done.stderr, done.stderr
    assert not (tmp_path / "b").exists()


def test_ring_with_background_traffic_is_refused():
    with pytest.raises(InputError, match="background traffic needs road.type sumo"):
        load_scenario(CONFIG / "ring_ovm.yaml", ["world.engine=sumo", "world.traffic_flow=100"])


def test_a_file_that_is_not_a_network_is_one_line(tmp_path):
    bad = tmp_path / "bad.net.xml"
    bad.write_text("<net><edge id=")
    with pytest.raises(InputError) as err:
        load_scenario(HIGHWAY, [f"road.net={bad}"])
    assert "not a SUMO network" in str(err.value) and "\n" not in str(err.value)


def test_sumo_gui_without_a_display_is_refused_in_one_line(tmp_path):
    env = {"DISPLAY": "", "WAYLAND_DISPLAY": ""}
    done = platoon_cli("run", str(HIGHWAY), "--sumo-gui", "--out", str(tmp_path / "g"), env=env)
    assert done.returncode == 2
    assert done.stderr == "platoon run: error: --sumo-gui: no display (DISPLAY is not set); run without --sumo-gui\n"
    assert not (tmp_path / "g").exists()


def test_missing_sumo_binaries_are_one_line(tmp_path):
    """A SUMO_HOME without bin/ and no sumo on PATH: a real lookup that finds nothing."""
    fake = tmp_path / "site" / "sumo"
    fake.mkdir(parents=True)
    (fake / "__init__.py").write_text(f"SUMO_HOME = {str(tmp_path / 'empty')!r}\n")
    code = (
        "import sys; sys.path.insert(0, sys.argv[1]); import os; os.environ['PATH'] = '/nonexistent'\n"
        "from platoon_ros import cli; sys.exit(cli.main(sys.argv[2:]))"
    )
    args = ["run", str(CONFIG / "ring_ovm.yaml"), "--set", "world.engine=sumo", "--backend", "inprocess"]
    done = subprocess.run(
        [sys.executable, "-c", code, str(tmp_path / "site"), *args, "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1 and "the SUMO program 'sumo' is missing" in done.stderr
    assert not (tmp_path / "o").exists()  # found before --out was touched


def test_the_default_run_does_not_import_sumo():
    code = (
        "import sys; from platoon_ros import engine; from platoon_ros.scenario import load_scenario\n"
        f"engine.simulate(load_scenario({str(CONFIG / 'ring_povm.yaml')!r}))\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('libsumo', 'traci', 'sumolib', 'sumo')))"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"


def test_keep_policy_drives_through_the_human_and_the_cut_out_says_how_close():
    """P-OVM unchanged (``keep``) does not see the human ahead: vehicle 1 overruns it (SUMO's
    collisions are off), and the cut-out's value, the episode's closest gap, is below zero."""
    from platoon_ros.sumo.report import cut_ins

    s = load_scenario(HIGHWAY, ["simulation.duration=18", "world.cut_in_policy=keep"])
    r = engine.simulate(s)
    events = {(e[1], e[2]): e for e in r.world.events}
    cut_in, cut_out = events[("cut_in", 1)], events[("cut_out", 1)]
    assert cut_out[0] > cut_in[0] and cut_out[3] < 0 < cut_in[3]
    assert cut_out[4].startswith(cut_in[4].split(" ", 1)[0])  # the same human
    dicts = [{"step": e[0], "kind": e[1], "vehicle_id": e[2], "value": e[3], "detail": e[4]} for e in r.world.events]
    report = {c["vehicle"]: c for c in cut_ins(s, r.time, r.acceleration[:, 0], dicts)}
    assert report[1]["closest_gap_m"] == cut_out[3] and report[1]["law"] == "povm"
    assert report[1]["duration_s"] == pytest.approx((cut_out[0] - cut_in[0]) * 0.1)


def test_held_traffic_is_bounded_and_the_bag_says_where_it_stops(monkeypatch):
    from platoon_ros.sumo import world as sumo_world

    monkeypatch.setattr(sumo_world, "MAX_HELD_TRAFFIC", 200)
    r = engine.simulate(load_scenario(HIGHWAY, ["simulation.duration=5"]))
    held = sum(len(t.ids) for t in r.world.traffic)
    cut = [e for e in r.world.events if e[1] == "traffic_truncated"]
    assert len(cut) == 1 and cut[0][0] == r.world.traffic[-1].step
    assert 200 < held <= 200 + max(len(t.ids) for t in r.world.traffic)
    assert len(r.world.traffic) < r.position.shape[0]


def test_road_lanes_reserve_lanes_for_the_platoon_and_lane_is_its_alias():
    """road.lanes: the platoon drives in the first; background traffic enters on the others only."""
    from platoon_ros.sumo.world import SumoWorld

    s = load_scenario(HIGHWAY, ["road.lanes=[1, 2]", "simulation.duration=3"])
    assert s.road.lanes == (1, 2) and s.road.lane is None
    world = SumoWorld(s)
    try:
        assert {world.api.vehicle.getLaneIndex(f"platoon_{i}") for i in range(1, 9)} == {1}
    finally:
        world.close()
    r = engine.simulate(s)
    humans = {i for t in r.world.traffic for i in t.ids}
    assert humans and all(i.startswith("traffic_lane0.") for i in humans)  # lanes 1, 2 are the platoon's
    # road.lane k is road.lanes [k], and a resolved scenario resolves to itself
    alias = load_scenario(HIGHWAY, ["road.lanes=null", "road.lane=2"])
    assert alias.road.lanes == (2,) and alias.road.lane is None
    from platoon_ros.scenario import resolve

    assert resolve(alias.to_dict()) == alias
    for override, message in [("road.lane=3", "road.lanes = [3]: edge 'entry' has 3 lane(s)"),
                              ("road.lane=x", "road.lane = 'x': must be a lane index")]:  # fmt: skip
        with pytest.raises(InputError) as err:
            load_scenario(HIGHWAY, ["road.lanes=null", override])
        assert message in str(err.value) and "\n" not in str(err.value)
    with pytest.raises(InputError, match="road.lanes: only for road.type sumo"):
        load_scenario(CONFIG / "ring_povm.yaml", ["road.lanes=[0]"])
