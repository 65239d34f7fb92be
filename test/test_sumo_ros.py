"""world.engine sumo on the ROS backend: real world and vehicle processes, SUMO in the world node.

Each run is a real ``platoon run --backend ros`` (its own leased ROS domain, loopback discovery);
its bag is read back with rosbags as an independent reader and compared with the in-process
engine from the scenario file plus the same overrides.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import CONFIG, PAPER, platoon_cli
from test_ros_runtime import live  # noqa: F401  (the fixture)

from platoon_ros import bag, engine
from platoon_ros.scenario import load_scenario


def _ros_run(tmp_path, path, overrides, name):
    out = tmp_path / name
    args = ["run", str(path), "--backend", "ros", "--out", str(out), "--no-progress", "--vehicles-per-process", "4"]
    for o in overrides:
        args += ["--set", o]
    done = platoon_cli(*args, timeout=180)
    assert done.returncode == 0, done.stderr[-2000:]
    return out


def _messages(out):
    from rosbags.rosbag2 import Reader

    from platoon_ros.codec.public import typestore

    store = typestore()
    got: dict[str, list] = {}
    with Reader(out) as reader:
        for conn, _, raw in reader.messages():
            if conn.topic.startswith("/world/") or conn.topic.endswith(("/sensed", "/cmd")):
                got.setdefault(conn.topic, []).append(store.deserialize_cdr(raw, conn.msgtype))
    return got


def test_ros_ring_povm_on_sumo_equals_the_internal_world(tmp_path):
    overrides = ["world.engine=sumo", "simulation.duration=8"]
    path = PAPER / "sim1_1_povm_a0p8.yaml"
    out = _ros_run(tmp_path, path, overrides, "ring")
    run = bag.read_run(out)
    internal = engine.simulate(load_scenario(path, overrides[1:]))
    in_sumo = engine.simulate(load_scenario(path, overrides))
    assert run.position.shape == internal.position[:, 0].shape
    assert np.abs(run.position - internal.position[:, 0]).max() <= 1e-6
    assert np.abs(run.velocity - internal.velocity[:, 0]).max() <= 1e-6
    # the ROS world and the in-process engine drive the same SUMO the same way: the same bits
    assert run.position.tobytes() == in_sumo.position[:, 0].tobytes()
    assert run.velocity.tobytes() == in_sumo.velocity[:, 0].tobytes()


def test_ros_highway_records_traffic_and_cut_ins(tmp_path):
    overrides = ["world.seed=10", "simulation.duration=7.5"]  # SUMO seed 10: cut-ins from t = 4.3 s
    path = CONFIG / "sumo_highway.yaml"
    out = _ros_run(tmp_path, path, overrides, "highway")
    got = _messages(out)
    steps = 76
    assert len(got["/world/states"]) == steps
    traffic = got["/world/traffic"]
    assert [m.step for m in traffic] == list(range(steps))
    assert max(len(m.ids) for m in traffic) > 0
    for m in traffic:
        assert len(m.ids) == len(m.lanes) == len(m.lane_position) == len(m.x) == len(m.y) == len(m.speed)
        assert all(not i.startswith("platoon_") for i in m.ids)  # the platoon is on /world/states
    cuts = [m for m in got["/world/events"] if m.kind == "cut_in"]
    assert cuts and all(m.category == 5 for m in cuts)
    # a cut-in's other vehicle is in that step's traffic, in the platoon's lane
    m = cuts[0]
    other = m.detail.split(" ", 1)[0]
    snap = traffic[m.step]
    assert snap.lanes[list(snap.ids).index(other)].endswith("_0")
    # the same run in process: the same states and the same cut-ins
    ref = engine.simulate(load_scenario(path, overrides))
    run = bag.read_run(out)
    assert run.position.tobytes() == ref.position[:, 0].tobytes()
    assert [(c.step, c.vehicle_id) for c in cuts] == [(e[0], e[2]) for e in ref.world.events if e[1] == "cut_in"]


@pytest.mark.slow  # about 45 s: a second ROS highway run
def test_ros_vehicle_nodes_drive_behind_a_sensed_human(tmp_path):
    """Each follower's own node gets vehicle_<i>/sensed from the world and computes its command on
    the human ahead (P-OVM's fallback OVM on the sensed gap); the world applies it unchanged."""
    from platoon_ros.model.platoon import Platoon

    overrides = ["world.seed=10", "simulation.duration=6"]  # a cut-in at 4.3 s
    path = CONFIG / "sumo_highway.yaml"
    out = _ros_run(tmp_path, path, overrides, "sensed")
    got = _messages(out)
    steps = 61
    s = load_scenario(path, overrides)
    p = Platoon.from_scenario(s)
    run = bag.read_run(out)
    ref = engine.simulate(s)
    assert run.position.tobytes() == ref.position[:, 0].tobytes()  # bit for bit with the engine
    assert run.velocity.tobytes() == ref.velocity[:, 0].tobytes()
    cuts = [m for m in got["/world/events"] if m.kind == "cut_in"]
    assert cuts
    followers = range(1, p.count)  # the open-road leader is prescribed: no sensor
    assert f"/vehicle_{p.count}/sensed" not in got
    for i in followers:
        slots = got[f"/vehicle_{i}/sensed"]
        assert [m.step for m in slots] == list(range(steps)) and {m.vehicle_id for m in slots} == {i}
    seen_human = 0
    for cut in cuts:
        i = cut.vehicle_id
        sensed = {m.step: m for m in got[f"/vehicle_{i}/sensed"]}
        cmds = {m.step: m for m in got[f"/vehicle_{i}/cmd"]}
        other = cut.detail.split(" ", 1)[0]
        j = cut.step
        while j < steps - 1 and sensed[j].header.frame_id == other:
            m = sensed[j]
            gap = m.position - run.position[j, i - 1]
            if j == cut.step:
                assert abs(gap - cut.value) <= 1e-9  # the event's head-to-head gap
            # the paper's OVM on the sensed gap, by hand: a (V(dx) - v)
            expected = p.a * (p.V.scalar(gap) - run.velocity[j, i - 1])
            assert cmds[j].mode == "ovm"
            assert abs(cmds[j].acceleration - expected) <= 1e-12
            # the world applied the vehicle's own command
            assert run.acceleration[j, i - 1] == cmds[j].acceleration
            seen_human += 1
            j += 1
    assert seen_human > 0
    # while the platoon predecessor is ahead, the sensed slot is empty and the law is its own
    i = cuts[0].vehicle_id
    before = got[f"/vehicle_{i}/sensed"][0]
    assert before.header.frame_id == "" and got[f"/vehicle_{i}/cmd"][0].mode == "povm"


@pytest.mark.slow  # about 50 s: a ROS highway run under attack
def test_forged_sensed_copies_are_refused_and_the_run_equals_the_engine(live):  # noqa: F811
    """Only the world may publish a vehicle's sensed topic: poison on /vehicle_1/sensed from
    another node is refused before decoding, reported once, and changes nothing."""
    from test_adversarial import assert_foreign_refused, attack

    overrides = ["world.seed=10", "simulation.duration=5"]
    sets = [a for o in overrides for a in ("--set", o)]
    path = CONFIG / "sumo_highway.yaml"
    topic = "/vehicle_1/sensed"
    run = live("sensed_poison", str(path), *sets, "--wait-observers", "1", "--step-timeout", "10")
    code, stdout, gid, _sent = attack(run, "poison", topic, 1, "--steps", "50", timeout=180)
    assert code == 3, stdout  # faults were reported
    rec = bag.read_run(run.out)
    ref = engine.simulate(load_scenario(path, overrides))
    assert rec.position.tobytes() == ref.position[:, 0].tobytes()
    assert rec.velocity.tobytes() == ref.velocity[:, 0].tobytes()
    assert_foreign_refused(rec, stdout, gid, topic, [1])
