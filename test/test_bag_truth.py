"""The bag tells the truth: a crash, a kill or a full disk is in the bag's status and reason, in
``bag info``, in ``analyze --json`` and in the launcher's lines; TRUNCATED means exactly
``complete: false``; JSON output is strict.

ROS tests start real processes (``platoon run --backend ros`` or ``launcher.run``) on a leased,
loopback-only domain and stop whatever they started by pid (the ``live`` fixture).
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import CONFIG, platoon_cli
from test_ros_runtime import live  # noqa: F401  (the fixture)

from platoon_ros import bag as bagio
from platoon_ros import cdr, engine, jsonout
from platoon_ros.scenario import load_scenario

RING = CONFIG / "ring_povm.yaml"


def _no_constant(name: str):
    raise AssertionError(f"non-standard JSON token {name}")


def strict_loads(text: str):
    return json.loads(text, parse_constant=_no_constant)


def custom_data(out: Path) -> dict:
    return yaml.safe_load((out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]["custom_data"]


def info_of(path) -> tuple[bool, int, str]:
    """(TRUNCATED?, message count, stdout) of ``platoon bag info``."""
    proc = platoon_cli("bag", "info", str(path), timeout=60)
    assert proc.returncode == 0 and "Traceback" not in proc.stderr, proc.stderr
    count = int(re.search(r"^Messages:\s+(\d+)$", proc.stdout, re.MULTILINE).group(1))
    return "TRUNCATED" in proc.stdout, count, proc.stdout


def analyze_json(path) -> dict:
    proc = platoon_cli("analyze", "--json", str(path), timeout=60)
    assert proc.returncode == 0 and "Traceback" not in proc.stderr, proc.stderr
    (m,) = strict_loads(proc.stdout)
    return m


# --- one definition of complete ---------------------------------------------------------------------


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    """A 30 s in-process run written as the runtime records it (31 chunks of 1 s) and its bytes."""
    out = tmp_path_factory.mktemp("good") / "run"
    bagio.write_run(engine.simulate(load_scenario(RING, ["simulation.duration=30"])), out)
    (mcap,) = out.glob("*.mcap")
    return out, mcap.read_bytes()


def chunk_offsets(data: bytes) -> list[tuple[int, int]]:
    """(offset, length) of every Chunk record, walking the MCAP records by hand (spec layout:
    8 magic bytes, then records of opcode u8, length u64 little-endian, body)."""
    import struct

    out, at = [], 8
    while at + 9 <= len(data):
        op, n = data[at], struct.unpack_from("<Q", data, at + 1)[0]
        if op == 0x06:
            out.append((at, 9 + n))
        if op == 0x02:  # Footer
            break
        at += 9 + n
    return out


def cases(good, root: Path) -> dict[str, Path]:
    _, data = good
    chunks = chunk_offsets(data)
    assert len(chunks) == 31  # steps 0..300, ten per second of simulated time
    made = {}
    for name, cut in [
        ("one_byte", len(data) - 1),
        ("nine_bytes", len(data) - 9),
        ("in_summary", len(data) - 200),
        ("after_chunk_7", chunks[7][0] + chunks[7][1]),
        ("inside_chunk_7", chunks[7][0] + 50),
    ]:
        made[name] = data[:cut]
    b = bytearray(data)  # a byte of chunk 5's records changed: its CRC fails
    b[chunks[5][0] + chunks[5][1] - 20] ^= 0xFF
    made["damaged_chunk"] = bytes(b)
    b = bytearray(data)  # chunk 5's opcode made unknown: a reader skips the record
    b[chunks[5][0]] = 0x7F
    made["skipped_chunk"] = bytes(b)
    made["complete"] = data
    paths = {}
    for name, content in made.items():
        p = root / f"{name}.mcap"
        p.write_bytes(content)
        paths[name] = p
    return paths


def test_truncated_exactly_when_analyze_says_incomplete(good, tmp_path):
    """Bag info's TRUNCATED and analyze's ``complete: false`` agree on every cut and damage,
    including a cut of one byte (the last byte of the closing magic)."""
    truth = engine.simulate(load_scenario(RING, ["simulation.duration=30"]))
    for name, path in cases(good, tmp_path).items():
        truncated, _, text = info_of(path)
        m = analyze_json(path)
        assert truncated == (not m["complete"]), (name, text, m["complete"])
        assert truncated == (name != "complete"), (name, text)
        assert bagio.bag_info(path).complete == bagio.read_run(path).complete == (name == "complete")
        run = bagio.read_run(path)
        n = len(run.step)
        assert list(run.step) == list(range(n))
        assert (run.position == truth.position[:n, 0]).all()  # bits: a true prefix
        if name in ("after_chunk_7", "inside_chunk_7", "damaged_chunk", "skipped_chunk"):
            # the complete chunks before the cut or the damage: chunk k holds steps 10k..10k+9
            assert n == {"after_chunk_7": 80, "inside_chunk_7": 70, "damaged_chunk": 50, "skipped_chunk": 50}[name]
        else:
            assert n == 301
        if truncated:
            assert re.search(r"Status:\s+TRUNCATED \(.+\)", text)


def test_chunks_end_every_second_of_log_time(good):
    """A crash loses at most one second: chunk k holds exactly the messages of [k s, k+1 s)."""
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    _, data = good
    import io

    chunks = [r for r in StreamReader(io.BytesIO(data), emit_chunks=True).records if isinstance(r, Chunk)]
    assert len(chunks) == 31
    for k, c in enumerate(chunks):
        assert (c.message_start_time, c.message_end_time) == (k * 10**9, min(k * 10**9 + 900_000_000, 30 * 10**9))


# --- strict JSON --------------------------------------------------------------------------------------


def test_strict_json_maps_non_finite_numbers_to_null():
    value = {
        "a": math.nan,
        "b": [math.inf, -math.inf, 1.5],
        "c": np.float32("inf"),
        "d": np.array([1.0, np.nan]),
        "e": (np.float64(2.0), None, "NaN"),
    }
    text = jsonout.dumps(value)
    assert strict_loads(text) == {
        "a": None,
        "b": [None, None, 1.5],
        "c": None,
        "d": [1.0, None],
        "e": [2.0, None, "NaN"],
    }


def _overflowing_bag(scenario, out, overrides) -> None:
    """A bag whose states overflow from step 10 on (vehicle 3 at 1e308 m/s). A scenario can no longer
    ask for it (a disturbance that makes a state non-finite is refused), but a bag can hold anything."""
    s = load_scenario(scenario, overrides)
    r = engine.simulate(s)
    r.velocity[10:, :, 2] = 1.0e308
    r.position[11:, 0, 2] = np.cumsum(np.full(r.position.shape[0] - 11, 1.0e308 * 0.1)) + r.position[10, 0, 2]
    bagio.write_run(r, out)


def test_analyze_json_of_an_overflowing_run_is_strict(tmp_path):
    """States that overflow: metrics that are not finite are null, every other one is what the
    in-process analysis computes."""
    from platoon_ros.commands.analyze import analyze_bag

    out = tmp_path / "inf"
    _overflowing_bag(RING, out, ["simulation.duration=5"])
    got = analyze_json(out)
    _, ref = analyze_bag(str(out), 0.0, 0.5)
    loose = json.loads(json.dumps(ref))  # Python's own JSON: NaN/Infinity tokens
    assert "NaN" in json.dumps(ref) or "Infinity" in json.dumps(ref)  # the case does overflow

    def same(a, b, where="") -> None:
        if isinstance(b, float) and not math.isfinite(b):
            assert a is None, where
        elif isinstance(b, dict):
            assert a.keys() == b.keys(), where
            for k in b:
                same(a[k], b[k], f"{where}.{k}")
        elif isinstance(b, list):
            assert len(a) == len(b), where
            for i, (x, y) in enumerate(zip(a, b)):
                same(x, y, f"{where}[{i}]")
        else:
            assert a == b, where

    args = platoon_cli("analyze", "--json", "--transient", "0", "--epsilon", "0.5", str(out))
    same(strict_loads(args.stdout)[0], loose)
    assert got["status"] == "ok" and got["complete"] is True


def test_stability_json_measured_on_an_overflowing_run_is_strict(tmp_path):
    """--measure on a run whose headways overflow: the non-finite amplitudes and errors are null,
    the finite ones are the library's."""
    from platoon_ros.commands.stability import measure_bag
    from platoon_ros.stability_report import analyse

    scenario = CONFIG / "open_tovm_delay.yaml"
    out = tmp_path / "inf"
    _overflowing_bag(scenario, out, [])
    proc = platoon_cli("stability", str(scenario), "--json", "--measure", str(out))
    assert proc.returncode == 0, proc.stderr
    got = strict_loads(proc.stdout)["measured"]
    ref = measure_bag(str(out), analyse(load_scenario(scenario)))
    for key in ("headway_amplitude", "relative_error"):
        assert any(not math.isfinite(v) for v in ref[key])  # the case does overflow
        assert got[key] == [v if math.isfinite(v) else None for v in ref[key]]


# --- crashes on the ROS graph -------------------------------------------------------------------------


def test_a_world_exception_crashes_the_run_and_every_view_says_so(live, monkeypatch):  # noqa: F811
    """No real input makes the world raise, so a test hook raises at its 40th bag flush (step 38)."""
    monkeypatch.setenv("PLATOON_TEST_WORLD_RAISE_AT_FLUSH", "40")
    run = live("crash", str(RING), "--set", "simulation.duration=10", "--vehicles-per-process", "12")
    code, stdout = run.finish()
    assert code == 1, run.stderr()
    reason = "ZeroDivisionError: PLATOON_TEST_WORLD_RAISE_AT_FLUSH=40: injected"
    assert f"run ring_povm: crashed: {reason}" in run.stderr().splitlines()
    assert "Traceback" not in run.stderr()
    assert "(status crashed)" in stdout and "38/101 steps" in stdout
    meta = custom_data(run.out)
    assert (meta["status"], meta["reason"], meta["steps_done"]) == ("crashed", reason, "38")
    truncated, _, text = info_of(run.out)
    assert not truncated and f"Run status:        crashed ({reason})" in text
    m = analyze_json(run.out)
    assert (m["complete"], m["status"], m["reason"], m["states"]) == (True, "crashed", reason, 38)


def _crash_vehicle_at(step: int) -> str:
    """A vehicle process that runs the real vehicle node and raises in its 'step'-th ego state."""
    return (
        "import sys\n"
        "from platoon_ros.ros import vehicle_node as vn\n"
        "real = vn.VehicleController.on_ego\n"
        "def on_ego(self, data):\n"
        "    self.egos = getattr(self, 'egos', 0) + 1\n"
        f"    if self.egos > {step}:\n"
        "        raise RuntimeError('vehicle crashed on purpose')\n"
        "    return real(self, data)\n"
        "vn.VehicleController.on_ego = on_ego\n"
        "sys.argv[0] = 'vehicle_node'\n"
        "vn.main_exit()\n"
    )


@pytest.mark.parametrize("launcher_late_s", [0.0, 1.0], ids=["launcher_on_time", "launcher_late"])
def test_a_vehicle_dying_with_a_traceback_fails_the_run(tmp_path, monkeypatch, capfd, launcher_late_s):
    """The launcher sees the vehicle process exit with status 1 mid-run, writes why and stops
    the world: the bag says failed with that reason, not interrupted. Also when the launcher
    notices late (a loaded machine): the world, which sees the process gone but not its status,
    used to run its remaining steps under the policy first and end 'faults'."""
    from platoon_ros.ros import launcher

    real_start, real_stop = launcher.Run.start, launcher.Run.stop_for_failure

    def late_stop(self, pid, status):
        time.sleep(launcher_late_s)
        real_stop(self, pid, status)

    monkeypatch.setattr(launcher.Run, "stop_for_failure", late_stop)

    def start(self, argv, env):
        if "platoon_ros.ros.vehicle_node" in argv:
            argv = [argv[0], "-c", _crash_vehicle_at(50), *argv[argv.index("platoon_ros.ros.vehicle_node") + 1 :]]
        return real_start(self, argv, env)

    monkeypatch.setattr(launcher.Run, "start", start)
    s = load_scenario(RING, ["simulation.duration=100"])
    code = launcher.run(s, tmp_path / "bag", vehicles_per_process=12, progress=False)
    out, err = capfd.readouterr()
    assert code == 1, err
    assert "RuntimeError: vehicle crashed on purpose" in err  # the vehicle's own traceback
    m = re.search(
        # 12 vehicles in the process: the first 8 ids and the count (errors.show_ids)
        r"^run ring_povm: failed: (the process of vehicle\(s\) \[1, 2, 3, 4, 5, 6, 7, 8, \.\.\.\] \(12 in all\) "
        r"\(pid \d+\) exited with status 1 during the run)$",
        err,
        re.MULTILINE,
    )
    assert m, err
    assert err.count("run ring_povm: failed") == 1
    meta = custom_data(tmp_path / "bag")
    assert (meta["status"], meta["reason"]) == ("failed", m.group(1))
    done = int(meta["steps_done"])
    assert 50 <= done < 1001 and f"{done}/1001 steps" in out
    truncated, _, text = info_of(tmp_path / "bag")
    assert not truncated and "Run status:        failed (the process of vehicle(s)" in text
    a = analyze_json(tmp_path / "bag")
    assert (a["complete"], a["status"], a["reason"], a["states"]) == (True, "failed", m.group(1), done)


def test_a_vehicle_that_cannot_start_fails_the_run_and_no_times_are_printed(tmp_path, monkeypatch, capfd):
    from platoon_ros.ros import launcher

    real_start = launcher.Run.start

    def start(self, argv, env):
        if "platoon_ros.ros.vehicle_node" in argv:
            argv = [*argv, "-p", f"scenario_file:={tmp_path / 'missing.yaml'}"]
        return real_start(self, argv, env)

    monkeypatch.setattr(launcher.Run, "start", start)
    code = launcher.run(
        load_scenario(RING, ["simulation.duration=5"]), tmp_path / "bag", vehicles_per_process=12, progress=False
    )
    out, _ = capfd.readouterr()
    assert code == 1
    assert re.search(r"^  no step run \(0/51 steps; \d+\.\d\d s with start-up\)$", out, re.MULTILINE), out
    assert not re.search(r"-0\.00|steps in", out)
    assert custom_data(tmp_path / "bag")["status"] == "failed"


def test_the_steps_line_never_prints_a_negative_or_meaningless_time():
    from platoon_ros.ros.launcher import _steps_line

    base = {"steps": 50, "states_published": 5, "collisions": 0, "events": 1, "bag": "b", "states_in_bag": 5}
    assert (
        _steps_line({**base, "steps_done": 0, "wall_time_s": None, "steps_per_s": None}, 3.2)
        == "no step run (0/51 steps; 3.20 s with start-up)"
    )
    assert (
        _steps_line({**base, "steps_done": 5, "wall_time_s": -0.0, "steps_per_s": None}, 3.2)
        == "5/51 steps (3.20 s with start-up); 5 states published; 0 collision event(s), 1 event(s)"
    )
    assert _steps_line({**base, "steps_done": 5, "wall_time_s": 0.5, "steps_per_s": 10.0, "states_in_bag": 3}, 3.2) == (
        "5/51 steps in 0.50 s (10 steps/s; 3.20 s with start-up); 5 states published; 0 collision event(s), "
        "1 event(s); 3 states in the bag"
    )


def test_a_vehicle_killed_by_sigsegv_is_a_fault_the_bag_and_the_launcher_name(live):  # noqa: F811
    """Without --supervise a vehicle process that dies by a signal is the world's to answer (its
    timeout policy): the run finishes with faults (exit 3), never 'ok'."""
    run = live("segv", str(RING), "--set", "simulation.duration=200", "--vehicles-per-process", "1")
    run.wait_for(r"\[world\] t =")
    pids = [k for k in run.children() if b"vehicle_node" in Path(f"/proc/{k}/cmdline").read_bytes()]
    os.kill(pids[4], signal.SIGSEGV)
    code, _ = run.finish()
    assert code == 3, run.stderr()
    assert re.search(
        rf"vehicle process\(es\) that died or failed: pid {pids[4]} status -11$", run.stderr(), re.MULTILINE
    )
    assert "run ring_povm: finished with faults: vehicle_dead x1 (exit status 3)" in run.stderr()
    meta = custom_data(run.out)
    assert (meta["status"], meta["reason"]) == ("faults", "finished with faults: vehicle_dead x1")
    assert analyze_json(run.out)["status"] == "faults"


def test_the_world_killed_hard_leaves_a_bag_every_view_calls_truncated(live):  # noqa: F811
    run = live("killed", str(RING), "--set", "simulation.duration=3000", "--vehicles-per-process", "12")
    run.wait_for(r"\[world\] t = .* step ([3-9]\d\d|\d{4,})/")
    (world,) = [k for k in run.children() if b"world_node" in Path(f"/proc/{k}/cmdline").read_bytes()]
    os.kill(world, signal.SIGKILL)
    code, _ = run.finish()
    assert code == 1
    assert re.search(
        r"failed: the world process was killed by signal 9 before its summary; the bag .* has no "
        r"footer \(TRUNCATED: its complete chunks stay readable\)",
        run.stderr(),
    )
    assert not (run.out / "metadata.yaml").exists()
    truncated, _, _ = info_of(run.out)
    m = analyze_json(run.out)
    assert truncated and not m["complete"] and m["status"] == "" and m["states"] >= 300
    assert m["states"] % 10 == 0  # whole seconds: complete chunks only


# --- a full disk --------------------------------------------------------------------------------------


@pytest.fixture
def small_disk(tmp_path):
    mnt = tmp_path / "disk"
    mnt.mkdir()
    proc = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(mnt)], capture_output=True, text=True, check=False
    )
    if proc.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here (needs root): {proc.stderr.strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", str(mnt)], check=True)


def test_a_full_disk_ends_the_run_with_one_line_and_keeps_the_complete_chunks(small_disk):
    """256 KiB hold about 80 steps of N = 12: the world stops with one line, exit 1, and the bag
    keeps every complete chunk (at most the last second of states is lost)."""
    out = small_disk / "bag"
    proc = platoon_cli(
        "run",
        str(RING),
        "--backend",
        "ros",
        "--out",
        str(out),
        "--set",
        "simulation.duration=100",
        "--vehicles-per-process",
        "12",
        "--no-progress",
        env={"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"},
    )
    assert proc.returncode == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if not ln.startswith("[")]  # [launcher]/[world] progress
    assert len(lines) == 1, proc.stderr
    m = re.fullmatch(
        r"run ring_povm: failed: recording stopped after step (\d+): writing '.*bag_0\.mcap' failed: "
        r"No space left on device \(ENOSPC\); the bag holds steps 0\.\.(\d+)",
        lines[0],
    )
    assert m, lines[0]
    stopped, kept = int(m.group(1)), int(m.group(2))
    run = bagio.read_run(out)
    assert len(run.step) == kept + 1 and not run.complete  # what the line says is what is readable
    assert 0 <= stopped - kept <= 10  # at most one second (10 steps of 0.1 s) lost
    assert (kept + 1) % 10 == 0  # whole chunks of one second
    ref = engine.simulate(run.scenario)
    assert (run.position == ref.position[: kept + 1, 0]).all()
    truncated, _, _ = info_of(out)
    assert truncated and analyze_json(out)["complete"] is False


def test_a_full_disk_stops_platoon_record_with_one_line(small_disk, tmp_path):
    """The recorder on a 256 KiB disk, fed by a looping replay: it stops by itself, exit 1, one
    line; what it kept is readable and counted in the order it was published."""
    from test_ros_runtime import VENV_BIN

    from platoon_ros.ros import domain

    source = tmp_path / "source"
    bagio.write_run(engine.simulate(load_scenario(RING, ["simulation.duration=60"])), source)
    lease = domain.acquire()
    env = {**os.environ, **domain.ros_environment(lease.domain_id), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    platoon = str(VENV_BIN / "platoon")
    rec = play = None
    try:
        rec = subprocess.Popen(
            [platoon, "record", "--out", str(small_disk / "rec"), "--topics", bagio.STATES_TOPIC],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        assert "recording to" in rec.stdout.readline()
        play = subprocess.Popen(
            [
                platoon,
                "replay",
                str(source),
                "--rate",
                "50",
                "--loop",
                "--wait-subscribers",
                "1",
                "--topics",
                bagio.STATES_TOPIC,
            ],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        out, err = rec.communicate(timeout=180)
    finally:
        for p in (play, rec):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait(timeout=10)
        lease.close()
    assert rec.returncode == 1, err
    assert re.fullmatch(
        r"platoon record: failed: writing '.*rec_0\.mcap' failed: No space left on device "
        r"\(ENOSPC\)\n",
        err,
    ), err
    m = re.search(r"bag closed: .* \(at least (\d+) messages on 1 topics\)", out)
    assert m, out
    steps = [cdr.decode_platoon_state(data)[1] for _t, _type, _ts, data in bagio.iter_raw(small_disk / "rec")]
    assert not bagio.iter_raw.last_complete
    # the count it printed is readable; the OS may have taken one more chunk whole before the failed write
    assert len(steps) >= int(m.group(1)) > 0
    assert steps == [j % 601 for j in range(steps[0], steps[0] + len(steps))]  # in order, none lost inside
