"""Recording a live ROS 2 domain, replaying bags into it, and the live analysis node: real processes.

Every process runs on its own ROS domain (the runtime's allocator) with discovery on loopback,
and is stopped by pid in a finally block.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import time
from pathlib import Path

import pytest
from conftest import PAPER, VENV_BIN, platoon_cli

from platoon_ros import bag, engine
from platoon_ros.scenario import load_scenario

PLATOON = str(VENV_BIN / "platoon")


@pytest.fixture
def ros_env():
    """An environment with a private ROS domain, held for the test."""
    from platoon_ros.ros import domain

    lease = domain.acquire()
    try:
        yield domain.ros_environment(lease.domain_id) | {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    finally:
        lease.close()


@pytest.fixture
def procs():
    """Start processes with ``procs(args, env)``; every one is killed (by pid) at the end."""
    started: list[subprocess.Popen] = []

    def start(args, env, **kw):
        p = subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)
        started.append(p)
        return p

    try:
        yield start
    finally:
        for p in started:
            if p.poll() is None:
                p.kill()
            try:
                p.communicate(timeout=10)
            except subprocess.TimeoutExpired:
                pass


def _wait_line(p: subprocess.Popen, needle: str) -> list[str]:
    """Read p's stdout until a line contains needle; the lines read. It waits for that line or for p
    to end, not for a time: the recorder subscribes (a line each) before it says 'recording to',
    which took over 30 s under a load of 47 (a hang is bounded by pytest.ini's per-test timeout)."""
    seen = []
    while line := p.stdout.readline():
        seen.append(line)
        if needle in line:
            return seen
    p.wait()
    raise AssertionError(f"{needle!r} not printed; got {seen!r}, status {p.returncode}, stderr {p.stderr.read()}")


def _observed_run(procs, tmp_path, until: str, *extra: str) -> tuple[subprocess.Popen, int, str]:
    """``platoon run`` of sim1_1_povm_a0p8 (5 s, on ROS, into tmp_path/run) whose step 0 waits for one
    observer: (the run, its domain id, the first stderr line that contains ``until``)."""
    run = procs(
        [PLATOON, "run", str(PAPER / "sim1_1_povm_a0p8.yaml"), "--backend", "ros", "--out", str(tmp_path / "run")]
        + ["--set", "simulation.duration=5", *extra, "--wait-observers", "1"],
        {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"},
    )
    domain_id = None  # the line or the run's end, not a time: the world's graph_timeout bounds start-up
    while until not in (line := run.stderr.readline()):
        assert line, "the run ended before it started"
        if m := re.search(r"ROS_DOMAIN_ID=(\d+)", line):
            domain_id = int(m.group(1))
    if m := re.search(r"ROS_DOMAIN_ID=(\d+)", line):
        domain_id = int(m.group(1))
    assert domain_id is not None, "the run did not name its domain"
    return run, domain_id, line


def _source_bag(tmp_path, duration=None, name="sim1_1_ovm_a0p8.yaml") -> tuple[Path, dict]:
    over = [] if duration is None else [f"simulation.duration={duration}"]
    s = load_scenario(PAPER / name, over)
    out = tmp_path / "source"
    bag.write_run(engine.simulate(s), out)
    return out, s


def _raw(path, topic):
    return [data for t, _type, _ts, data in bag.iter_raw(path) if t == topic]


def _recorded(path, topic) -> int:
    """Messages on ``topic`` in the complete chunks of a recording still being written."""
    try:
        return sum(1 for _ in bag.iter_raw(path, {topic}))
    except (bag.BagError, OSError):
        return 0  # no file yet, or no complete chunk


def _stop(p: subprocess.Popen, sig=signal.SIGINT, timeout=30) -> tuple[int, str, str]:
    p.send_signal(sig)
    out, err = p.communicate(timeout=timeout)
    return p.returncode, out, err


def test_replay_into_the_recorder_round_trip(tmp_path, ros_env, procs):
    """Replay delivers every recorded message, in order; the recording opens with rosbags and mcap."""
    source, s = _source_bag(tmp_path)
    rec = procs([PLATOON, "record", "--out", str(tmp_path / "rec")], ros_env)
    _wait_line(rec, "recording to")
    play = procs([PLATOON, "replay", str(source), "--rate", "30", "--wait-subscribers", "1"], ros_env)
    out, err = play.communicate(timeout=120)
    assert play.returncode == 0, err
    assert "replay done: 622 messages published" in out
    code, out, err = _stop(rec)
    assert code == 0, err
    assert "bag closed" in out
    recorded = tmp_path / "rec"
    assert (recorded / "metadata.yaml").is_file()
    # every message, byte for byte, in the order it was recorded; DDS may pad a payload to 4 bytes
    for topic in (bag.STATES_TOPIC, bag.SCENARIO_TOPIC, bag.EVENTS_TOPIC):
        got, sent = _raw(recorded, topic), _raw(source, topic)
        assert len(got) == len(sent), topic
        for g, o in zip(got, sent):
            assert g[: len(o)] == o and len(g) - len(o) < 4 and not any(g[len(o) :]), topic
    assert len(_raw(recorded, bag.STATES_TOPIC)) == s.steps + 1

    # independent reader 1: rosbags
    from rosbags.highlevel import AnyReader

    with AnyReader([recorded]) as reader:
        conns = [c for c in reader.connections if c.topic == bag.STATES_TOPIC]
        steps = [reader.deserialize(raw, c.msgtype).step for c, _t, raw in reader.messages(connections=conns)]
    assert steps == list(range(s.steps + 1))
    # independent reader 2: mcap with mcap-ros2-support's decoder
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with open(next(recorded.glob("*.mcap")), "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        decoded = [
            m.vehicle_id.tolist() if hasattr(m.vehicle_id, "tolist") else list(m.vehicle_id)
            for _s, _c, _m, m in reader.iter_decoded_messages(topics=[bag.STATES_TOPIC])
        ]
        summary = reader.get_summary()
    assert len(decoded) == s.steps + 1 and decoded[0] == list(range(1, 13))
    latched = [c for c in summary.channels.values() if c.topic == bag.SCENARIO_TOPIC][0]
    assert "transient_local" in latched.metadata["offered_qos_profiles"]
    info = platoon_cli("bag", "info", str(recorded))
    assert (
        info.returncode == 0
        and "Topic: /world/states | Type: platoon_msgs/msg/PlatoonState | Count: 601" in info.stdout
        and "counts from the summary" in info.stdout
    )


def test_live_analysis_of_a_replay_equals_the_offline_analysis(tmp_path, ros_env, procs):
    source, _ = _source_bag(tmp_path)
    live = procs([PLATOON, "analyze", "--live", "--json", "--timeout", "90"], ros_env)
    deadline = time.monotonic() + 30
    while "listening" not in (line := live.stderr.readline()):
        assert time.monotonic() < deadline and line, "analysis node did not start"
    play = procs(
        [
            PLATOON,
            "replay",
            str(source),
            "--rate",
            "30",
            "--wait-subscribers",
            "1",
            "--topics",
            "/world/scenario",
            "/world/states",
        ],
        ros_env,
    )
    assert play.wait(timeout=120) == 0
    out, err = live.communicate(timeout=60)
    assert live.returncode == 0, err
    online = json.loads(out)[0]
    offline = json.loads(platoon_cli("analyze", str(source), "--json").stdout)[0]
    assert online.pop("bag") is None and offline.pop("bag") == str(source)
    assert (offline.pop("status"), offline.pop("reason")) == ("ok", "")  # from the bag's metadata only
    assert online == offline


def test_a_run_that_waits_for_an_observer_is_analysed_live_from_step_0(tmp_path, procs):
    """--wait-observers 1: step 0 waits for 'platoon analyze --live', started after the run, so the
    live analysis sees every state and equals the offline analysis of the run's own bag."""
    from platoon_ros.ros import domain

    # the launcher leases the run's domain and holds it; the observer joins the domain it names
    run, domain_id, line = _observed_run(procs, tmp_path, "graph complete", "--vehicles-per-process", "12")
    env = domain.ros_environment(domain_id) | {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    # the vehicles are matched and the world waits: without an observer it would be done by now
    assert "waiting for 1 observer(s) on /world/states and /world/scenario" in line
    time.sleep(1.0)
    assert run.poll() is None
    live = procs([PLATOON, "analyze", "--live", "--json", "--timeout", "90", "--domain-id", str(domain_id)], env)
    out, err = live.communicate(timeout=120)
    assert live.returncode == 0, err
    assert run.wait(timeout=60) == 0, run.stderr.read()
    online = json.loads(out)[0]
    offline = json.loads(platoon_cli("analyze", str(tmp_path / "run"), "--json").stdout)[0]
    assert online.pop("bag") is None and offline.pop("bag") == str(tmp_path / "run")
    assert (offline.pop("status"), offline.pop("reason")) == ("ok", "")  # from the bag's metadata only
    assert online["complete"] is True and online == offline


def test_recorder_killed_hard_leaves_complete_chunks_readable(tmp_path, ros_env, procs):
    source, _ = _source_bag(tmp_path)
    rec = procs(
        [
            PLATOON,
            "record",
            "--out",
            str(tmp_path / "rec"),
            "--topics",
            "/world/states",
            "/world/scenario",
            "--flush-period",
            "0.2",
        ],
        ros_env,
    )
    _wait_line(rec, "recording to")
    play = procs(
        [
            PLATOON,
            "replay",
            str(source),
            "--rate",
            "4",
            "--wait-subscribers",
            "1",
            "--topics",
            "/world/states",
            "/world/scenario",
        ],
        ros_env,
    )
    mcap_path = tmp_path / "rec" / "rec_0.mcap"
    deadline = time.monotonic() + 60
    while not (mcap_path.exists() and mcap_path.stat().st_size > 60_000):  # several flushed chunks
        assert time.monotonic() < deadline, "the recorder wrote nothing to disk"
        assert play.poll() is None, "replay ended before the recorder had written"
        time.sleep(0.1)
    os.kill(rec.pid, signal.SIGKILL)
    rec.wait(timeout=10)
    play.send_signal(signal.SIGINT)
    assert play.wait(timeout=30) == 0
    assert not (tmp_path / "rec" / "metadata.yaml").exists()

    run = bag.read_run(tmp_path / "rec")  # our reader: the partial run
    assert run.complete is False and 10 < len(run.step) < 601
    assert list(run.step) == list(range(len(run.step)))
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader

    from platoon_ros.codec import decode

    decoded = 0
    schemas, channel_type = {}, {}
    with open(mcap_path, "rb") as f:
        try:
            for record in StreamReader(f).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record.name
                elif isinstance(record, Channel):
                    channel_type[record.id] = schemas[record.schema_id]
                elif isinstance(record, Message):
                    decode(channel_type[record.channel_id], record.data)  # every message decodes
                    decoded += 1
        except Exception as err:  # the cut-off tail: the stream reader stops at the incomplete record
            assert type(err).__module__.startswith(("mcap", "struct", "builtins")), err
    assert decoded == len(run.step) + 1  # + the scenario
    info = platoon_cli("bag", "info", str(tmp_path / "rec"))
    assert info.returncode == 0, info.stderr
    assert "TRUNCATED" in info.stdout and f"Count: {len(run.step)}" in info.stdout
    analyzed = platoon_cli("analyze", str(tmp_path / "rec"), "--json")
    assert analyzed.returncode == 0 and json.loads(analyzed.stdout)[0]["complete"] is False


def test_recorder_sigterm_finalizes_and_records_only_the_chosen_topics(tmp_path, ros_env, procs):
    source, _ = _source_bag(tmp_path, duration=3.0)
    rec = procs(
        [PLATOON, "record", "--out", str(tmp_path / "rec"), "--topics", "/world/states", "--compression", "zstd"],
        ros_env,
    )
    _wait_line(rec, "recording to")
    other = procs(
        [PLATOON, "replay", str(source), "--loop", "--topics", "/world/scenario", "/world/events"], ros_env
    )  # topics on the domain that the recorder must leave alone
    play = procs(
        [PLATOON, "replay", str(source), "--rate", "10", "--wait-subscribers", "1", "--topics", "/world/states"],
        ros_env,
    )
    assert play.wait(timeout=120) == 0
    code, out, _ = _stop(rec, signal.SIGTERM)
    assert code == 0 and "bag closed" in out
    _stop(other)
    info = bag.bag_info(tmp_path / "rec")
    assert [t.name for t in info.topics] == ["/world/states"] and info.complete
    assert info.topics[0].count == 31
    assert (tmp_path / "rec" / "metadata.yaml").is_file()
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader

    with open(info.path, "rb") as f:
        chunks = list(make_reader(f).get_summary().chunk_indexes)
    assert chunks and all(c.compression == "zstd" for c in chunks)
    with AnyReader([tmp_path / "rec"]) as reader:
        steps = [reader.deserialize(raw, c.msgtype).step for c, _t, raw in reader.messages()]
    assert steps == list(range(31))


def test_replay_clock_and_loop(tmp_path, ros_env, procs):
    source, _ = _source_bag(tmp_path, duration=1.0)
    rec = procs([PLATOON, "record", "--out", str(tmp_path / "rec"), "--topics", "/clock", "/world/states"], ros_env)
    _wait_line(rec, "recording to")
    play = procs(
        [
            PLATOON,
            "replay",
            str(source),
            "--rate",
            "5",
            "--clock",
            "--loop",
            "--wait-subscribers",
            "1",
            "--topics",
            "/world/states",
        ],
        ros_env,
    )
    deadline = time.monotonic() + 60
    lines = []
    while sum("subscribed to" in x for x in lines) < 2:
        assert time.monotonic() < deadline
        lines.append(rec.stdout.readline())
    # it loops (the bag is 1 s long at rate 5: 0.2 s per pass) until the recording, as the
    # recorder flushes it (every 0.5 s, whole chunks), holds more than two passes
    deadline = time.monotonic() + 120
    while _recorded(tmp_path / "rec", "/world/states") <= 2 * 11:
        assert time.monotonic() < deadline and play.poll() is None and rec.poll() is None
        time.sleep(0.1)  # polling the file: the recorder says nothing per message
    code, out, err = _stop(play)
    assert code == 0, err
    _stop(rec)
    info = {t.name: t.count for t in bag.bag_info(tmp_path / "rec").topics}
    assert info["/world/states"] > 2 * 11  # more than two passes of the 11 states
    assert info["/clock"] > 0
    from platoon_ros.codec import decode

    clocks = [decode(bag.CLOCK, d).clock for d in _raw(tmp_path / "rec", "/clock")]
    # --clock without HZ: 40 Hz ticks of the bag's time (0 to 1 s; at rate 5, 0.125 s of bag time apart)
    stamps = [c.sec * 10**9 + c.nanosec for c in clocks]
    assert all(0 <= t <= 10**9 for t in stamps) and len(set(stamps)) > 2


@pytest.mark.parametrize(
    "args, needle",
    [
        (["replay", "/nonexistent/bag"], "no such file"),
        (["replay", "BAG", "--rate", "0"], "--rate"),
        (["replay", "BAG", "--topics", "/nope"], "/nope not in the bag"),
        (["record", "--out", "NONEMPTY"], "not empty"),
        (["record", "--out", "NEW", "--duration", "-1"], "--duration"),
        (["record", "--out", "NEW", "--topics", "world"], "starts with '/'"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path, ros_env, args, needle):
    source, _ = _source_bag(tmp_path, duration=1.0)
    (tmp_path / "nonempty").mkdir()
    (tmp_path / "nonempty" / "x").write_text("x")
    subst = {"BAG": str(source), "NONEMPTY": str(tmp_path / "nonempty"), "NEW": str(tmp_path / "new")}
    r = platoon_cli(*[subst.get(a, a) for a in args], env=ros_env, timeout=60)
    assert r.returncode == 2, r.stderr
    assert needle in r.stderr and len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr


def test_bag_info_of_a_truncated_file(tmp_path):
    s = load_scenario(PAPER / "sim1_1_povm_a0p8.yaml")
    w = bag.BagWriter(tmp_path / "b", chunk_size=8192)
    from platoon_ros import cdr
    from platoon_ros.scenario import dump

    w.add_topic(bag.SCENARIO_TOPIC, bag.STRING, bag.TRANSIENT_LOCAL)
    w.add_topic(bag.STATES_TOPIC, bag.PLATOON_STATE)
    w.add_topic(bag.EVENTS_TOPIC, bag.WORLD_EVENT)  # no messages: still listed
    w.write(bag.SCENARIO_TOPIC, 0, cdr.string(dump(s)))
    r = engine.simulate(s)
    for j in range(601):
        w.write(bag.STATES_TOPIC, j, cdr.platoon_state(j, j, r.position[j, 0], r.velocity[j, 0], r.acceleration[j, 0]))
    w.close()
    full = platoon_cli("bag", "info", str(tmp_path / "b"))
    assert full.returncode == 0 and "Topic: /world/events | Type: platoon_msgs/msg/WorldEvent | Count: 0" in full.stdout
    data = (tmp_path / "b" / "b_0.mcap").read_bytes()
    (tmp_path / "cut.mcap").write_bytes(data[: int(len(data) * 0.6)])
    cut = platoon_cli("bag", "info", str(tmp_path / "cut.mcap"))
    assert cut.returncode == 0, cut.stderr
    assert "TRUNCATED" in cut.stdout and "counts from the stream" in cut.stdout
    count = int(cut.stdout.split("/world/states | Type: platoon_msgs/msg/PlatoonState | Count: ")[1].split()[0])
    assert 100 < count < 601
    assert count == sum(1 for t, *_ in bag.iter_raw(tmp_path / "cut.mcap") if t == bag.STATES_TOPIC)
    (tmp_path / "tiny.mcap").write_bytes(data[:5])
    tiny = platoon_cli("bag", "info", str(tmp_path / "tiny.mcap"))
    assert tiny.returncode == 2 and "cut short" in tiny.stderr and "Traceback" not in tiny.stderr


@pytest.mark.slow
def test_record_a_live_ros_runtime_run(tmp_path, procs):
    """platoon record on a real distributed run: /world/states has steps + 1 messages, equal to the run's bag."""
    from platoon_ros.ros import domain

    # the launcher leases the run's domain and holds it; step 0 waits for the recorder, started
    # on the domain the launcher names
    run, domain_id, _line = _observed_run(procs, tmp_path, "ROS_DOMAIN_ID=")
    env = domain.ros_environment(domain_id) | {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    rec = procs([PLATOON, "record", "--out", str(tmp_path / "rec")], env)
    _wait_line(rec, "recording to")
    out, err = run.communicate(timeout=180)
    assert run.returncode == 0, err
    code, rec_out, rec_err = _stop(rec)
    assert code == 0, rec_err
    recorded = bag.read_run(tmp_path / "rec")
    own = bag.read_run(tmp_path / "run")
    assert len(recorded.step) == 51 == len(own.step)
    import numpy as np

    np.testing.assert_array_equal(recorded.position, own.position)
    np.testing.assert_array_equal(recorded.velocity, own.velocity)
    topics = {t.name for t in bag.bag_info(tmp_path / "rec").topics}
    assert {"/world/states", "/world/scenario"} <= topics and len(topics) > 3  # the vehicles' topics too
    # stamped in sim time, exactly as the run's bag: each /clock with its own time, each state with
    # the /clock sent last before it (by DDS source time), which is its own step's
    rec_clock = [t for t, _d in bag.read_topic(tmp_path / "rec", "/clock")]
    assert rec_clock == [t for t, _d in bag.read_topic(tmp_path / "run", "/clock")][-len(rec_clock) :]
    states = [t for t, _d in bag.read_topic(tmp_path / "rec", "/world/states")]
    assert states == [t for t, _d in bag.read_topic(tmp_path / "run", "/world/states")]
