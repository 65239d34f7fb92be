"""``platoon record`` and ``platoon replay`` with ros2 bag's flags, each checked from outside the tool:
by an independent rclpy subscriber process (``bag_probe.py``) for replay, by rosbags, mcap and
``platoon analyze`` for what record wrote. Every process runs in a leased domain on loopback and
is stopped by pid (the ``procs`` fixture)."""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import pytest
from conftest import PAPER, platoon_cli
from test_record_replay import PLATOON, _stop, _wait_line, procs, ros_env  # noqa: F401 (fixtures)

from platoon_ros import bag, engine
from platoon_ros.scenario import load_scenario

PROBE = str(Path(__file__).with_name("bag_probe.py"))
DT_NS = 100_000_000  # the paper scenarios' dt


def _source(tmp_path, duration: float, clock: bool, name: str = "source") -> Path:
    s = load_scenario(PAPER / "sim1_1_ovm_a0p8.yaml", [f"simulation.duration={duration}"])
    out = tmp_path / name
    bag.write_run(engine.simulate(s), out, clock=clock)
    return out


def _probe(procs, env, *args):  # noqa: F811
    p = procs([sys.executable, PROBE, *args], env)
    assert json.loads(p.stdout.readline()) == {"event": "ready"}, p.stderr.read()
    return p


def _lines(p) -> list[dict]:
    out, err = p.communicate(timeout=120)
    assert p.returncode == 0, err
    return [json.loads(line) for line in out.splitlines()]


def _log_times(path: Path, topic: str) -> list[int]:
    from rosbags.highlevel import AnyReader

    with AnyReader([path]) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        return [t for _c, t, _raw in reader.messages(connections=conns)]


@pytest.mark.slow
def test_record_selection_splitting_and_sim_time(tmp_path, ros_env, procs):  # noqa: F811
    """Positional topics + --regex + --exclude, split by duration, stamped in sim time; -a with
    --exclude, split by size, --wall-time. Read back by rosbags, mcap and platoon analyze."""
    source = _source(tmp_path, 10.0, clock=True)
    a = procs(
        [PLATOON, "record", "--out", str(tmp_path / "a"), "/world/scenario", "--regex", "^/world/st"]
        + ["--exclude", "events", "--max-bag-duration", "3"],
        ros_env,
    )
    b = procs(
        [PLATOON, "record", "--out", str(tmp_path / "b"), "-a", "--exclude", "^/world/(events|scenario)$"]
        + ["--max-bag-size", "20000", "--wall-time"],
        ros_env,
    )
    _wait_line(a, "recording to")
    _wait_line(b, "recording to")
    play = procs([PLATOON, "replay", str(source), "--rate", "5", "--wait-subscribers", "2"], ros_env)
    out, err = play.communicate(timeout=120)
    assert play.returncode == 0, err
    for rec in (a, b):
        code, _out, err = _stop(rec)
        assert code == 0, err

    # a: the chosen topics only, four files of 3 s of sim time, one metadata.yaml listing them
    a_info = {t.name: t.count for t in bag.bag_info(tmp_path / "a").topics}
    assert a_info == {"/world/scenario": 1, "/world/states": 101}
    meta = (tmp_path / "a" / "metadata.yaml").read_text()
    files = sorted(p.name for p in (tmp_path / "a").glob("*.mcap"))
    assert files == ["a_0.mcap", "a_1.mcap", "a_2.mcap", "a_3.mcap"] and all(f in meta for f in files)
    from mcap.reader import make_reader

    per_file = []
    for f in files:
        with open(tmp_path / "a" / f, "rb") as stream:
            summary = make_reader(stream).get_summary()
            per_file.append(summary.statistics.message_count)
            # each file spans less than the 3 s split, in sim time
            assert summary.statistics.message_end_time - summary.statistics.message_start_time < 3 * 10**9
    assert sum(per_file) == 102 and min(per_file) > 0
    # sim time: each state stamped with the /clock sent just before it, its own step's
    assert _log_times(tmp_path / "a", "/world/states") == [k * DT_NS for k in range(101)]
    assert _log_times(tmp_path / "a", "/world/scenario") == [0]  # before any /clock: time 0
    analyzed = platoon_cli("analyze", str(tmp_path / "a"), "--json")
    original = platoon_cli("analyze", str(source), "--json")
    got, want = json.loads(analyzed.stdout)[0], json.loads(original.stdout)[0]
    for key in ("bag", "status", "reason"):
        got.pop(key), want.pop(key)
    assert got == want and got["complete"] is True

    # b: everything but the excluded (no /rosout, /parameter_events), split by size, wall stamps
    b_info = {t.name: t.count for t in bag.bag_info(tmp_path / "b").topics}
    assert b_info == {"/clock": 101, "/world/states": 101}
    b_files = sorted((tmp_path / "b").glob("*.mcap"))
    assert len(b_files) >= 2
    wall = _log_times(tmp_path / "b", "/world/states")
    assert len(wall) == 101 and abs(wall[0] / 1e9 - time.time()) < 600
    from rosbags.highlevel import AnyReader

    with AnyReader([tmp_path / "b"]) as reader:
        steps = [
            reader.deserialize(raw, c.msgtype).step
            for c, _t, raw in reader.messages(connections=[c for c in reader.connections if c.topic == "/world/states"])
        ]
    assert steps == list(range(101))


def test_replay_remap_start_offset_topics_and_clock_rate(tmp_path, ros_env, procs):  # noqa: F811
    source = _source(tmp_path, 10.0, clock=False)
    probe = _probe(procs, ros_env, "/p1/states", "/world/states", "/clock", "--until", "/p1/states=51")
    play = procs(
        [PLATOON, "replay", str(source), "--topics", "/world/states", "--remap", "/world/states:=/p1/states"]
        + ["--start-offset", "5", "--clock", "20", "--rate", "2", "--wait-subscribers", "1"],
        ros_env,
    )
    out, err = play.communicate(timeout=120)
    assert play.returncode == 0, err
    lines = _lines(probe)
    states = [x for x in lines if x.get("topic") == "/p1/states"]
    assert [x["step"] for x in states] == list(range(50, 101))  # from 5 s of bag time on
    assert not [x for x in lines if x.get("topic") == "/world/states"]  # remapped away
    clocks = [x["clock"] for x in lines if x.get("topic") == "/clock"]
    # the bag's time from 5 s, at 20 Hz of wall time and rate 2: 0.1 s of bag time apart
    assert len(clocks) > 10 and clocks == sorted(clocks)
    assert 5 * 10**9 <= clocks[0] and clocks[-1] <= 10 * 10**9
    gaps = sorted(b - a for a, b in zip(clocks, clocks[1:]))
    assert 0.05e9 < gaps[len(gaps) // 2] < 0.2e9


def test_replay_clock_is_a_noop_when_the_bag_has_clock(tmp_path, ros_env, procs):  # noqa: F811
    source = _source(tmp_path, 3.0, clock=True)
    probe = _probe(procs, ros_env, "/clock", "/world/states", "--until", "/world/states=31")
    play = procs(
        [PLATOON, "replay", str(source), "--clock", "100", "--rate", "5", "--wait-subscribers", "1"]
        + ["--topics", "/world/states"],
        ros_env,
    )
    out, err = play.communicate(timeout=120)
    assert play.returncode == 0, err
    assert "note: --clock: the bag has /clock; replaying the recorded one" in out
    lines = _lines(probe)
    clocks = [x["clock"] for x in lines if x.get("topic") == "/clock"]
    assert clocks == [k * DT_NS for k in range(31)]  # exactly the recorded ones, not 100 Hz ticks


def _wait_for(p, needle: str, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = p.stdout.readline()
        if needle in line:
            return
        assert line or p.poll() is None, f"{needle!r} never printed"
    raise AssertionError(f"{needle!r} not printed in {timeout} s")


def test_replay_pauses_by_service_and_by_the_space_key(tmp_path, ros_env, procs):  # noqa: F811
    source = _source(tmp_path, 4.0, clock=False)
    # the services: an outside client pauses after step 10 (twice: the second is a no-op) and
    # resumes 1.5 s later with ~/toggle_paused, then calls ~/resume (a no-op)
    probe = _probe(
        procs,
        ros_env,
        "/world/states",
        "--until",
        "/world/states=41",
        "--pause-after",
        "/world/states=10",
        "--pause-calls",
        "pause,pause",
        "--resume-calls",
        "toggle_paused,resume",
    )
    play = procs([PLATOON, "replay", str(source), "--topics", "/world/states", "--wait-subscribers", "1"], ros_env)
    out, err = play.communicate(timeout=120)
    assert play.returncode == 0, err
    lines = _lines(probe)
    calls = [x for x in lines if x.get("event") == "call"]
    assert [(c["service"], c["success"], c["message"]) for c in calls] == [
        ("pause", True, "paused"),
        ("pause", True, "already paused"),
        ("toggle_paused", True, "playing"),
        ("resume", True, "already playing"),
    ]
    events = {"pause": calls[1], "resume": calls[2]}
    states = [x for x in lines if x.get("topic") == "/world/states"]
    assert [x["step"] for x in states] == list(range(41))  # every message, in order
    held = [x for x in states if events["pause"]["t"] + 0.2 < x["t"] < events["resume"]["t"]]
    assert held == []  # nothing while paused
    assert "paused" in out and "playing" in out

    # the space key, on a terminal: pause while playing, resume with a second space
    import pty

    master, slave = pty.openpty()
    try:
        probe = _probe(procs, ros_env, "/world/states", "--until", "/world/states=41")
        play = procs(
            [PLATOON, "replay", str(source), "--topics", "/world/states", "--wait-subscribers", "1"],
            ros_env,
            stdin=slave,
        )
        _wait_for(play, "press space to pause or resume")
        seen = [json.loads(probe.stdout.readline()) for _ in range(5)]  # playing: steps 0..4 arrived
        assert [x["step"] for x in seen] == list(range(5))
        os.write(master, b" ")
        _wait_for(play, "paused")
        paused_at = time.monotonic()
        time.sleep(1.5)  # a window in which nothing may arrive (not a synchronisation)
        os.write(master, b" ")
        _wait_for(play, "playing")
        resumed_at = time.monotonic()
        assert play.wait(timeout=60) == 0
        states = seen + [x for x in _lines(probe) if x.get("topic") == "/world/states"]
        assert [x["step"] for x in states] == list(range(41))
        assert not [x for x in states if paused_at + 0.2 < x["t"] < resumed_at]
        span = states[-1]["t"] - states[0]["t"]
        assert span > 4.0 + 1.0  # 4 s of bag at rate 1, plus the pause
    finally:
        os.close(master)
        os.close(slave)


@pytest.mark.parametrize(
    "args, needle",
    [
        (["replay", "BAG", "--remap", "/world/states"], "--remap"),
        (["replay", "BAG", "--remap", "/nope:=/x"], "/nope not in the bag"),
        (["replay", "BAG", "--clock", "0"], "--clock"),
        (["replay", "BAG", "--start-offset", "-1"], "--start-offset"),
        (["record", "--out", "NEW", "-a", "/world/states"], "-a records every topic"),
        (["record", "--out", "NEW", "--regex", "("], "--regex"),
        (["record", "--out", "NEW", "--max-bag-size", "0"], "--max-bag-size"),
        (["record", "--out", "NEW", "--max-bag-duration", "nan"], "--max-bag-duration"),
    ],
)
def test_bad_flags_are_one_line_and_exit_2(tmp_path, ros_env, args, needle):  # noqa: F811
    source = _source(tmp_path, 1.0, clock=False)
    subst = {"BAG": str(source), "NEW": str(tmp_path / "new")}
    r = platoon_cli(*[subst.get(a, a) for a in args], env=ros_env, timeout=60)
    assert r.returncode == 2, r.stderr
    assert needle in r.stderr and len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr


def test_a_split_recording_killed_hard_is_read_file_after_file(tmp_path):
    """No metadata.yaml (the recorder never closed) and a last file cut short: the whole files and the
    complete chunks of the last one are read, in order, and the bag says it is not complete."""
    from platoon_ros.bag_split import SplitBagWriter
    from platoon_ros.codec import encode_string

    w = SplitBagWriter(tmp_path / "k", chunk_size=256, max_duration_ns=10 * DT_NS)
    w.add_topic(bag.SCENARIO_TOPIC, bag.STRING)
    for k in range(30):
        w.write(bag.SCENARIO_TOPIC, k * DT_NS, encode_string(f"message {k:03d} " + "x" * 200))
    w.close()
    (tmp_path / "k" / "metadata.yaml").unlink()
    last = tmp_path / "k" / "k_2.mcap"
    data = last.read_bytes()
    last.write_bytes(data[: len(data) // 2])
    info = bag.bag_info(tmp_path / "k")
    assert [f.name for f in info.files] == ["k_0.mcap", "k_1.mcap", "k_2.mcap"] and not info.complete
    stamps = [t for t, _d in bag.read_topic(tmp_path / "k", bag.SCENARIO_TOPIC)]
    assert 20 < len(stamps) < 30 and stamps == [k * DT_NS for k in range(len(stamps))]


def test_a_split_bag_with_a_missing_file_is_refused(tmp_path):
    """metadata.yaml names every file; a name that is not a file of the directory is bad input."""
    from platoon_ros.bag_split import SplitBagWriter
    from platoon_ros.codec import encode_string

    w = SplitBagWriter(tmp_path / "s", max_duration_ns=DT_NS)
    w.add_topic(bag.SCENARIO_TOPIC, bag.STRING)
    for k in range(3):
        w.write(bag.SCENARIO_TOPIC, k * DT_NS, encode_string(str(k)))
    w.close()
    assert [t for t, _d in bag.read_topic(tmp_path / "s", bag.SCENARIO_TOPIC)] == [0, DT_NS, 2 * DT_NS]
    (tmp_path / "s" / "s_1.mcap").unlink()
    r = platoon_cli("bag", "info", str(tmp_path / "s"))
    assert r.returncode == 2 and "s_1.mcap" in r.stderr and "Traceback" not in r.stderr
    meta = tmp_path / "s" / "metadata.yaml"
    meta.write_text(meta.read_text().replace("- s_1.mcap", "- ../s_0.mcap"))
    r = platoon_cli("bag", "info", str(tmp_path / "s"))
    assert r.returncode == 2 and "not a regular file in the directory" in r.stderr
