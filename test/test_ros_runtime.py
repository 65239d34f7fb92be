"""The distributed ROS 2 runtime as a user runs it: ``platoon run --backend ros``.

Every test starts real processes (the launcher, the world, the vehicles) on a domain the
launcher allocates, on loopback only, and stops whatever it started by pid, on failure too.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from conftest import CONFIG, PAPER, VENV_BIN, platoon_cli

from platoon_ros import bag, engine
from platoon_ros.scenario import load_scenario

RING = CONFIG / "ring_povm.yaml"
PROBE = Path(__file__).with_name("ros_probe.py")


def children_of(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(d.name))
    return out


def alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


class LiveRun:
    """``platoon run --backend ros`` in the background; its stderr goes to a file we can read."""

    def __init__(self, tmp_path: Path, name: str, *args: str):
        self.out = tmp_path / name
        self.err_path = tmp_path / f"{name}.stderr"
        self.err = open(self.err_path, "w")
        self.proc = subprocess.Popen(
            [str(VENV_BIN / "platoon"), "run", *args, "--backend", "ros", "--out", str(self.out)],
            stdout=subprocess.PIPE,
            stderr=self.err,
            text=True,
            start_new_session=True,
            env={**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"},
        )
        self.seen: set[int] = {self.proc.pid}

    def stderr(self) -> str:
        return self.err_path.read_text()

    def wait_for(self, pattern: str, timeout: float = 60) -> re.Match:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            m = re.search(pattern, self.stderr())
            if m:
                return m
            assert self.proc.poll() is None, f"run ended early: {self.stderr()}"
            time.sleep(0.05)
        raise AssertionError(f"no {pattern!r} on stderr within {timeout} s: {self.stderr()}")

    @property
    def domain_id(self) -> int:
        return int(self.wait_for(r"ROS_DOMAIN_ID=(\d+)").group(1))

    def children(self) -> list[int]:
        kids = children_of(self.proc.pid)
        self.seen.update(kids)
        return kids

    def finish(self, timeout: float = 120) -> tuple[int, str]:
        stdout, _ = self.proc.communicate(timeout=timeout)
        return self.proc.returncode, stdout

    def cleanup(self) -> None:
        for pid in sorted(self.seen, reverse=True):
            if alive(pid):
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
        if self.proc.poll() is None:
            self.proc.wait(timeout=10)
        self.err.close()


@pytest.fixture
def live(tmp_path):
    runs: list[LiveRun] = []

    def start(name: str, *args: str) -> LiveRun:
        run = LiveRun(tmp_path, name, *args)
        runs.append(run)
        return run

    yield start
    for run in runs:
        run.cleanup()


def probe(run: LiveRun, *args: str) -> dict:
    env = {**os.environ, "ROS_DOMAIN_ID": str(run.domain_id), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    proc = subprocess.run([sys.executable, str(PROBE), *args], capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def assert_equals_engine(path: Path, scenario: dict, stored: bool = True) -> None:
    """The bag's states equal, bit for bit, the engine's run of ``scenario``: build it from the
    scenario file and the run's overrides (never from the bag's own /world/scenario). ``stored``:
    the bag's scenario is that one too (not so when disturbances came in over /world/disturb)."""
    run = bag.read_run(path)
    ref = engine.simulate(scenario)
    steps = ref.position.shape[0]
    assert run.complete
    assert list(run.step) == list(range(steps))
    for name in ("position", "velocity", "acceleration"):
        got, want = getattr(run, name), getattr(ref, name)[:, 0]
        assert got.shape == want.shape and got.tobytes() == want.tobytes(), name
    assert not stored or run.scenario == scenario


BUILTIN_SUBSCRIPTIONS = {"/clock", "/parameter_events"}


def test_povm_graph_processes_parameters_and_runtime_disturbance(live):
    """Before step 0 (the run waits for the probe as its observer): N + 1 processes, each P-OVM
    follower subscribes to exactly its ego_state and the leader's broadcast, parameters answer;
    a /world/disturb event is applied and the run still equals the engine given that event."""
    run = live("povm", str(RING), "--set", "simulation.duration=4", "--wait-observers", "1")
    run.wait_for(r"graph complete: 12 vehicles matched; waiting for 1 observer")
    assert len(run.children()) == 12 + 1
    good = "{time: 2.0, vehicle: 6, set_velocity: 5.0}"
    bad = "{time: 2.0, vehicle: 99, set_velocity: 5.0}"
    follower = "/vehicle_{0}/ego_state,/vehicle_12/position,/vehicle_{0}/cmd"
    graph = probe(
        run,
        "vehicle_3",
        "vehicle_11",
        "vehicle_12",
        "world",
        "--expect",
        "vehicle_3=" + follower.format(3),
        "--expect",
        "vehicle_11=" + follower.format(11),
        "--expect",
        "vehicle_12=/vehicle_12/ego_state,/vehicle_1/position,/vehicle_12/cmd",
        "--expect",
        "world=/clock,/world/states,/world/scenario,/world/events,/vehicle_1/ego_state,/vehicle_12/position",
        "--param",
        "vehicle_3",
        "--disturb",
        good,
        "--disturb",
        bad,
        "--observe",
    )
    assert graph["first_step"] == 0  # it was the observer: step 0 came after its disturbances
    for i in (3, 11):
        subs = set(graph["subscriptions"][f"vehicle_{i}"])
        assert subs - BUILTIN_SUBSCRIPTIONS == {f"/vehicle_{i}/ego_state", "/vehicle_12/position"}
        assert f"/vehicle_{i}/cmd" in graph["publications"][f"vehicle_{i}"]
    # the ring leader closes the ring on vehicle 1
    assert set(graph["subscriptions"]["vehicle_12"]) - BUILTIN_SUBSCRIPTIONS == {
        "/vehicle_12/ego_state",
        "/vehicle_1/position",
    }
    world_pubs = set(graph["publications"]["world"])
    assert {
        "/clock",
        "/world/states",
        "/world/scenario",
        "/world/events",
        "/vehicle_1/ego_state",
        "/vehicle_12/position",
    } <= world_pubs
    assert graph["parameters"]["vehicle_id"] == 3 and graph["parameters"]["use_sim_time"] is True
    assert graph["disturb_matched"] and graph["disturb_acked"]
    code, stdout = run.finish()
    assert code == 0, run.stderr()
    assert "bag: " in stdout and "41/41 steps" in stdout
    s = load_scenario(RING, ["simulation.duration=4", f"disturbances=[{good}]"])
    assert_equals_engine(run.out, s, stored=False)
    events = bag.read_run(run.out).events
    kinds = [e["kind"] for e in events]
    assert "disturbance_accepted" in kinds and "set_velocity" in kinds
    rejected = [e for e in events if e["kind"] == "disturbance_rejected"]
    assert len(rejected) == 1 and "vehicle" in rejected[0]["detail"]


def test_tovm_graph_with_vehicles_grouped(live):
    """--vehicles-per-process 5 on N = 12: 3 vehicle processes, still one node (and its own
    subscriptions) per vehicle: a T-OVM follower hears its predecessor and the leader."""
    run = live(
        "tovm",
        str(RING),
        "--set",
        "model.type=tovm",
        "--set",
        "model.b=0.4",
        "--set",
        "simulation.duration=2",
        "--wait-observers",
        "1",
        "--vehicles-per-process",
        "5",
    )
    run.wait_for(r"graph complete: 12 vehicles matched; waiting for 1 observer")
    assert len(run.children()) == 1 + 3
    graph = probe(
        run,
        "vehicle_4",
        "vehicle_11",
        "vehicle_12",
        "--expect",
        "vehicle_4=/vehicle_4/ego_state,/vehicle_5/position,/vehicle_12/position,/vehicle_4/cmd",
        "--expect",
        "vehicle_11=/vehicle_11/ego_state,/vehicle_12/position,/vehicle_11/cmd",
        "--expect",
        "vehicle_12=/vehicle_12/ego_state,/vehicle_1/position,/vehicle_12/cmd",
        "--observe",
    )
    assert set(graph["subscriptions"]["vehicle_4"]) - BUILTIN_SUBSCRIPTIONS == {
        "/vehicle_4/ego_state",
        "/vehicle_5/position",
        "/vehicle_12/position",
    }
    # vehicle 11's predecessor is the leader: one topic serves both terms
    assert set(graph["subscriptions"]["vehicle_11"]) - BUILTIN_SUBSCRIPTIONS == {
        "/vehicle_11/ego_state",
        "/vehicle_12/position",
    }
    code, stdout = run.finish()
    assert code == 0, run.stderr()
    assert_equals_engine(run.out, load_scenario(RING, ["model.type=tovm", "model.b=0.4", "simulation.duration=2"]))
    # lockstep: every vehicle's answer to every step is taken, each with its latency
    custom = yaml.safe_load((run.out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]["custom_data"]
    assert custom["held_commands"] == "0" and custom["command_latency_count"] == str(12 * 21)
    assert 0 < float(custom["command_latency_p50_ms"]) <= float(custom["command_latency_max_ms"])
    assert "command latency p50 " in stdout


def test_three_hundred_vehicles_in_three_processes_equal_the_engine(live):
    """More vehicles than the 256 senders an input budget tracks apart (ros/intake.Budget):
    each bound vehicle keeps a command and an events budget of its own. Before, the vehicles past
    the 256th shared one bucket, and their honest commands were dropped as a flood (this run:
    flood x3, step_timeout x43; at N = 1000, 930 step timeouts)."""
    overrides = ["vehicles.count=300", "road.length=6600", "simulation.duration=3"]
    args = [str(RING), *(x for o in overrides for x in ("--set", o)), "--vehicles-per-process", "100", "--no-progress"]
    run = live("three_hundred", *args)
    code, stdout = run.finish()
    assert code == 0, run.stderr()
    assert_equals_engine(run.out, load_scenario(RING, overrides))
    got = bag.read_run(run.out)
    assert [e for e in got.events if e["kind"] in ("flood", "step_timeout")] == []
    custom = yaml.safe_load((run.out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]["custom_data"]
    assert custom["status"] == "ok" and custom["command_latency_count"] == str(300 * 31)


def test_two_runs_at_once_delay_and_jitter_loss_equal_their_twins(live):
    """Two runs on one machine, each on its own domain: a leader delay of 5 steps (whose
    delivered stamps lag the slot by 5 steps after the pre-start clamp), and jitter + loss."""
    delayed = live(
        "delay",
        str(RING),
        "--set",
        "simulation.duration=4",
        "--set",
        "network.leader.delay=0.5",
        "--vehicles-per-process",
        "6",
    )
    lossy = live(
        "lossy",
        str(RING),
        "--set",
        "simulation.duration=4",
        "--set",
        "model.type=tovm",
        "--set",
        "model.b=0.3",
        "--set",
        "network.predecessor.jitter=0.3",
        "--set",
        "network.leader.loss=0.2",
        "--set",
        "network.predecessor.delay=0.2",
        "--vehicles-per-process",
        "6",
    )
    assert delayed.domain_id != lossy.domain_id
    twins = {
        delayed: ["simulation.duration=4", "network.leader.delay=0.5"],
        lossy: [
            "simulation.duration=4",
            "model.type=tovm",
            "model.b=0.3",
            "network.predecessor.jitter=0.3",
            "network.leader.loss=0.2",
            "network.predecessor.delay=0.2",
        ],
    }
    for run, overrides in twins.items():
        code, _ = run.finish()
        assert code == 0, run.stderr()
        assert_equals_engine(run.out, load_scenario(RING, overrides))
    slots, stamps = [], []
    from platoon_ros.codec import decode

    for _topic, msgtype, _t, data in bag.iter_raw(delayed.out, {"/vehicle_12/position"}):
        msg = decode(msgtype, data)
        slots.append(msg.step)
        stamps.append(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
    assert slots == list(range(41))
    assert stamps == [max(j - 5, 0) * 100_000_000 for j in slots]
    # and the other senders are undelayed
    other = [decode(m, d) for _tp, m, _t, d in bag.iter_raw(delayed.out, {"/vehicle_11/position"})]
    assert [o.header.stamp.sec * 10**9 + o.header.stamp.nanosec for o in other] == [j * 100_000_000 for j in range(41)]


def test_sigint_leaves_no_process_and_a_finalized_bag(live):
    run = live("interrupted", str(RING), "--set", "simulation.duration=3000")
    run.wait_for(r"\[world\] t =")
    kids = run.children()
    assert len(kids) == 13
    run.proc.send_signal(signal.SIGINT)
    code, stdout = run.finish(timeout=60)
    assert code == 130, run.stderr()
    assert "interrupted" in run.stderr()
    deadline = time.monotonic() + 10
    while any(alive(p) for p in run.seen) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not [p for p in run.seen if alive(p)]
    meta = yaml.safe_load((run.out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    from rosbags.highlevel import AnyReader

    with AnyReader([run.out]) as reader:
        states = [c for c in reader.connections if c.topic == "/world/states"]
        count = sum(1 for _ in reader.messages(connections=states))
    rec = bag.read_run(run.out)
    assert rec.complete
    assert 0 < count == len(rec.step) == int(meta["custom_data"]["states_published"])
    assert list(rec.step) == list(range(count))
    assert meta["custom_data"]["status"] == "interrupted"


def test_dead_vehicle_falls_under_the_policy_and_an_interrupt_still_finalizes_the_bag(live):
    """A vehicle process killed mid-run no longer ends the run: the world notices the dead process,
    applies the timeout policy and goes on (test_ros_faults.py checks the policy against the engine);
    SIGINT then stops the run with no process left behind and a finalized bag that names the fault."""
    run = live("dead", str(RING), "--set", "simulation.duration=3000", "--step-timeout", "1")
    run.wait_for(r"\[world\] t =")
    vehicles = [k for k in run.children() if b"vehicle_node" in Path(f"/proc/{k}/cmdline").read_bytes()]
    assert len(vehicles) == 12
    os.kill(vehicles[0], signal.SIGKILL)
    first = run.stderr().count("[world] t =")
    while run.stderr().count("[world] t =") < first + 2:  # still stepping after the death
        assert run.proc.poll() is None, run.stderr()
        time.sleep(0.05)
    os.kill(run.proc.pid, signal.SIGINT)
    code, _ = run.finish(timeout=60)
    assert code == 130
    assert not [p for p in run.seen if alive(p)]
    rec = bag.read_run(run.out)
    meta = yaml.safe_load((run.out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert rec.complete and meta["custom_data"]["status"] == "interrupted"
    assert len(rec.step) == int(meta["custom_data"]["states_published"])
    assert [e["kind"] for e in rec.events if e["category"] in (2, 3)] == ["vehicle_dead", "timeout_policy"]


def test_realtime_mode_applies_commands_or_holds_the_last(live, tmp_path):
    run = live(
        "realtime",
        str(RING),
        "--set",
        "simulation.duration=2",
        "--time-mode",
        "realtime",
        "--vehicles-per-process",
        "12",
    )
    code, stdout = run.finish()
    assert code == 0, run.stderr()
    rec = bag.read_run(run.out)
    assert len(rec.step) == 21
    held = [(e["step"], e["vehicle_id"]) for e in rec.events if e["kind"] == "command_held"]
    # the held count and the command latency, in the bag's custom_data and the summary line
    custom = yaml.safe_load((run.out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]["custom_data"]
    assert int(custom["held_commands"]) == len(held)
    late = int(custom["late_commands"])
    # every command taken during the run has a latency: the 12 x 21 answers less the held ones,
    # plus those that came late (a held command that came in a later step)
    assert int(custom["command_latency_count"]) == 12 * 21 - len(held) + late
    p50, p99, top = (float(custom[f"command_latency_{k}_ms"]) for k in ("p50", "p99", "max"))
    assert 0 < p50 <= p99 <= top
    if not late:  # an answer in time comes before its step's wall-clock end, dt after the step began
        assert top < 100.0
    assert f"command latency p50 {p50:.3f} / p99 {p99:.3f} / max {top:.3f} ms" in stdout
    if not held:
        # --time-mode changes the launch, not the stored scenario
        assert_equals_engine(run.out, load_scenario(RING, ["simulation.duration=2"]))
    for j, vid in held:  # the hold policy: a missed command repeats the vehicle's last one
        assert rec.acceleration[j, vid - 1] == (rec.acceleration[j - 1, vid - 1] if j else 0.0)


@pytest.mark.parametrize(
    "flag,value,message",
    [
        ("--vehicles-per-process", "0", "--vehicles-per-process 0: must be an integer >= 1"),
        ("--domain-id", "500", "--domain-id 500: must be an integer in 0..101"),
        ("--step-timeout", "0", "--step-timeout 0.0: must be > 0"),
        ("--wait-observers", "-1", "--wait-observers -1: must be an integer >= 0"),
    ],
)
def test_bad_launcher_flags_exit_2_with_one_line(tmp_path, flag, value, message):
    out = tmp_path / "never"
    proc = platoon_cli("run", str(RING), "--backend", "ros", "--out", str(out), flag, value)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], proc.stderr
    assert not out.exists()


@pytest.mark.slow
@pytest.mark.parametrize("path", sorted(PAPER.glob("*.yaml")), ids=lambda p: p.stem)
def test_every_paper_scenario_on_ros_equals_the_engine(live, path):
    run = live(path.stem, str(path), "--vehicles-per-process", "4", "--no-progress")
    code, _ = run.finish(timeout=600)
    assert code == 0, run.stderr()
    assert_equals_engine(run.out, load_scenario(path))


def test_nodes_run_by_hand_one_terminal_each(tmp_path):
    """world_node and vehicle_node started the way a ROS user would, without the launcher:
    -p on the command line, a --params-file, and a vehicle that takes the scenario from
    /world/scenario. The run equals the engine."""
    from platoon_ros.ros import domain
    from platoon_ros.scenario import dump

    s = load_scenario(
        RING,
        [
            "vehicles.count=3",
            "road.length=66",
            "simulation.duration=3",
            "initial.perturbation={position: [0, 2], velocity: [0, 1], seed: 4}",
        ],
    )
    scenario = tmp_path / "s.yaml"
    scenario.write_text(dump(s))
    params = tmp_path / "v2.yaml"
    params.write_text(
        yaml.safe_dump({"vehicle_2": {"ros__parameters": {"vehicle_id": 2, "scenario_file": str(scenario)}}})
    )
    out = tmp_path / "by_hand"
    procs = []
    with domain.acquire() as lease:
        env = {**os.environ, "ROS_DOMAIN_ID": str(lease.domain_id), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
        try:
            for argv in (
                [
                    VENV_BIN / "world_node",
                    "--ros-args",
                    "-p",
                    f"scenario_file:={scenario}",
                    "-p",
                    f"bag_dir:={out}",
                    "-p",
                    "progress:=false",
                ],
                [VENV_BIN / "vehicle_node", "--ros-args", "-p", "vehicle_id:=1", "-p", f"scenario_file:={scenario}"],
                [VENV_BIN / "vehicle_node", "--ros-args", "--params-file", str(params)],
                [VENV_BIN / "vehicle_node", "--ros-args", "-p", "vehicle_id:=3"],
            ):
                procs.append(
                    subprocess.Popen(
                        [str(a) for a in argv], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
                    )
                )
            codes = [p.wait(timeout=90) for p in procs]
            assert codes == [0, 0, 0, 0], [p.stderr.read() for p in procs]
        finally:
            for p in procs:
                if p.poll() is None:
                    p.kill()
                    p.wait()
    assert_equals_engine(out, s)


def test_a_graph_that_does_not_complete_names_a_count_and_the_first_ids(tmp_path):
    """The world alone, 20 vehicles and no vehicle node: the one-line failure summarises the
    missing vehicles (the first 8 ids and the count), once per kind of missing endpoint."""
    from platoon_ros.ros import domain
    from platoon_ros.scenario import dump

    scenario = tmp_path / "s.yaml"
    scenario.write_text(dump(load_scenario(RING, ["vehicles.count=20", "road.length=440"])))
    argv = [VENV_BIN / "world_node", "--ros-args", "-p", f"scenario_file:={scenario}", "-p", "graph_timeout:=1.0"]
    with domain.acquire() as lease:
        env = {**os.environ, "ROS_DOMAIN_ID": str(lease.domain_id), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
        proc = subprocess.run([str(a) for a in argv], capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 1
    lines = proc.stderr.strip().splitlines()
    many = "[1, 2, 3, 4, 5, 6, 7, 8, ...] (20 in all)"
    assert lines == [
        "world_node: failed: the graph did not complete within 1 s: "
        f"no ego_state subscriber for vehicle(s) {many}, no cmd publisher for vehicle(s) {many}"
    ], proc.stderr


@pytest.mark.parametrize(
    "argv,message",
    [
        (
            ["vehicle_node", "--ros-args", "-p", "scenario_file:=x.yaml"],
            "vehicle_node: error: no vehicle id: give -p vehicle_id:=N (in --ros-args) or --vehicle-ids 1,2,3",
        ),
        (["vehicle_node", "--vehicle-ids", "a,b"], "vehicle_node: error: --vehicle-ids 'a,b': must be comma-separated"),
        (
            ["vehicle_node", "--ros-args", "-p", "vehicle_id:=40", "-p", f"scenario_file:={RING}"],
            "vehicle_node: error: vehicle_id 40: the scenario has vehicles 1..12",
        ),
        (
            ["vehicle_node", "--ros-args", "-p", "vehicle_id:=4", "-p", "scenario_file:=3"],
            "vehicle_node: error: bad parameter: Trying to set parameter 'scenario_file' to '3' of type 'INTEGER'",
        ),
        (["world_node"], "world_node: error: parameter scenario_file: required"),
        (
            ["world_node", "--ros-args", "-p", "scenario_file:=nope.yaml"],
            "world_node: error: scenario file 'nope.yaml': no such file",
        ),
        (
            ["world_node", "--ros-args", "-p", f"scenario_file:={RING}", "-p", "step_timeout:=abc"],
            "world_node: error: bad parameter: Trying to set parameter 'step_timeout' to 'abc'",
        ),
        (
            ["world_node", "--ros-args", "-p", f"scenario_file:={RING}", "-p", "time_mode:=fast"],
            "world_node: error: parameter time_mode = 'fast': must be one of lockstep, realtime",
        ),
    ],
    ids=lambda v: " ".join(v) if isinstance(v, list) else "",
)
def test_nodes_refuse_bad_input_with_one_line_and_exit_2(argv, message):
    from platoon_ros.ros import domain

    with domain.acquire() as lease:  # some of these create a node before they find the error
        env = {**os.environ, "ROS_DOMAIN_ID": str(lease.domain_id), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
        proc = subprocess.run(
            [str(VENV_BIN / argv[0]), *argv[1:]], capture_output=True, text=True, timeout=120, env=env
        )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(message), proc.stderr


def test_launcher_killed_hard_takes_its_children_along(live):
    """SIGKILL gives the launcher no chance to clean up: the parent-death signal stops the
    world (which still finalizes its bag) and every vehicle process."""
    run = live("orphans", str(RING), "--set", "simulation.duration=3000", "--vehicles-per-process", "4")
    run.wait_for(r"\[world\] t =")
    kids = run.children()
    assert len(kids) == 1 + 3
    run.proc.kill()
    run.proc.wait(timeout=10)
    deadline = time.monotonic() + 20
    while any(alive(p) for p in kids) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not [p for p in kids if alive(p)]
    meta = yaml.safe_load((run.out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["custom_data"]["status"] == "interrupted"
    rec = bag.read_run(run.out)
    assert rec.complete and len(rec.step) == int(meta["custom_data"]["states_published"])
    # its private directory outlives it, until the next launch removes it
    import tempfile

    left = list(Path(tempfile.gettempdir()).glob(f"platoon_ros-run-{run.proc.pid}-*"))
    assert len(left) == 1
    nxt = live("next", str(RING), "--set", "simulation.duration=0.5", "--vehicles-per-process", "12")
    assert nxt.finish()[0] == 0, nxt.stderr()
    assert not left[0].exists()


def test_a_vehicle_process_that_cannot_start_ends_the_run_at_once(tmp_path, monkeypatch, capfd):
    """A vehicle process exiting with an error (here: it cannot read its scenario) is noticed
    by the launcher, which stops the world instead of waiting out the graph timeout."""
    from platoon_ros.ros import launcher

    s = load_scenario(RING, ["simulation.duration=2"])
    real_start = launcher.Run.start

    def start(self, argv, env):
        if "platoon_ros.ros.vehicle_node" in argv and len(self.children) == 2:
            argv = [*argv, "-p", f"scenario_file:={tmp_path / 'missing.yaml'}"]  # the second vehicle process
        return real_start(self, argv, env)

    monkeypatch.setattr(launcher.Run, "start", start)
    code = launcher.run(s, tmp_path / "bag", vehicles_per_process=6, progress=False)
    assert code == 1
    err = capfd.readouterr().err
    assert re.search(
        r"failed: the process of vehicle\(s\) \[7, 8, 9, 10, 11, 12\] \(pid \d+\) exited with "
        r"status 2 during the run",
        err,
    ), err
    assert "graph did not complete" not in err  # stopped at once, not by the world's graph timeout
    assert (
        yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]["custom_data"][
            "status"
        ]
        == "failed"
    )  # not "interrupted": it says why


def test_world_killed_hard_fails_the_run_and_keeps_the_complete_chunks(live):
    """SIGKILL of the world: the launcher fails the run with the reason and stops the vehicles;
    every complete MCAP chunk of the bag is still readable (the file just has no summary)."""
    run = live("world_lost", str(RING), "--set", "simulation.duration=3000", "--vehicles-per-process", "6")
    run.wait_for(r"\[world\] t = .* step (1[5-9]\d\d|[2-9]\d\d\d|\d{5,})/")  # past a few 1 MiB chunks
    world = [k for k in run.children() if b"world_node" in Path(f"/proc/{k}/cmdline").read_bytes()]
    assert len(world) == 1
    os.kill(world[0], signal.SIGKILL)
    code, _ = run.finish(timeout=60)
    assert code == 1
    assert "failed: the world process was killed by signal 9" in run.stderr()
    deadline = time.monotonic() + 20
    while any(alive(p) for p in run.seen) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not [p for p in run.seen if alive(p)]
    assert not (run.out / "metadata.yaml").exists()
    rec = bag.read_run(run.out)
    assert not rec.complete and len(rec.step) > 0 and list(rec.step) == list(range(len(rec.step)))
    ref = engine.simulate(load_scenario(RING, ["simulation.duration=3000"]))
    assert rec.position.tobytes() == ref.position[: len(rec.step), 0].tobytes()


def _thread_policies(pid: int) -> dict[str, int]:
    """{thread name (tid): scheduling policy} of every thread of a process."""
    out = {}
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            out[f"{(task / 'comm').read_text().strip()} ({task.name})"] = os.sched_getscheduler(int(task.name))
        except OSError:  # a thread that just ended
            pass
    return out


def _await_dds_threads(proc: subprocess.Popen, timeout: float = 60) -> None:
    """Until the node process has Fast DDS's threads (``dds.*``): its participant is up."""
    deadline = time.monotonic() + timeout
    while not any(name.startswith("dds.") for name in _thread_policies(proc.pid)):
        assert proc.poll() is None, proc.stderr.read()
        assert time.monotonic() < deadline, "the node never started its DDS threads"
        time.sleep(0.05)


@contextlib.contextmanager
def _waiting_node(prog: str, args: list[str], env: dict[str, str]):
    """A node process on a leased domain, waiting for a graph that never completes, once its DDS
    threads are up; stopped (by its pid) at the end, on failure too."""
    from platoon_ros.ros import domain

    with domain.acquire() as lease:
        env = {**env, "ROS_DOMAIN_ID": str(lease.domain_id), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
        proc = subprocess.Popen(
            [str(VENV_BIN / prog), "--ros-args", *args],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            _await_dds_threads(proc)
            yield proc
        finally:
            if proc.poll() is None:
                proc.terminate()
                try:
                    proc.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()


def _fifo_permitted() -> bool:
    """Whether a process of this user may take SCHED_FIFO (root, CAP_SYS_NICE or an rtprio limit)."""
    probe = "import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))"
    return subprocess.run([sys.executable, "-c", probe], capture_output=True).returncode == 0


FIFO = os.SCHED_FIFO if _fifo_permitted() else os.SCHED_OTHER  # fifo falls back to the default policy


@pytest.mark.parametrize(
    "setting,policy",
    [(None, os.SCHED_BATCH), ("batch", os.SCHED_BATCH), ("normal", os.SCHED_OTHER), ("fifo", FIFO)],
)
def test_node_processes_and_their_dds_threads_take_the_scheduling_policy(tmp_path, setting, policy):
    """PLATOON_SCHED (default batch) is set before rclpy starts, so every DDS thread inherits it."""
    env = {k: v for k, v in os.environ.items() if k != "PLATOON_SCHED"}
    if setting is not None:
        env["PLATOON_SCHED"] = setting
    # a vehicle that waits for a world that never comes
    with _waiting_node("vehicle_node", ["-p", "vehicle_id:=2", "-p", f"scenario_file:={RING}"], env) as proc:
        policies = _thread_policies(proc.pid)
        assert set(policies.values()) == {policy}, policies
        if policy == os.SCHED_FIFO:  # a vehicle below the world
            assert os.sched_getparam(proc.pid).sched_priority == 1


@pytest.mark.parametrize("prog", ["world_node", "vehicle_node"])
def test_a_bad_scheduling_policy_is_refused_with_one_line(prog):
    proc = subprocess.run(
        [str(VENV_BIN / prog), "--ros-args", "-p", "vehicle_id:=1"],
        capture_output=True,
        text=True,
        timeout=60,
        env={**os.environ, "PLATOON_SCHED": "idle"},
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        f"{prog}: error: PLATOON_SCHED = 'idle': must be one of batch, normal, fifo"
    ], proc.stderr


def test_a_realtime_run_puts_the_world_above_its_vehicles_under_sched_fifo(live):
    """The launcher gives a realtime run SCHED_FIFO (world priority 2, vehicles 1) where it is
    permitted; where it is not, the processes keep the default policy and the world says so once."""
    run = live("rt_fifo", str(RING), "--set", "simulation.duration=20", "--time-mode", "realtime")
    run.wait_for(r"graph complete|step 0", timeout=90)
    kids = {}
    deadline = time.monotonic() + 60
    while len(kids) < 13:  # the world and 12 vehicle processes, each with its DDS threads
        assert time.monotonic() < deadline, f"processes seen: {kids}"
        for pid in run.children():
            try:
                cmd = Path(f"/proc/{pid}/cmdline").read_bytes()
            except OSError:
                continue
            if any(name.startswith("dds.") for name in _thread_policies(pid)):
                kids[pid] = "world" if b"world_node" in cmd else "vehicle"
        time.sleep(0.05)
    for pid, kind in kids.items():
        policies = _thread_policies(pid)
        assert set(policies.values()) == {FIFO}, (kind, policies)
        if FIFO == os.SCHED_FIFO:
            assert os.sched_getparam(pid).sched_priority == (2 if kind == "world" else 1), kind
    os.kill(run.proc.pid, signal.SIGINT)
    code, _ = run.finish()
    assert code == 130, run.stderr()
    assert ("SCHED_FIFO not permitted" in run.stderr()) == (FIFO != os.SCHED_FIFO)


@pytest.mark.parametrize("prog", ["world_node", "vehicle_node"])
def test_sched_fifo_where_it_is_not_permitted_keeps_the_default_policy(prog):
    """Without CAP_SYS_NICE (dropped by setpriv; the rtprio limit is 0), PLATOON_SCHED=fifo leaves
    the process under SCHED_OTHER and goes on; the world says so in one line, the vehicles not."""
    code = (
        "import os; from platoon_ros.ros.runtime import set_scheduling; "
        f"print(set_scheduling({prog!r}), os.sched_getscheduler(0) == os.SCHED_OTHER)"
    )
    proc = subprocess.run(
        ["setpriv", "--bounding-set=-sys_nice", "--inh-caps=-sys_nice", sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=60,
        env={**os.environ, "PLATOON_SCHED": "fifo"},
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["True", "True"]
    lines = proc.stderr.strip().splitlines()
    if prog == "world_node":
        assert lines == ["world_node: SCHED_FIFO not permitted (Operation not permitted): the default policy"], lines
    else:
        assert lines == [], lines


@pytest.mark.parametrize("prog", ["world_node", "vehicle_node"])
def test_a_crashing_node_process_leaves_its_python_stacks_on_stderr(prog):
    """faulthandler is on in both node processes: a SIGSEGV (as a crash in rclpy or Fast DDS would
    raise) prints every thread's Python stack before the process dies of the signal."""
    args = ["-p", f"scenario_file:={RING}"] + (["-p", "vehicle_id:=2"] if prog == "vehicle_node" else [])
    with _waiting_node(prog, args, dict(os.environ)) as proc:
        os.kill(proc.pid, signal.SIGSEGV)
        _, err = proc.communicate(timeout=30)
    assert proc.returncode == -signal.SIGSEGV
    assert "Fatal Python error: Segmentation fault" in err, err
    assert (
        "most recent call first" in err and f"platoon_ros/ros/{prog if prog == 'vehicle_node' else 'world'}" in err
    ), err
