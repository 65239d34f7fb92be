"""world.engine sumo on the ROS backend: real world and vehicle processes, SUMO in the world node.

Each run is a real ``platoon run --backend ros`` (its own leased ROS domain, loopback discovery);
its bag is read back with rosbags as an independent reader and compared with the in-process
engine from the scenario file plus the same overrides.
"""

from __future__ import annotations

import numpy as np
from conftest import CONFIG, PAPER, platoon_cli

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
            if conn.topic in ("/world/traffic", "/world/events", "/world/states"):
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
