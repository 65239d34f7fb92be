"""Bags written by the reference engine, read back by independent readers (rosbags, mcap)."""

import numpy as np
import pytest
import yaml
from conftest import PAPER, platoon_cli

from platoon_ros import bag, cdr
from platoon_ros.engine import simulate
from platoon_ros.scenario import load_scenario


@pytest.fixture(scope="module")
def engine_bag(tmp_path_factory):
    s = load_scenario(PAPER / "sim1_1_ovm_a0p8.yaml")
    result = simulate(s)
    out = tmp_path_factory.mktemp("bags") / "ovm"
    bag.write_run(result, out)
    return out, s, result


def test_rosbags_anyreader_reads_states_and_scenario(engine_bag):
    from rosbags.highlevel import AnyReader

    out, s, result = engine_bag
    with AnyReader([out]) as reader:
        topics = {c.topic: c for c in reader.connections}
        assert topics["/world/states"].msgtype == "platoon_msgs/msg/PlatoonState"
        assert topics["/world/scenario"].msgtype == "std_msgs/msg/String"
        states = [
            reader.deserialize(raw, c.msgtype) for c, _t, raw in reader.messages(connections=[topics["/world/states"]])
        ]
        (scen,) = [
            reader.deserialize(raw, c.msgtype).data
            for c, _t, raw in reader.messages(connections=[topics["/world/scenario"]])
        ]
    assert len(states) == 601  # steps + 1, from step 0
    assert [m.step for m in states] == list(range(601))
    assert states[10].header.stamp.sec == 1 and states[10].header.stamp.nanosec == 0
    assert np.array_equal(states[123].position, result.position[123, 0])
    assert np.array_equal(states[600].velocity, result.velocity[600, 0])
    assert list(states[0].vehicle_id) == list(range(1, 13))
    assert yaml.safe_load(scen) == s.to_dict()
    # the run collides (OVM at a = 0.8 on this seed), and events carry it
    events = [c for c in topics.values() if c.topic == "/world/events"]
    assert events and events[0].msgtype == "platoon_msgs/msg/WorldEvent"


def test_mcap_ros2_decoder_reads_the_bag(engine_bag):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out, _s, result = engine_bag
    (mcap_path,) = out.glob("*.mcap")
    with open(mcap_path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        positions = [m.position for _sch, ch, _msg, m in reader.iter_decoded_messages(topics=["/world/states"])]
    assert len(positions) == 601
    assert np.array_equal(np.asarray(positions[-1]), result.position[-1, 0])


def test_metadata_is_rosbag2_v9(engine_bag):
    out, _s, _r = engine_bag
    info = yaml.safe_load((out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == 9 and info["storage_identifier"] == "mcap"
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]}
    assert counts["/world/states"] == 601
    assert info["relative_file_paths"] == ["ovm_0.mcap"]


def test_cdr_matches_rclpy_serialization():
    from platoon_msgs.msg import PlatoonState, WorldEvent
    from rclpy.serialization import deserialize_message, serialize_message
    from std_msgs.msg import String

    m = PlatoonState()
    m.header.stamp.sec, m.header.stamp.nanosec = 12, 300_000_000
    m.step = 123
    m.vehicle_id = [1, 2, 3]
    m.position = [1.5, 2.5, 3.5]
    m.velocity = [0.1, 0.2, 0.3]
    m.acceleration = [-1.0, 0.0, 1.0]
    ours = cdr.platoon_state(12_300_000_000, 123, [1.5, 2.5, 3.5], [0.1, 0.2, 0.3], [-1.0, 0.0, 1.0])
    # same layout and length (rclpy leaves garbage in padding bytes, so compare decoded)
    assert len(ours) == len(serialize_message(m))
    assert deserialize_message(ours, PlatoonState) == m
    assert cdr.string("ring: true\n") == serialize_message(String(data="ring: true\n"))
    e = WorldEvent(step=7, category=2, kind="collision", vehicle_id=4, value=3.25, detail="x y")
    e.header.stamp.sec = 1
    ours_event = cdr.world_event(1_000_000_000, 7, 2, "collision", 4, 3.25, "x y")
    assert len(ours_event) == len(serialize_message(e))
    assert deserialize_message(ours_event, WorldEvent) == e
    stamp, step, x, v, a = cdr.decode_platoon_state(ours)
    assert (stamp, step) == (12_300_000_000, 123) and list(x) == [1.5, 2.5, 3.5] and list(a) == [-1.0, 0.0, 1.0]


def test_zstd_compressed_bag_reads_with_rosbags(tmp_path):
    from rosbags.highlevel import AnyReader

    out = tmp_path / "z"
    proc = platoon_cli("run", str(PAPER / "sim1_1_povm_a0p8.yaml"), "--out", str(out), "--compression", "zstd")
    assert proc.returncode == 0, proc.stderr
    with AnyReader([out]) as reader:
        n = sum(1 for c, _t, _r in reader.messages() if c.topic == "/world/states")
    assert n == 601
    run = bag.read_run(out)
    assert run.position.shape == (601, 12) and run.complete


def test_project_reader_equals_engine(engine_bag):
    out, _s, result = engine_bag
    run = bag.read_run(out)
    assert np.array_equal(run.position, result.position[:, 0])
    assert np.allclose(run.time, np.arange(601) * 0.1, atol=1e-12)


def test_a_bag_with_every_topic_of_a_run_at_the_maximum_vehicle_count_reads(tmp_path):
    """A ROS run at scenario.MAX_VEHICLES records each vehicle's position and cmd topic: its
    metadata.yaml (1 054 052 bytes, seen at N = 1000 without a namespace) is over the 1 MiB bound
    of a scenario file. The bag, here under a namespace, must still be read, analysed, its status
    shown, and overwritten with --force as ours."""
    from platoon_ros import codec
    from platoon_ros.bag.metadata import run_status
    from platoon_ros.scenario import dump
    from platoon_ros.scenario.schema import MAX_VEHICLES
    from platoon_ros.untrusted import MAX_FILE_BYTES

    n, ns = MAX_VEHICLES, "/lab/platoon"
    scenario = tmp_path / "big.yaml"
    raw = yaml.safe_load((PAPER / "sim1_1_ovm_a2p4.yaml").read_text())
    raw["vehicles"]["count"], raw["road"]["length"], raw["simulation"]["duration"] = n, 22.0 * n, 1.0
    scenario.write_text(yaml.safe_dump(raw))
    s = load_scenario(scenario)
    result = simulate(s)
    out = tmp_path / "run"
    w = bag.BagWriter(out)
    w.add_topic(f"{ns}/world/scenario", bag.STRING, bag.TRANSIENT_LOCAL)
    w.add_topic(f"{ns}/world/states", bag.PLATOON_STATE)
    w.add_topic(f"{ns}/world/events", bag.WORLD_EVENT)
    for i in range(1, n + 1):  # what the world records (ros/world/node.py, open_bag)
        w.add_topic(f"{ns}/vehicle_{i}/position", bag.VEHICLE_STATE, bag.Qos(durability="transient_local"))
        w.add_topic(f"{ns}/vehicle_{i}/cmd", bag.ACCELERATION_COMMAND)
    w.write(f"{ns}/world/scenario", 0, codec.encode_string(dump(s)))
    dt_ns = int(round(s.simulation.dt * 1e9))
    for j in range(result.position.shape[0]):
        x, v, a = result.position[j, 0], result.velocity[j, 0], result.acceleration[j, 0]
        w.write(f"{ns}/world/states", j * dt_ns, codec.encode_platoon_state(j * dt_ns, j, x, v, a))
    w.close({"backend": "ros", "status": "faults", "reason": "finished with faults: step_timeout x3"})
    assert (out / "metadata.yaml").stat().st_size > MAX_FILE_BYTES  # the case this test is about

    got = bag.read_run(out)
    assert np.array_equal(got.position, result.position[:, 0])
    assert run_status(out) == ("faults", "finished with faults: step_timeout x3")
    analyzed = platoon_cli("analyze", str(out), "--json")
    assert analyzed.returncode == 0, analyzed.stderr
    rerun = platoon_cli("run", str(scenario), "--backend", "inprocess", "--out", str(out), "--force")
    assert rerun.returncode == 0, rerun.stderr
    assert run_status(out) == ("ok", "")
