"""Namespaces, renamed nodes and shared domains, the way a ROS user runs them (issue 16).

Two platoons under their own namespaces share one domain at once, each equal bit for bit to its
engine twin; nodes started by hand under a namespace and renamed with ``-r __node:=...`` are told
apart by their ``vehicle_id``; the domain comes from ``--domain-id`` or an exported ``ROS_DOMAIN_ID``
and a held one is refused. Every run is a real ``platoon run`` (or real ``world_node`` /
``vehicle_node`` processes), on loopback, on a domain the test leases for as long as it uses it.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
from conftest import CONFIG, VENV_BIN, platoon_cli

from platoon_ros import bag, engine
from platoon_ros.bag import BagWriter, Qos, iter_raw
from platoon_ros.ros import domain
from platoon_ros.scenario import dump, load_scenario

RING = CONFIG / "ring_povm.yaml"
P1 = ["vehicles.count=4", "road.length=88", "simulation.duration=4", "initial.perturbation={position: [0, 2]}"]
P2 = ["vehicles.count=5", "road.length=110", "simulation.duration=3", "model.type=ovm", "model.a=1.6"]


def sets(overrides: list[str]) -> list[str]:
    return [a for o in overrides for a in ("--set", o)]


class Proc:
    """A process the test started, with its output in files; stopped by its pid (SIGTERM, then SIGKILL)."""

    def __init__(self, tmp_path: Path, name: str, argv: list, env: dict | None = None):
        self.out_path, self.err_path = tmp_path / f"{name}.stdout", tmp_path / f"{name}.stderr"
        full = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", **(env or {})}
        with open(self.out_path, "w") as out, open(self.err_path, "w") as err:
            self.proc = subprocess.Popen([str(a) for a in argv], stdout=out, stderr=err, env=full)

    def wait(self, timeout: float = 120) -> int:
        return self.proc.wait(timeout=timeout)

    def stdout(self) -> str:
        return self.out_path.read_text()

    def stderr(self) -> str:
        return self.err_path.read_text()

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)  # the launcher passes it on and stops its children
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


@pytest.fixture
def procs():
    started: list[Proc] = []
    yield started
    for p in reversed(started):
        p.stop()


def assert_twin(out: Path, overrides: list[str], namespace: str | None = None) -> bag.RecordedRun:
    """Bit for bit the engine's run of the scenario file with the overrides (never the bag's own scenario)."""
    run = bag.read_run(out, namespace)
    ref = engine.simulate(load_scenario(RING, overrides))
    assert run.complete and list(run.step) == list(range(ref.position.shape[0]))
    for name in ("position", "velocity", "acceleration"):
        assert getattr(run, name).tobytes() == getattr(ref, name)[:, 0].tobytes(), name
    return run


def topics(out: Path) -> set[str]:
    return {t.name for t in bag.bag_info(out).topics}


@pytest.mark.slow  # about 40 s: two platoons of 4 and 5 vehicle processes at once, on 2 cores
def test_two_namespaced_platoons_share_a_domain_and_each_equals_its_twin(tmp_path, procs):
    # the test holds the domain shared (as a namespaced run would) for as long as it uses it
    with domain.acquire(namespace="/holder") as lease:
        d = str(lease.domain_id)
        # a run that wants the whole domain is refused while others share it: one line, nothing started
        whole = platoon_cli("run", str(RING), *sets(P1), "--domain-id", d, "--out", str(tmp_path / "whole"))
        assert whole.returncode == 1, whole.stderr
        assert (
            whole.stderr.strip() == f"platoon run: error: --domain-id {d}: another platoon run on this machine holds it"
        )
        exported = platoon_cli("run", str(RING), *sets(P1), "--out", str(tmp_path / "env"), env={"ROS_DOMAIN_ID": d})
        assert exported.returncode == 1, exported.stderr
        assert exported.stderr.strip() == (
            f"platoon run: error: ROS_DOMAIN_ID={d} (exported; --domain-id chooses another): "
            f"another platoon run on this machine holds it"
        )
        # the live analysis of p1, in p1's namespace; p1's step 0 waits for it
        live = Proc(
            tmp_path,
            "live",
            [
                VENV_BIN / "platoon",
                "analyze",
                "--live",
                "--namespace",
                "p1",
                "--domain-id",
                d,
                "--json",
                "--timeout",
                "90",
            ],
        )
        procs.append(live)
        a = Proc(
            tmp_path,
            "p1",
            [VENV_BIN / "platoon", "run", RING, *sets(P1), "--domain-id", d, "--namespace", "p1"]
            + ["--wait-observers", "1", "--out", tmp_path / "p1"],
        )
        # p2 takes the exported domain (no --domain-id) and leaves /clock to p1
        b = Proc(
            tmp_path,
            "p2",
            [
                VENV_BIN / "platoon",
                "run",
                RING,
                *sets(P2),
                "--namespace",
                "/p2",
                "--no-clock",
                "--out",
                tmp_path / "p2",
            ],
            env={"ROS_DOMAIN_ID": d},
        )
        procs += [a, b]
        assert a.wait() == 0, a.stderr()
        assert b.wait() == 0, b.stderr()
        assert live.wait() == 0, live.stderr()
        # p2's bag replayed into its namespace, analysed live there: the offline numbers of that bag
        replayed = Proc(
            tmp_path,
            "live2",
            [
                VENV_BIN / "platoon",
                "analyze",
                "--live",
                "--namespace",
                "p2",
                "--domain-id",
                d,
                "--json",
                "--timeout",
                "90",
            ],
        )
        procs.append(replayed)
        play = Proc(
            tmp_path,
            "play",
            [
                VENV_BIN / "platoon",
                "replay",
                tmp_path / "p2",
                "--rate",
                "30",
                "--wait-subscribers",
                "1",
                "--domain-id",
                d,
            ]
            + ["--topics", "/p2/world/scenario", "/p2/world/states"],
        )
        procs.append(play)
        assert play.wait() == 0, play.stderr()
        assert replayed.wait() == 0, replayed.stderr()
    for p in (a, b):
        assert f"ROS_DOMAIN_ID={d}" in p.stdout(), p.stdout()
    assert "under namespace /p1" in a.stderr() and "under namespace /p2" in b.stderr()
    # each bag: its platoon's resolved names; /clock only in the one that publishes it
    t1, t2 = topics(tmp_path / "p1"), topics(tmp_path / "p2")
    assert "/p1/world/states" in t1 and "/p1/vehicle_4/cmd" in t1 and "/clock" in t1
    assert {t for t in t1 if t != "/clock"} == {t for t in t1 if t.startswith("/p1/")}
    assert "/p2/world/states" in t2 and "/p2/vehicle_5/position" in t2
    assert all(t.startswith("/p2/") for t in t2)  # no /clock
    r1 = assert_twin(tmp_path / "p1", P1)  # read_run finds each bag's one platoon
    r2 = assert_twin(tmp_path / "p2", P2)
    assert (r1.namespace, r2.namespace) == ("/p1", "/p2")
    # the live analysis under /p1 saw p1's run, exactly as the offline analysis of its bag
    offline = json.loads(platoon_cli("analyze", str(tmp_path / "p1"), "--json").stdout)[0]
    (online,) = json.loads(live.stdout())
    assert online["complete"] and online["states"] == offline["states"] == 41
    for key in ("headway_std_m", "min_headway_m", "max_abs_acceleration_mps2", "vehicles"):
        assert online[key] == offline[key], key
    (from_replay,) = json.loads(replayed.stdout())
    offline2 = json.loads(platoon_cli("analyze", str(tmp_path / "p2"), "--json").stdout)[0]
    own = ("bag", "status", "reason")  # the file's, not the run's
    assert {k: v for k, v in from_replay.items() if k not in own} == {k: v for k, v in offline2.items() if k not in own}
    # one recording of both platoons (as 'platoon record -a' would make): analyze needs --namespace
    merged = tmp_path / "merged"
    w = BagWriter(merged)
    for src in (tmp_path / "p1", tmp_path / "p2"):
        for info in bag.bag_info(src).topics:
            w.add_topic(info.name, info.msgtype, Qos())
    for src in (tmp_path / "p1", tmp_path / "p2"):
        for topic, _msgtype, t, data in iter_raw(src):
            w.write(topic, t, bytes(data))
    w.close({})
    both = platoon_cli("analyze", str(merged))
    assert both.returncode == 2
    assert both.stderr.strip().endswith("holds the runs of namespaces /p1, /p2: choose one with --namespace")
    assert_twin(merged, P2, "p2")
    chosen = json.loads(platoon_cli("analyze", str(merged), "--namespace", "p2", "--json").stdout)[0]
    alone = json.loads(platoon_cli("analyze", str(tmp_path / "p2"), "--json").stdout)[0]
    assert {k: v for k, v in chosen.items() if k not in own} == {k: v for k, v in alone.items() if k not in own}


def test_one_namespace_is_held_by_one_run_and_a_whole_domain_by_one():
    with domain.acquire(namespace="/a") as first:
        d = first.domain_id
        with pytest.raises(domain.DomainUnavailable, match=f"--domain-id {d}: another platoon run .* namespace /a"):
            domain.acquire(d, namespace="a")
        with pytest.raises(domain.DomainUnavailable, match=f"--domain-id {d}: another platoon run on this machine"):
            domain.acquire(d)
        with domain.acquire(d, namespace="/b") as second:  # another namespace shares it
            assert second.domain_id == d
    with domain.acquire() as whole:  # a domain held whole admits no namespaced run
        with pytest.raises(domain.DomainUnavailable):
            domain.acquire(whole.domain_id, namespace="/c")


@pytest.mark.parametrize(
    "name,reason",
    [("1x", "none starting with a digit"), ("a-b", "letters, digits and '_'"), ("a//b", "letters, digits")],
)
def test_a_bad_namespace_is_one_line_and_exit_2(tmp_path, name, reason):
    out = tmp_path / "bag"
    proc = platoon_cli("run", str(RING), "--namespace", name, "--out", str(out))
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.startswith(f"platoon run: error: --namespace: namespace {name!r}: must be")
    assert reason in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert not out.exists()
    for argv in (["analyze", str(tmp_path)], ["analyze", "--live", "--timeout", "1"]):  # a bag, a live graph
        got = platoon_cli(*argv, "--namespace", name)
        assert got.returncode == 2, got.stderr
        assert got.stderr.strip().startswith(f"platoon analyze: error: --namespace: namespace {name!r}: must be")


def test_a_bad_exported_domain_is_one_line_and_exit_2(tmp_path):
    proc = platoon_cli("run", str(RING), "--out", str(tmp_path / "bag"), env={"ROS_DOMAIN_ID": "x7"})
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip() == (
        "platoon run: error: ROS_DOMAIN_ID='x7' (exported): must be an integer in 0..101 (unset it, or give --domain-id)"
    )


def test_demo_takes_a_domain_id_and_make_run_passes_domain(tmp_path):
    with domain.acquire() as lease:  # held: the demo's first run is refused, before any process starts
        proc = platoon_cli("demo", "--domain-id", str(lease.domain_id), "--out", str(tmp_path / "demo"))
    assert proc.returncode == 1, proc.stderr
    assert proc.stderr.strip().endswith(f"--domain-id {lease.domain_id}: another platoon run on this machine holds it")
    bad = platoon_cli("demo", "--domain-id", "500", "--out", str(tmp_path / "demo2"))
    assert bad.returncode == 2 and "--domain-id 500: must be an integer in 0..101" in bad.stderr
    assert not (tmp_path / "demo2").exists()
    repo = Path(__file__).resolve().parent.parent
    dry = subprocess.run(["make", "-n", "-C", str(repo), "run", "DOMAIN=42"], capture_output=True, text=True)
    assert "platoon demo --out runs --domain-id 42" in dry.stdout, dry.stdout + dry.stderr


def test_renamed_and_namespaced_nodes_by_hand_are_told_apart_by_their_vehicle_id(tmp_path, procs):
    """world_node and vehicle_node as running-nodes.md shows them, under -r __ns:=/hand, the vehicles
    renamed (one process-wide, one node-specific remap); the run equals its twin."""
    overrides = [
        "vehicles.count=3",
        "road.length=66",
        "simulation.duration=3",
        "initial.perturbation={position: [0, 2]}",
    ]
    scenario = tmp_path / "s.yaml"
    scenario.write_text(dump(load_scenario(RING, overrides)))
    out = tmp_path / "by_hand"
    ns = ["-r", "__ns:=/hand"]
    with domain.acquire() as lease:
        env = {"ROS_DOMAIN_ID": str(lease.domain_id)}
        for name, argv in (
            (
                "world",
                [VENV_BIN / "world_node", "--ros-args", *ns, "-p", f"scenario_file:={scenario}"]
                + ["-p", f"bag_dir:={out}", "-p", "progress:=false"],
            ),
            ("car1", [VENV_BIN / "vehicle_node", "--ros-args", *ns, "-r", "__node:=car1", "-p", "vehicle_id:=1"]),
            (
                "pair",
                [VENV_BIN / "vehicle_node", "--vehicle-ids", "2,3", "--ros-args", *ns]
                + ["-r", "vehicle_3:__node:=leader", "-p", f"scenario_file:={scenario}"],
            ),
        ):
            procs.append(Proc(tmp_path, name, argv, env))
        codes = [p.wait(timeout=120) for p in procs]
        assert codes == [0, 0, 0], [p.stderr() for p in procs]
        # one process-wide rename of a process with two vehicles: refused, one line
        same = subprocess.run(
            [str(VENV_BIN / "vehicle_node"), "--vehicle-ids", "1,2", "--ros-args", "-r", "__node:=car"]
            + ["-p", f"scenario_file:={scenario}"],
            capture_output=True,
            text=True,
            timeout=60,
            env={**os.environ, **env},
        )
    assert same.returncode == 2
    assert same.stderr.strip() == (
        "vehicle_node: error: --vehicle-ids 1,2 with -r __node:=car: every node of the process would be "
        "named car; rename each node on its own (-r vehicle_1:__node:=NAME) or run one vehicle per process"
    )
    t = topics(out)
    assert {"/hand/world/states", "/hand/vehicle_1/cmd", "/hand/vehicle_3/position"} <= t
    run = assert_twin(out, overrides)
    assert run.namespace == "/hand" and not [e for e in run.events if e["category"] == 2]  # no FAULT


@pytest.mark.parametrize("prog", ["world_node", "vehicle_node"])
def test_use_sim_time_other_than_true_is_refused_in_lockstep(tmp_path, prog):
    extra = ["-p", "vehicle_id:=1"] if prog == "vehicle_node" else []
    with domain.acquire() as lease:
        proc = subprocess.run(
            [str(VENV_BIN / prog), "--ros-args", "-p", f"scenario_file:={RING}", "-p", "use_sim_time:=false", *extra],
            capture_output=True,
            text=True,
            timeout=60,
            env={**os.environ, "ROS_DOMAIN_ID": str(lease.domain_id), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"},
        )
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip() == (
        f"{prog}: error: parameter use_sim_time = False: a lockstep run is in sim time only (give true or leave it out)"
    )


class ParamClient:
    """A ``ros2 param``-like client: rclpy's parameter services of a remote node, in a context of its own."""

    def __init__(self, domain_id: int):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node("param_client", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def call(self, node: str, service: str, request, timeout: float = 30.0):
        from rcl_interfaces import srv

        srv_type = getattr(srv, type(request).__name__.removesuffix("_Request"))
        client = self.node.create_client(srv_type, f"{node}/{service}")
        try:
            assert client.wait_for_service(timeout_sec=timeout), f"no {node}/{service}"
            future = client.call_async(request)
            self.executor.spin_until_future_complete(future, timeout_sec=timeout)
            assert future.done(), f"{node}/{service}: no answer"
            return future.result()
        finally:
            self.node.destroy_client(client)

    def set(self, node: str, name: str, value):
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter

        return self.call(
            node, "set_parameters", SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
        ).results[0]

    def get(self, node: str, name: str):
        from rcl_interfaces.srv import GetParameters

        return self.call(node, "get_parameters", GetParameters.Request(names=[name])).values[0]

    def describe(self, node: str, name: str):
        from rcl_interfaces.srv import DescribeParameters

        return self.call(node, "describe_parameters", DescribeParameters.Request(names=[name])).descriptors[0]

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()


def test_parameter_ranges_read_only_and_a_step_timeout_set_while_the_run_waits(tmp_path, procs):
    """Through the nodes' own parameter services: an out-of-range or read-only set is refused and
    changes nothing; a step_timeout set before step 0 is the one the world then applies."""
    overrides = ["vehicles.count=2", "road.length=44", "simulation.duration=2"]
    scenario = tmp_path / "s.yaml"
    scenario.write_text(dump(load_scenario(RING, overrides)))
    out = tmp_path / "bag"
    with domain.acquire() as lease:
        env = {"ROS_DOMAIN_ID": str(lease.domain_id)}
        world = Proc(
            tmp_path,
            "world",
            [VENV_BIN / "world_node", "--ros-args", "-p", f"scenario_file:={scenario}", "-p", f"bag_dir:={out}"]
            + ["-p", "start_hold:=3.0"],
            env,
        )
        procs.append(world)
        client = ParamClient(lease.domain_id)
        try:
            d = client.describe("/world", "step_timeout")
            assert not d.read_only and [(r.from_value, r.to_value) for r in d.floating_point_range] == [(0.001, 3600.0)]
            assert [(r.from_value, r.to_value) for r in client.describe("/world", "observers").integer_range] == [
                (0, 64)
            ]
            refused = client.set("/world", "step_timeout", -3.0)
            assert not refused.successful and "out of range" in refused.reason, refused.reason
            assert client.get("/world", "step_timeout").double_value == 5.0
            for name, value in (("graph_timeout", 10.0), ("progress", False), ("publish_clock", False)):
                got = client.set("/world", name, value)
                assert not got.successful and "read-only" in got.reason, (name, got.reason)
            assert client.set("/world", "step_timeout", 0.5).successful
            assert client.get("/world", "step_timeout").double_value == 0.5
            v1 = Proc(
                tmp_path,
                "v1",
                [VENV_BIN / "vehicle_node", "--ros-args", "-p", "vehicle_id:=1", "-p", f"scenario_file:={scenario}"],
                env,
            )
            v2 = Proc(
                tmp_path,
                "v2",
                [VENV_BIN / "vehicle_node", "--ros-args", "-p", "vehicle_id:=2", "-p", f"scenario_file:={scenario}"],
                env,
            )
            procs += [v1, v2]
            vid = client.describe("/vehicle_1", "vehicle_id")
            assert vid.read_only and [(r.from_value, r.to_value) for r in vid.integer_range] == [(1, 1000)]
            assert not client.set("/vehicle_1", "vehicle_id", 2).successful
        finally:
            client.close()
        # the graph is complete and the world holds 3 s: vehicle 1 stops answering before step 0
        deadline = time.monotonic() + 60
        while "graph complete" not in world.stderr():
            assert world.proc.poll() is None and time.monotonic() < deadline, world.stderr()
            time.sleep(0.05)
        os.kill(v1.proc.pid, signal.SIGSTOP)
        try:
            assert world.wait(timeout=120) == 3, world.stderr()  # finished with faults
        finally:
            os.kill(v1.proc.pid, signal.SIGCONT)
    (timeout,) = [e for e in bag.read_run(out).events if e["kind"] == "step_timeout"]
    assert (timeout["vehicle_id"], timeout["step"]) == (1, 0)
    assert timeout["detail"] == "vehicle 1 sent no command for step 0 within 0.5 s"


@pytest.mark.parametrize(
    "flag,value,message",
    [
        ("--step-timeout", "0.0001", "--step-timeout 0.0001: must be in 0.001..3600.0"),
        ("--step-timeout", "3601", "--step-timeout 3601.0: must be in 0.001..3600.0"),
        ("--hold-start", "4000", "--hold-start 4000.0: must be in 0.0..3600.0"),
        ("--wait-observers", "65", "--wait-observers 65: must be in 0..64"),
    ],
)
def test_launcher_options_outside_the_parameter_ranges_are_refused_before_out(tmp_path, flag, value, message):
    out = tmp_path / "bag"
    proc = platoon_cli("run", str(RING), flag, value, "--out", str(out))
    assert proc.returncode == 2 and proc.stderr.strip() == f"platoon run: error: {message}", proc.stderr
    assert not out.exists()


def test_an_exported_domain_is_honoured_and_domain_id_wins(tmp_path):
    """The exported ROS_DOMAIN_ID is the run's domain; --domain-id, when given, wins over it."""
    small = ["vehicles.count=2", "road.length=44", "simulation.duration=1"]
    with domain.acquire(namespace="/holder") as held, domain.acquire(namespace="/holder") as other:
        env = {"ROS_DOMAIN_ID": str(held.domain_id)}
        first = platoon_cli("run", str(RING), *sets(small), "--namespace", "e", "--out", str(tmp_path / "a"), env=env)
        assert first.returncode == 0, first.stderr
        assert f"ROS_DOMAIN_ID={held.domain_id})" in first.stdout, first.stdout
        argv = ["run", str(RING), *sets(small), "--namespace", "e", "--domain-id", str(other.domain_id)]
        second = platoon_cli(*argv, "--out", str(tmp_path / "b"), env=env)
        assert second.returncode == 0, second.stderr
        assert f"ROS_DOMAIN_ID={other.domain_id})" in second.stdout, second.stdout
    assert held.domain_id != other.domain_id
    for out in ("a", "b"):
        assert_twin(tmp_path / out, small)
