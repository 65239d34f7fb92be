"""Corrupt, truncated and foreign bags: ``bag info``, ``analyze`` and ``replay`` give one clear
line and exit 2, or read what is readable and say TRUNCATED; never a traceback or a hang."""

from __future__ import annotations

import contextlib
import os
import re
import sqlite3

import pytest
import yaml
from conftest import CONFIG, platoon_cli

from platoon_ros import bag as bagio
from platoon_ros import cdr, engine
from platoon_ros.scenario import load_scenario


@contextlib.contextmanager
def ros_env():
    """Loopback and a ROS domain leased for as long as the block uses it."""
    from platoon_ros.ros import domain

    with domain.acquire() as lease:
        yield {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": str(lease.domain_id)}


class _Good(tuple):
    def __repr__(self) -> str:  # keep hypothesis' failure reports short
        return "<the good bag and its MCAP bytes>"


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    """A real 20 s run (201 states, several 4 KiB chunks) and its MCAP bytes."""
    out = tmp_path_factory.mktemp("good") / "run"
    s = load_scenario(CONFIG / "ring_povm.yaml", ["simulation.duration=20"])
    w = bagio.BagWriter(out, chunk_size=4096)
    w.add_topic(bagio.SCENARIO_TOPIC, bagio.STRING, bagio.TRANSIENT_LOCAL)
    w.add_topic(bagio.STATES_TOPIC, bagio.PLATOON_STATE)
    w.write(bagio.SCENARIO_TOPIC, 0, cdr.string(yaml.safe_dump(s.to_dict(), sort_keys=False)))
    r = engine.simulate(s)
    for j in range(r.position.shape[0]):
        t = j * 100_000_000
        w.write(
            bagio.STATES_TOPIC, t, cdr.platoon_state(t, j, r.position[j, 0], r.velocity[j, 0], r.acceleration[j, 0])
        )
    w.close()
    (mcap,) = out.glob("*.mcap")
    return _Good((out, mcap.read_bytes()))


def make_case(kind: str, root, good) -> str:
    """Build one bad bag under ``root``; returns the path to give the commands."""
    out, data = good
    d = root / kind
    d.mkdir()
    if kind == "random_file":
        (d / "x.mcap").write_bytes(os.urandom(5000))
        return str(d / "x.mcap")
    if kind == "random_dir":  # a directory holding a random .mcap
        (d / "x.mcap").write_bytes(os.urandom(5000))
        return str(d)
    if kind == "text_file":
        (d / "notes.txt").write_text("hello\n")
        return str(d / "notes.txt")
    if kind == "empty_file":
        (d / "e.mcap").write_bytes(b"")
        return str(d / "e.mcap")
    if kind == "empty_dir":
        return str(d)
    if kind == "missing":
        return str(d / "nope")
    if kind == "magic_only":
        (d / "m.mcap").write_bytes(data[:8])
        return str(d / "m.mcap")
    if kind == "garbage_metadata":
        (d / "metadata.yaml").write_text("{{{: not yaml")
        return str(d)
    if kind == "foreign_metadata":
        (d / "metadata.yaml").write_text("just: a mapping\n")
        return str(d)
    if kind == "metadata_missing_file":
        meta = yaml.safe_load((out / "metadata.yaml").read_text())
        meta["rosbag2_bagfile_information"]["relative_file_paths"] = ["gone_0.mcap"]
        (d / "metadata.yaml").write_text(yaml.safe_dump(meta))
        return str(d)
    if kind == "sqlite3_rosbag2":
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.typesys import Stores, get_typestore

        ts = get_typestore(Stores.ROS2_HUMBLE)
        path = d / "sq"
        with Writer(path, version=8, storage_plugin=StoragePlugin.SQLITE3) as w:
            conn = w.add_connection("/chatter", "std_msgs/msg/String", typestore=ts)
            msg = ts.types["std_msgs/msg/String"](data="hi")
            w.write(conn, 1, ts.serialize_cdr(msg, "std_msgs/msg/String"))
        assert any(p.suffix == ".db3" for p in path.iterdir())
        return str(path)
    if kind == "sqlite3_file":
        con = sqlite3.connect(d / "b.db3")
        con.execute("create table messages (id integer)")
        con.commit()
        con.close()
        return str(d / "b.db3")
    if kind == "mcap_without_our_topics":
        from mcap.writer import Writer

        with open(d / "other.mcap", "wb") as f:
            w = Writer(f)
            w.start(profile="ros2", library="someone else")
            sid = w.register_schema("std_msgs/msg/String", "ros2msg", b"string data")
            cid = w.register_channel("/chatter", "cdr", sid)
            for i in range(10):
                w.add_message(cid, log_time=i, publish_time=i, data=cdr.string(f"hello {i}"))
            w.finish()
        return str(d / "other.mcap")
    if kind == "json_mcap":  # an MCAP from another tool: JSON messages, no schema
        from mcap.writer import Writer

        with open(d / "j.mcap", "wb") as f:
            w = Writer(f)
            w.start(profile="", library="json")
            cid = w.register_channel("/world/states", "json", 0)
            w.add_message(cid, log_time=1, publish_time=1, data=b'{"x": 1}')
            w.finish()
        return str(d / "j.mcap")
    if kind == "states_not_cdr":  # our topic names and types, but garbage payloads
        w = bagio.BagWriter(d / "g")
        w.add_topic(bagio.SCENARIO_TOPIC, bagio.STRING, bagio.TRANSIENT_LOCAL)
        w.add_topic(bagio.STATES_TOPIC, bagio.PLATOON_STATE)
        w.write(bagio.SCENARIO_TOPIC, 0, cdr.string(yaml.safe_dump(load_scenario(CONFIG / "ring_povm.yaml").to_dict())))
        for j in range(5):
            w.write(bagio.STATES_TOPIC, j, os.urandom(40))
        w.close()
        return str(d / "g")
    if kind == "scenario_not_yaml":
        w = bagio.BagWriter(d / "g")
        w.add_topic(bagio.SCENARIO_TOPIC, bagio.STRING, bagio.TRANSIENT_LOCAL)
        w.add_topic(bagio.STATES_TOPIC, bagio.PLATOON_STATE)
        w.write(bagio.SCENARIO_TOPIC, 0, cdr.string("{{{ not: yaml"))
        w.write(bagio.STATES_TOPIC, 0, cdr.platoon_state(0, 0, [1.0, 2.0], [0.0, 0.0], [0.0, 0.0]))
        w.close()
        return str(d / "g")
    if kind.startswith("flipped_"):  # bytes overwritten inside the chunks
        at = {"flipped_early": 0.2, "flipped_middle": 0.5}[kind]
        b = bytearray(data)
        i = int(len(b) * at)
        b[i : i + 64] = os.urandom(64)
        (d / "f.mcap").write_bytes(bytes(b))
        return str(d / "f.mcap")
    if kind.startswith("truncated_"):  # copies cut short: the writer killed hard, a partial download
        frac = {
            "truncated_header": 0.002,
            "truncated_first_chunk": 0.05,
            "truncated_middle": 0.5,
            "truncated_before_summary": 0.93,
        }[kind]
        (d / "t.mcap").write_bytes(data[: max(9, int(len(data) * frac))])
        return str(d / "t.mcap")
    raise AssertionError(kind)


# The result each command must give: 'error' (exit 2, one line) or 'truncated' (exit 0 with TRUNCATED)
BAD = [
    "random_file",
    "random_dir",
    "text_file",
    "empty_file",
    "empty_dir",
    "missing",
    "magic_only",
    "garbage_metadata",
    "foreign_metadata",
    "metadata_missing_file",
    "sqlite3_rosbag2",
    "sqlite3_file",
    "truncated_header",
]
# valid MCAP, but not a platoon_ros run: info lists it, analyze refuses it
NOT_OURS = ["mcap_without_our_topics", "json_mcap", "states_not_cdr", "scenario_not_yaml"]
PARTIAL = ["truncated_first_chunk", "truncated_middle", "truncated_before_summary"]
FLIPPED = ["flipped_early", "flipped_middle"]


def assert_one_line_error(proc, command: str) -> str:
    assert "Traceback" not in proc.stderr, proc.stderr
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith(f"platoon {command}: error: "), lines[0]
    return lines[0]


@pytest.mark.parametrize("kind", BAD)
def test_bag_info_refuses_what_is_not_a_bag(kind, tmp_path, good):
    path = make_case(kind, tmp_path, good)
    line = assert_one_line_error(platoon_cli("bag", "info", path, timeout=60), "bag")
    assert os.path.basename(path.rstrip("/")) in line  # names the file it could not read


@pytest.mark.parametrize("kind", BAD + NOT_OURS)
def test_analyze_refuses_what_is_not_a_run(kind, tmp_path, good):
    path = make_case(kind, tmp_path, good)
    assert_one_line_error(platoon_cli("analyze", path, timeout=60), "analyze")


@pytest.mark.parametrize("kind", BAD)
def test_replay_refuses_what_is_not_a_bag(kind, tmp_path, good):
    path = make_case(kind, tmp_path, good)
    with ros_env() as env:
        assert_one_line_error(platoon_cli("replay", path, "--rate", "1000", timeout=60, env=env), "replay")


@pytest.mark.parametrize("kind", PARTIAL)
def test_truncated_bags_read_partially_and_say_so(kind, tmp_path, good):
    path = make_case(kind, tmp_path, good)
    info = platoon_cli("bag", "info", path, timeout=60)
    assert info.returncode == 0 and "Traceback" not in info.stderr, info.stderr
    assert "TRUNCATED" in info.stdout
    count = int(next(ln for ln in info.stdout.splitlines() if ln.startswith("Messages:")).split()[1])
    assert 0 < count < 202
    # the library reads the same prefix and flags it incomplete
    if kind != "truncated_first_chunk":
        run = bagio.read_run(path)
        assert not run.complete and 0 < len(run.step) < 201
        assert list(run.step) == list(range(len(run.step)))  # a prefix, in order, nothing invented
    analyze = platoon_cli("analyze", path, timeout=60)
    assert_partial_or_error(analyze, "analyze")


def assert_partial_or_error(proc, command: str) -> None:
    assert "Traceback" not in proc.stderr, proc.stderr
    if proc.returncode == 0:
        assert re.search(r"TRUNCATED|cut short", proc.stdout + proc.stderr), (command, proc.stdout, proc.stderr)
    else:
        assert_one_line_error(proc, command)


@pytest.mark.parametrize("kind", PARTIAL)
def test_replay_of_a_truncated_bag_says_so(kind, tmp_path, good):
    path = make_case(kind, tmp_path, good)
    with ros_env() as env:
        assert_partial_or_error(platoon_cli("replay", path, "--rate", "1000", timeout=60, env=env), "replay")


@pytest.mark.parametrize("kind", FLIPPED)
def test_corrupted_bytes_give_an_error_or_a_stated_partial_read(kind, tmp_path, good):
    """Damaged chunk bytes fail the chunk's CRC: the read stops there and says so, never
    returning the garbage as data; ``bag info`` reads every chunk too and says TRUNCATED."""
    path = make_case(kind, tmp_path, good)
    run = bagio.read_run(path)
    assert not run.complete and len(run.step) < 201
    assert list(run.step) == list(range(len(run.step)))
    assert_partial_or_error(platoon_cli("analyze", path, timeout=60), "analyze")
    info = platoon_cli("bag", "info", path, timeout=60)
    assert info.returncode == 0 and "Traceback" not in info.stderr
    assert "TRUNCATED" in info.stdout


@pytest.mark.parametrize(
    "kind,topic,count", [("mcap_without_our_topics", "/chatter", 10), ("json_mcap", "/world/states", 1)]
)
def test_bag_info_of_a_foreign_mcap_lists_its_topics(kind, topic, count, tmp_path, good):
    """A foreign but valid MCAP is still a bag: info describes it (analyze refuses it, above)."""
    path = make_case(kind, tmp_path, good)
    proc = platoon_cli("bag", "info", path, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert f"Topic: {topic} " in proc.stdout and f"Count: {count} " in proc.stdout


def test_the_good_bag_is_fine(good):
    out, _ = good
    proc = platoon_cli("bag", "info", str(out), timeout=60)
    assert proc.returncode == 0 and "TRUNCATED" not in proc.stdout
    assert "Count: 201" in proc.stdout


# --- any cut, any damaged byte: an error or a true prefix, never garbage ---------------------

from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

PROPERTY = settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow]
)


def _read_or_error(path, truth):
    """read_run and bag_info on ``path``: a BagError (one line), or data that is a prefix of ``truth``."""
    try:
        run = bagio.read_run(path)
    except bagio.BagError as err:
        assert "\n" not in str(err)
        run = None
    if run is not None:
        m = len(run.step)
        assert list(run.step) == list(range(m))  # a true prefix: no hole, nothing invented
        assert not run.complete or m == len(truth.step)  # "complete" only when nothing is missing
        assert (run.position == truth.position[:m]).all() and (run.velocity == truth.velocity[:m]).all()
    try:
        info = bagio.bag_info(path)
    except bagio.BagError as err:
        assert "\n" not in str(err)
        info = None
    return run, info


@pytest.fixture(scope="module")
def good_truth(good):
    return bagio.read_run(good[0])


@PROPERTY
@given(st.floats(0.0, 1.0))
def test_any_cut_reads_a_true_prefix_or_fails_cleanly(good, good_truth, tmp_path_factory, fraction):
    data = good[1]
    cut = int(len(data) * fraction)
    path = tmp_path_factory.mktemp("cut") / "t.mcap"
    path.write_bytes(data[:cut])
    run, info = _read_or_error(path, good_truth)
    if cut < len(data):  # any cut, even of the last byte, is incomplete for both
        assert run is None or not run.complete
        assert info is None or not info.complete
    else:
        assert run.complete and len(run.step) == 201


@PROPERTY
@given(st.floats(0.0, 1.0), st.binary(min_size=1, max_size=16))
def test_any_damaged_bytes_read_a_true_prefix_or_fail_cleanly(good, good_truth, tmp_path_factory, where, junk):
    b = bytearray(good[1])
    i = min(int(len(b) * where), len(b) - len(junk))
    b[i : i + len(junk)] = junk
    path = tmp_path_factory.mktemp("flip") / "f.mcap"
    path.write_bytes(bytes(b))
    run, info = _read_or_error(path, good_truth)
    if run is not None and info is not None:  # one definition of complete
        assert run.complete == info.complete
