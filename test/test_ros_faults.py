"""Faults on the distributed ROS 2 runtime (README "Faults and failure behaviour").

Every test runs real processes (``platoon run --backend ros``) on a domain the launcher
allocates, on loopback only, and stops whatever it started by pid, on failure too (the
``live`` fixture of test_ros_runtime.py).
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import CONFIG, platoon_cli
from test_ros_runtime import alive, live  # noqa: F401  (the fixture)

from platoon_ros import bag, engine
from platoon_ros.model import controllers
from platoon_ros.model.faults import FAULT, REACTION, FaultPlan
from platoon_ros.model.vehicle import senders_of
from platoon_ros.ros import wire
from platoon_ros.ros.runtime import die_with_parent
from platoon_ros.scenario import load_scenario

RING = CONFIG / "ring_povm.yaml"


def faults_arg(faults: list[dict]) -> str:
    return "faults=" + yaml.safe_dump(faults, default_flow_style=True, width=10_000).strip()


def assert_equals_engine(rec, scenario: dict) -> None:
    r = engine.simulate(scenario)
    for got, want in ((rec.position, r.position), (rec.velocity, r.velocity), (rec.acceleration, r.acceleration)):
        assert got.shape == want[:, 0].shape
        assert got.tobytes() == want[:, 0].tobytes()  # bit for bit


def states_complete(out: Path, rec) -> None:
    meta = yaml.safe_load((out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert rec.complete and list(rec.step) == list(range(len(rec.step)))
    assert len(rec.step) == int(meta["custom_data"]["states_published"])


def commands(out: Path, vehicle: int) -> dict[int, tuple[float, str]]:
    """step -> (acceleration, mode) of every command of the vehicle recorded in the bag."""
    out_ = {}
    for _t, data in bag.read_topic(out, f"/vehicle_{vehicle}/cmd"):
        _stamp, vid, step, a, mode = wire.decode_command(data)
        assert vid == vehicle
        out_[step] = (a, mode)
    return out_


CHANNEL_FAULTS = [
    {"kind": "outage", "time": 1.0, "duration": 2.0},  # the leader, by default
    {"kind": "drop", "time": 3.5, "duration": 0.5, "vehicle": 12, "probability": 0.6},
    {"kind": "corrupt", "time": 4.2, "vehicle": 12, "value": "nan"},
    {"kind": "corrupt", "time": 4.6, "vehicle": 12, "value": "jump"},
    {"kind": "duplicate", "time": 5.0, "duration": 0.3, "vehicle": 12},
    {"kind": "reorder", "time": 5.0, "duration": 0.4, "vehicle": 11},
    {"kind": "clock_skew", "time": 5.4, "vehicle": 12, "offset": 3.0, "duration": 0.2},
]


@pytest.mark.parametrize("per_process", [1, 4], ids=["one process per vehicle", "4 vehicles per process"])
def test_channel_faults_equal_the_engine_and_are_recorded_with_every_reaction(live, per_process):  # noqa: F811
    """Also with several vehicles per process, whose degraded followers subscribe to their
    predecessors inside one shared wait loop (which then rebuilds its wait set)."""
    overrides = ["simulation.duration=6", faults_arg(CHANNEL_FAULTS)]
    s = load_scenario(RING, overrides)
    fp = FaultPlan.from_scenario(s)
    run = live(
        "channel", str(RING), *[a for o in overrides for a in ("--set", o)], "--vehicles-per-process", str(per_process)
    )
    code, stdout = run.finish(timeout=120)
    assert code == 3, run.stderr()  # finished, with faults
    assert "faults: outage x1, drop x1, corrupt x2, duplicate x1, reorder x1, clock_skew x1" in stdout
    rec = bag.read_run(run.out)
    assert_equals_engine(rec, s)
    states_complete(run.out, rec)

    # every injected fault, at its step, as the plan's timeline has it
    faults = [(e["step"], e["kind"], e["vehicle_id"]) for e in rec.events if e["category"] == FAULT]
    assert faults == [(j, kind, vid) for j, cat, kind, vid, _v, _d in fp.timeline() if cat == FAULT]

    # degradation: every follower falls back to OVM exactly while the leader is stale, says so in
    # its commands' mode, subscribes to its predecessor then (not before), and comes back
    first, back = np.flatnonzero(np.diff(np.r_[False, fp.degraded]))
    reactions = Counter((e["step"], e["kind"], e["vehicle_id"]) for e in rec.events if e["category"] == REACTION)
    for i in range(1, 12):
        assert reactions[(first, "degraded", i)] == 1 and reactions[(back, "recovered", i)] == 1
        cmds = commands(run.out, i)
        assert sorted(cmds) == list(range(fp.steps + 1))
        assert [cmds[j][1] for j in range(fp.steps + 1)] == ["ovm" if d else "povm" for d in fp.degraded]
    assert {m for _a, m in commands(run.out, 12).values()} == {"povm"}
    subscribed = sorted((e["step"], e["vehicle_id"], e["value"]) for e in rec.events if e["kind"] == "subscribed")
    assert subscribed == [(first, i, float(i + 1)) for i in range(1, 11)]  # vehicle 11's predecessor is the leader

    # rejections: each receiver of the sender reports each copy the plan says receivers reject
    got = Counter()
    for e in rec.events:
        if e["kind"] == "rejected":
            got[(e["vehicle_id"], e["step"], int(e["value"]), e["detail"].rsplit(": ", 1)[1])] += 1
    want = Counter()
    for r in fp.rejections:
        listeners = [i for i in range(1, 12) if r.sender in senders_of(controllers.get("povm"), "ring", i, 12)]
        listeners += [r.sender - 1] if r.sender - 1 not in listeners and r.slot >= first else []
        for i in listeners:
            want[(i, r.slot, r.sender, r.reason)] += 1
    assert got == want
    assert {reason for *_x, reason in got} == {"not_finite", "jump", "out_of_order", "future"}
    assert "vehicle 3 rejected vehicle 12's message" in run.stderr()  # the rclpy logger too


def test_kill_vehicle_kills_its_process_and_the_policy_equals_the_engine(live):  # noqa: F811
    overrides = [
        "simulation.duration=4",
        "safety.timeout_policy=brake",
        faults_arg([{"kind": "kill_vehicle", "time": 1.5, "vehicle": 5}]),
    ]
    run = live("kill", str(RING), *[a for o in overrides for a in ("--set", o)])
    code, stdout = run.finish(timeout=120)
    assert code == 3, run.stderr()
    assert "faults: kill_vehicle x1; reactions: timeout_policy x1; dead vehicle(s) [5]" in stdout
    assert "finished with faults: kill_vehicle x1 (exit status 3)" in run.stderr()
    rec = bag.read_run(run.out)
    assert_equals_engine(rec, load_scenario(RING, overrides))
    states_complete(run.out, rec)
    (policy,) = [e for e in rec.events if e["kind"] == "timeout_policy"]
    assert policy["step"] == 15 and policy["vehicle_id"] == 5
    pid = int(re.search(r"process (\d+) killed", policy["detail"]).group(1))
    assert f"pid {pid} status -9" in run.stderr()  # that process died by SIGKILL
    assert not alive(pid)
    assert max(commands(run.out, 5)) == 14  # it never answered the kill step


def test_kill_vehicle_in_realtime_mode_kills_its_process_and_brakes_it(live):  # noqa: F811
    """Realtime (wall-clock) steps: the killed vehicle falls under the brake policy from the kill
    step on, as in lockstep; the others are applied or held, as realtime mode does."""
    overrides = [
        "simulation.duration=3",
        "safety.timeout_policy=brake",
        faults_arg([{"kind": "kill_vehicle", "time": 1.5, "vehicle": 5}]),
    ]
    run = live("kill_rt", str(RING), *[a for o in overrides for a in ("--set", o)], "--time-mode", "realtime")
    code, stdout = run.finish(timeout=120)
    assert code == 3, run.stderr()
    assert "faults: kill_vehicle x1" in stdout and "dead vehicle(s) [5]" in stdout
    rec = bag.read_run(run.out)
    states_complete(run.out, rec)
    assert len(rec.step) == 31
    (kill,) = [e for e in rec.events if e["kind"] == "kill_vehicle"]
    (policy,) = [e for e in rec.events if e["kind"] == "timeout_policy"]
    assert kill["step"] == policy["step"] == 15 and policy["vehicle_id"] == 5
    s = load_scenario(RING, overrides)
    from platoon_ros.model.faults import timeout_acceleration

    brake, dt = s.safety.brake_deceleration, s.simulation.dt
    for j in range(15, 31):  # the world's brake, from the state it integrated
        assert rec.acceleration[j, 4] == timeout_acceleration("brake", None, rec.velocity[j, 4], brake, dt)
    assert max(commands(run.out, 5)) < 15  # nothing from vehicle 5 from the kill step on


def test_kill_vehicle_refuses_a_process_that_hosts_other_vehicles(tmp_path):
    r = platoon_cli(
        "run",
        str(RING),
        "--out",
        str(tmp_path / "x"),
        "--vehicles-per-process",
        "4",
        "--set",
        faults_arg([{"kind": "kill_vehicle", "time": 1.0, "vehicle": 6}]),
    )
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "platoon run: error: faults: kill_vehicle of vehicle 6 would kill vehicles [5, 6, 7, 8] (one process): "
        "use --vehicles-per-process 1"
    ]
    assert not (tmp_path / "x").exists()


def vehicle_pids(run) -> list[int]:
    """Once the run is stepping (its first progress line, after about a second)."""
    run.wait_for(r"\[world\] t =")
    return [k for k in run.children() if b"vehicle_node" in Path(f"/proc/{k}/cmdline").read_bytes()]


def signal_a_vehicle_mid_run(run, index: int, sig: int, timeout: float = 120):
    """Send ``sig`` to the run's index-th vehicle process once it steps; the run must finish with
    faults (exit 3) and complete states. Returns (that pid, the launcher's stdout, the bag)."""
    pid = vehicle_pids(run)[index]
    os.kill(pid, sig)
    code, stdout = run.finish(timeout=timeout)
    assert code == 3, run.stderr()
    rec = bag.read_run(run.out)
    states_complete(run.out, rec)
    return pid, stdout, rec


def test_a_vehicle_killed_from_outside_falls_under_brake_and_the_run_equals_the_engine(live):  # noqa: F811
    # 2000 steps: the kill, sent after the first progress line (~1 s in), must land mid-run even at 400+ steps/s
    overrides = ["simulation.duration=200", "safety.timeout_policy=brake"]
    run = live("outside", str(RING), *[a for o in overrides for a in ("--set", o)])
    _pid, stdout, rec = signal_a_vehicle_mid_run(run, 4, signal.SIGKILL)
    assert "faults: vehicle_dead x1" in stdout
    (dead,) = [e for e in rec.events if e["kind"] == "vehicle_dead"]
    vid, j = dead["vehicle_id"], dead["step"]
    assert 0 <= j < 2000
    # the world applied brake from the step it found the process dead: the engine's kill at that step
    assert_equals_engine(
        rec, load_scenario(RING, [*overrides, faults_arg([{"kind": "kill_vehicle", "time": j * 0.1, "vehicle": vid}])])
    )


def test_a_stalled_vehicle_misses_the_step_timeout_and_is_held(live):  # noqa: F811
    """SIGSTOP: the process is alive but silent, so only the step timeout can notice it."""
    run = live("stalled", str(RING), "--set", "simulation.duration=200", "--step-timeout", "1")
    _pid, stdout, rec = signal_a_vehicle_mid_run(run, 2, signal.SIGSTOP)
    assert "faults: step_timeout x1; reactions: timeout_policy x1" in stdout
    (timeout,) = [e for e in rec.events if e["kind"] == "step_timeout"]
    vid, j = timeout["vehicle_id"], timeout["step"]
    a = rec.acceleration[:, vid - 1]
    assert np.all(a[j:] == a[j - 1])  # hold: the last applied acceleration, to the end
    assert_equals_engine(
        rec,
        load_scenario(
            RING, ["simulation.duration=200", faults_arg([{"kind": "kill_vehicle", "time": j * 0.1, "vehicle": vid}])]
        ),
    )


def test_supervise_kills_and_restarts_a_stalled_vehicle_which_rejoins(live):  # noqa: F811
    """SIGSTOP under --supervise: the step timeout finds it silent, the world kills the process (by
    its pid), the launcher restarts it, and it rejoins the run."""
    run = live(
        "stalled_supervised", str(RING), "--set", "simulation.duration=200", "--step-timeout", "1", "--supervise"
    )
    pid, stdout, rec = signal_a_vehicle_mid_run(run, 2, signal.SIGSTOP, timeout=180)
    assert re.search(rf"restarted: vehicle\(s\) \[\d+\], pid {pid} \(signal 9\) -> pid \d+", stdout), stdout
    assert not alive(pid)
    assert len(rec.step) == 2001
    kinds = [(e["kind"], e["vehicle_id"]) for e in rec.events if e["category"] in (FAULT, REACTION)]
    vid = kinds[0][1]
    assert kinds == [
        ("step_timeout", vid),
        ("timeout_policy", vid),
        ("stalled_killed", vid),
        ("restarted", vid),
        ("rejoined", vid),
    ]
    (timeout,) = [e for e in rec.events if e["kind"] == "step_timeout"]
    (back,) = [e for e in rec.events if e["kind"] == "rejoined"]
    assert back["step"] == timeout["step"] + 1  # it misses only the step at which it was found silent
    cmds = commands(run.out, vid)
    j, a = timeout["step"], rec.acceleration[:, vid - 1]
    # the step it was silent for is held, whatever comes for it later (the restarted node may still
    # answer that step's latched ego state: the bag records such a late command, the world ignores it)
    assert a[j] == a[j - 1]
    assert back["step"] in cmds and max(cmds) == 2000
    assert all(a[k] == cmds[k][0] for k in range(back["step"], 2001))  # its commands are applied again


def test_supervise_restarts_a_killed_vehicle_which_rejoins(live):  # noqa: F811
    run = live("supervised", str(RING), "--set", "simulation.duration=200", "--supervise")  # kill lands mid-run
    pid, stdout, rec = signal_a_vehicle_mid_run(run, 4, signal.SIGKILL, timeout=180)
    assert re.search(rf"restarted: vehicle\(s\) \[\d+\], pid {pid} \(signal 9\) -> pid \d+", stdout)
    assert len(rec.step) == 2001
    kinds = [(e["kind"], e["vehicle_id"]) for e in rec.events if e["category"] in (FAULT, REACTION)]
    vid = kinds[0][1]
    assert kinds == [("vehicle_dead", vid), ("timeout_policy", vid), ("restarted", vid), ("rejoined", vid)]
    dead = next(e["step"] for e in rec.events if e["kind"] == "vehicle_dead")
    back = next(e["step"] for e in rec.events if e["kind"] == "rejoined")
    a = rec.acceleration[:, vid - 1]
    assert back == dead + 1  # supervised lockstep waits for the restart: it misses only the step it died at
    assert a[dead] == a[dead - 1]  # held while it was gone
    cmds = commands(run.out, vid)
    assert all(a[j] == cmds[j][0] for j in range(back, 2001))  # its commands are applied again
    assert "dead vehicle(s)" not in stdout


ROGUE = """
import sys, time
import rclpy
from rclpy.duration import Duration
from platoon_msgs.msg import AccelerationCommand
from platoon_ros.ros import qos
rclpy.init()
node = rclpy.create_node("rogue")
pub = node.create_publisher(AccelerationCommand, "/vehicle_3/cmd", qos.STEP)
def rogue(step):
    return AccelerationCommand(vehicle_id=3, step=step, acceleration=50.0, mode="rogue")
# the world's reader holds a first rogue command before this process becomes the observer that
# step 0 waits for: the world takes (and reports) it however slowly discovery goes
deadline = time.monotonic() + 60
while pub.get_subscription_count() < 1:
    if time.monotonic() > deadline:
        sys.exit("the world never matched the rogue's publisher")
    time.sleep(0.01)
pub.publish(rogue(0))
if not pub.wait_for_all_acked(Duration(seconds=60)):
    sys.exit("the world never acknowledged the rogue command")
from platoon_msgs.msg import PlatoonState
from std_msgs.msg import String
node.create_subscription(PlatoonState, "/world/states", lambda m: None, qos.OBSERVER, raw=True)
node.create_subscription(String, "/world/scenario", lambda m: None, qos.LATCHED, raw=True)
mine = [e for e in node.get_publishers_info_by_topic("/vehicle_3/cmd") if e.node_name == "rogue"]
print("ready", bytes(mine[0].endpoint_gid).hex(), flush=True)
while True:
    for step in range(60):
        pub.publish(rogue(step))
        time.sleep(0.002)
"""


def test_a_rogue_command_publisher_is_ignored_and_reported(live, tmp_path):  # noqa: F811
    # the launcher leases the domain and holds it; step 0 waits until the rogue, whose first
    # command the world has acknowledged, is matched as an observer
    run = live("rogue", str(RING), "--set", "simulation.duration=5", "--wait-observers", "1")
    env = {
        **os.environ,
        "ROS_DOMAIN_ID": str(run.domain_id),
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "FASTDDS_BUILTIN_TRANSPORTS": "SHM",
    }
    # SIGKILL with this process: a rogue orphaned by a killed test would go on publishing on a domain
    # that the next run may lock (seen: one orphan's commands in another test's run, 19 min later)
    rogue = subprocess.Popen(
        [sys.executable, "-c", ROGUE],
        env=env,
        stdout=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: die_with_parent(signal.SIGKILL),
    )
    try:
        ready, gid = rogue.stdout.readline().split()
        assert ready == "ready"
        code, stdout = run.finish(timeout=120)
    finally:
        rogue.kill()
        rogue.wait(timeout=10)
    assert code == 3, run.stderr()
    rec = bag.read_run(run.out)
    states_complete(run.out, rec)
    assert_equals_engine(rec, load_scenario(RING, ["simulation.duration=5"]))
    (foreign,) = [e for e in rec.events if e["kind"] == "foreign_command"]
    # named by its gid (and by its node name when the world's graph cache already knows it)
    assert foreign["vehicle_id"] == 3 and f"gid {gid})" in foreign["detail"]
    assert "faults: foreign_command x1" in stdout and "command(s) ignored" in stdout
    assert {m for _a, m in commands(run.out, 3).values()} == {"povm"}  # the bag holds only vehicle 3's own


@pytest.mark.slow
@pytest.mark.parametrize("case", ["outage_tovm_delay", "everything", "kill_brake", "open_road_outage"])
def test_engine_fault_cases_on_ros_equal_the_engine(live, case):  # noqa: F811
    """The fault cases the engine is checked on against its per-vehicle twin (test_faults.py), on ROS."""
    from conftest import PAPER
    from test_faults import ENGINE_CASES

    faults, overrides = ENGINE_CASES[case]
    base = PAPER / "open_povm_a1p2_p10.yaml" if case.startswith("open") else RING
    sets = [faults_arg(faults), *overrides]
    run = live(case, str(base), *[a for o in sets for a in ("--set", o)])
    code, _stdout = run.finish(timeout=600)
    assert code == 3, run.stderr()
    rec = bag.read_run(run.out)
    states_complete(run.out, rec)
    assert_equals_engine(rec, load_scenario(base, sets))
