"""`platoon host`: the request checks (the request comes from the network), and the agent itself
as a real process on a real ROS service: refusals are one line and counted, nothing crashes, and
the children die when the requester vanishes or the agent is stopped (checked by pid)."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import time
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path

import pytest
from conftest import CONFIG, VENV_BIN, platoon_cli
from hypothesis import given, settings
from hypothesis import strategies as st

from platoon_ros.ros import host_protocol as proto
from platoon_ros.ros.host_agent import Agent

SCENARIO = "name: x\nvehicles: {count: 4}\n"
BOMB = "a0: &a0 [x, x, x, x, x, x, x, x, x, x]\n" + "".join(
    f"a{k}: &a{k} [{', '.join([f'*a{k - 1}'] * 10)}]\n" for k in range(1, 6)
)


def spawn(**changes) -> str:
    req = {"op": "spawn", "id": "s1", "run": "r1", "vehicle_ids": [1, 2], "namespace": "/", "scenario": SCENARIO}
    req.update(changes)
    return json.dumps({k: v for k, v in req.items() if v is not ...})


@pytest.mark.parametrize(
    "text, says",
    [
        (None, "not a string"),
        ("x" * (proto.MAX_REQUEST_CHARS + 1), "over the limit"),
        ("{op: spawn", "not JSON"),
        ("[" * 100_000, "not JSON"),  # nesting past the parser's recursion limit
        ("[1, 2]", "not a JSON object"),
        (json.dumps({"op": "exec", "run": "r1"}), "op 'exec'"),
        (spawn(argv=["/bin/sh", "-c", "id"]), "unknown key(s) ['argv']"),
        (spawn(program="python"), "unknown key(s) ['program']"),
        (spawn(scenario=...), "missing key(s) ['scenario']"),
        (spawn(run="../../etc"), "run '../../etc'"),
        (spawn(run=""), "run ''"),
        (spawn(run=".."), "run '..'"),
        (spawn(run="."), "run '.'"),
        (spawn(vehicle_ids=[0]), "vehicle_ids [0]"),
        (spawn(vehicle_ids=[True]), "vehicle_ids [True]"),
        (spawn(vehicle_ids=["1"]), "vehicle_ids ['1']"),
        (spawn(vehicle_ids=[1, 1]), "distinct"),
        (spawn(vehicle_ids=[]), "non-empty"),
        (spawn(vehicle_ids=[10**400]), "vehicle_ids"),
        (spawn(namespace="bad ns; rm -rf /"), "namespace"),
        (spawn(namespace=7), "namespace 7"),
        (spawn(scenario="- a\n- b\n"), "not a YAML mapping"),
        (spawn(scenario=""), "scenario: must be"),
        (spawn(scenario=BOMB), "scenario"),  # a million nodes through aliases
        (spawn(scenario="x" * proto.MAX_SCENARIO_CHARS + "x"), "scenario: must be"),
        (json.dumps({"op": "kill", "id": "k", "run": "r1", "pid": 0}), "pid 0"),
        (json.dumps({"op": "kill", "id": "k", "run": "r1", "pid": True}), "pid True"),
        (json.dumps({"op": "kill", "id": "k", "run": "r1", "pid": "1"}), "pid '1'"),
        (json.dumps({"op": "kill", "id": "k", "run": "r1", "pid": (1 << 22) + 1}), "pid"),
        (json.dumps({"op": "kill", "id": "k", "run": "r1"}), "missing key(s) ['pid']"),
        (spawn(id=...), "missing key(s) ['id']"),
        (spawn(id=""), "id ''"),
        (spawn(id=7), "id 7"),
        (spawn(id="a/b"), "id 'a/b'"),
        (spawn(id="x" * 65), "id 'xxx"),
        (json.dumps({"op": "ping", "id": "p", "run": "r1"}), "unknown key(s) ['run']"),
    ],
)
def test_a_malformed_or_forbidden_request_is_refused_with_one_line(text, says):
    with pytest.raises(proto.Refused) as err:
        proto.parse(text)
    assert says in str(err.value) and "\n" not in str(err.value) and len(str(err.value)) < 400


def test_a_good_request_is_parsed_exactly():
    req = proto.parse(spawn(namespace="p1", vehicle_ids=[3, 1]))
    assert req == proto.Request("spawn", "r1", (3, 1), "/p1", SCENARIO, id="s1")
    kill = proto.parse('{"op": "kill", "id": "a:1", "run": "r1", "pid": 4194304}')
    assert kill == proto.Request("kill", "r1", pid=4194304, id="a:1")
    assert proto.parse('{"op": "stop", "id": "9", "run": "a.b-c_1"}') == proto.Request("stop", "a.b-c_1", id="9")
    assert proto.parse('{"op": "ping", "id": "p-2"}') == proto.Request("ping", "", id="p-2")
    # the cache's key, also of a request that is refused; none without a valid id
    assert proto.request_id(spawn(vehicle_ids=[0])) == "s1"
    assert [proto.request_id(t) for t in (None, "{", "[1]", spawn(id=7), spawn(id=...))] == [None] * 5


@settings(max_examples=300, deadline=None)
@given(st.one_of(st.text(max_size=300), st.binary(max_size=50).map(lambda b: b.decode("latin-1")), st.none()))
def test_any_text_is_answered_and_counted_never_raised(tmp_path_factory, text):
    agent = Agent("fuzz", [], {})
    try:
        answer = agent.handle(text)
        assert answer["ok"] is False and "\n" not in answer["error"]
        assert agent.refused == 1 and agent.runs == {}
    finally:
        agent.close()


def test_host_names_and_hosts_files_are_checked(tmp_path):
    from platoon_ros.ros import hosts

    assert hosts.parse_hosts("a, b2") == ["a", "b2"]
    for bad in ("a,a", "", "a,1x", "a;b"):
        with pytest.raises(hosts.HostsError):
            hosts.parse_hosts(bad)
    f = tmp_path / "hosts.yaml"
    f.write_text("car1: [1, 2, 3]\ncar2: [4]\n")
    assert hosts.read_hosts_file(str(f), 4) == {"car1": [1, 2, 3], "car2": [4]}
    assert hosts.place([[1, 2], [3, 4]], {"car1": [1, 2, 3], "car2": [4]}) == [
        ("car1", [1, 2]),
        ("car1", [3]),
        ("car2", [4]),
    ]
    assert hosts.place([[1], [2], [3]], ["a", "b"]) == [("a", [1]), ("b", [2]), ("a", [3])]
    for text in ("car1: [1, 2]\n", "car1: [1, 2, 3, 4, 4]\n", "car1: [1, 2, 3, 5]\n", "- car1\n", "car 1: [1,2,3,4]\n"):
        f.write_text(text)
        with pytest.raises(hosts.HostsError):
            hosts.read_hosts_file(str(f), 4)


def test_run_refuses_bad_host_options_with_one_line_and_status_2(tmp_path):
    scenario = str(CONFIG / "ring_povm.yaml")
    for extra, says in (
        (["--hosts", "a,a"], "--hosts"),
        (["--hosts", "a", "--supervise"], "--supervise"),
        (["--launch-prefix", "ip 'netns"], "--launch-prefix"),
        (["--hosts-file", str(tmp_path / "none.yaml")], "--hosts-file"),
    ):
        r = platoon_cli("run", scenario, "--out", str(tmp_path / "bag"), *extra)
        assert r.returncode == 2, (extra, r.stderr)
        assert says in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
        assert not (tmp_path / "bag").exists()
    r = platoon_cli("host", "--name", "9x")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr


# --- the agent as a process, on a real ROS service on loopback -----------------------------


@pytest.fixture
def lease():
    from platoon_ros.ros import domain

    with domain.acquire() as held:
        yield held


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return "State:\tZ" not in Path(f"/proc/{pid}/status").read_text()


def await_true(condition, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, what
        time.sleep(0.05)


@contextmanager
def host_agent(env: dict, log: Path, name: str, *extra: str) -> Iterator[subprocess.Popen]:
    """``platoon host --name NAME EXTRA`` in a session of its own, its output in ``log``; on the way
    out (on failure too) stopped by SIGTERM to its process group (it stops its children); one that
    has not exited 30 s later is killed and fails the test."""
    p = subprocess.Popen(
        [str(VENV_BIN / "platoon"), "host", "--name", name, *extra],
        env=env,
        stdin=subprocess.DEVNULL,
        stdout=log.open("w"),
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    try:
        yield p
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGTERM)
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
                raise AssertionError(f"platoon host {name} did not stop within 30 s of SIGTERM") from None


@pytest.fixture
def agent_proc(lease, tmp_path):
    from platoon_ros.ros import domain

    env = domain.ros_environment(lease.domain_id)
    log = tmp_path / "agent.log"
    with host_agent(env, log, "t1", "--lease", "2") as p:
        yield p, log, env


def raw_call(remote, names: list[str], host: str = "t1") -> dict:
    """One request sent once (some have no id to resend under): after ``wait_ready``, whose ping
    was answered, the agent's answers reach this client."""
    req = remote.srv_type.Request()
    req.names = names
    future = remote._client(host).call_async(req)
    remote.executor.spin_until_future_complete(future, timeout_sec=20)
    assert future.done(), "the agent did not answer"
    return remote._answer(future)


def test_the_agent_refuses_bad_requests_counts_them_and_kills_its_children(agent_proc):
    from platoon_ros.ros.hosts import RemoteVehicles
    from platoon_ros.scenario import dump, load_scenario

    p, log, env = agent_proc
    remote = RemoteVehicles(env, "run1")
    try:
        remote.wait_ready(["t1"])
        bad = [
            ["{not json"],
            [json.dumps({"op": "spawn", "run": "run1", "argv": ["/bin/sh"]})],
            ["a", "b"],  # not exactly one string
            [spawn(run="run1", vehicle_ids=[-1])],
            [json.dumps({"op": "status", "id": "b5", "run": "nope"})],
        ]
        for n, names in enumerate(bad, 1):
            answer = raw_call(remote, names)
            assert answer["ok"] is False and "\n" not in answer["error"], answer
        refusals = [line for line in log.read_text().splitlines() if "refused a request" in line]
        assert len(refusals) == len(bad) and f"({len(bad)} so far)" in refusals[-1], refusals
        assert p.poll() is None
        # a good spawn still works: a real vehicle process, of a real scenario
        text = dump(load_scenario(CONFIG / "ring_povm.yaml", ["vehicles.count=2", "road.length=44"]))
        first = remote.spawn("t1", [1, 2], "/", text)
        assert alive(first)
        assert raw_call(remote, [json.dumps({"op": "status", "id": "st1", "run": "run1"})]) == {
            "ok": True,
            "processes": {str(first): None},
        }
        # kill takes only a pid the run's own: not the agent itself, not this test
        for pid in (p.pid, os.getpid()):
            answer = raw_call(remote, [json.dumps({"op": "kill", "id": f"k{pid}", "run": "run1", "pid": pid})])
            assert answer["ok"] is False and f"pid {pid} is not one of its processes" in answer["error"], answer
        assert alive(first) and p.poll() is None
        # the requester vanishes (no status for the 2 s lease): the agent stops the child
        await_true(lambda: "not heard for 2 s" in log.read_text(), 20, "the agent did not end the lease")
        # the vehicle node exits 0 on the SIGTERM it is sent
        assert f"run run1 stopped (its requester was not heard for 2 s): exit statuses {{{first}: 0}}" in (
            log.read_text()
        )
        assert not alive(first)
        # the agent stopped by SIGTERM: its child goes with it, and it exits 0
        remote2 = RemoteVehicles(env, "run2")
        try:
            remote2.wait_ready(["t1"])
            second = remote2.spawn("t1", [1, 2], "/", text)
            assert alive(second)
        finally:
            remote2.close()
    finally:
        remote.close()
    os.kill(p.pid, signal.SIGTERM)
    assert p.wait(timeout=30) == 0
    assert not alive(second)


def children(pid: int) -> list[int]:
    """Live processes whose parent is ``pid`` (read from /proc: an independent count)."""
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            fields = stat.rsplit(")", 1)[1].split()
            if int(fields[1]) == pid and fields[0] != "Z":
                out.append(int(d.name))
    return out


def test_a_repeated_request_id_is_done_once_and_a_first_request_sent_before_matching_is_answered(lease, tmp_path):
    """The ROS 2 service race: an answer can be lost while the service has not matched the
    client's response reader. The client resends (same id) until answered, the agent answers a
    repeated id from its cache: one process per spawn, however many copies arrived."""
    from platoon_ros.ros import domain
    from platoon_ros.ros.hosts import RemoteVehicles
    from platoon_ros.scenario import dump, load_scenario

    env = domain.ros_environment(lease.domain_id)
    log = tmp_path / "agent.log"
    text = dump(load_scenario(CONFIG / "ring_povm.yaml", ["vehicles.count=3", "road.length=66"]))
    with host_agent(env, log, "t4") as p:
        remote = RemoteVehicles(env, "run1")
        other = None
        try:
            # no wait_ready: the first copy goes out before this client has matched the service
            first = remote.spawn("t4", [1], "/", text)
            assert children(p.pid) == [first]
            # a requester whose answer was lost: the same id again, from a client of its own
            names = [spawn(id="dup-1", run="run1", vehicle_ids=[2, 3], scenario=text)]
            answer = raw_call(remote, names, "t4")
            assert answer["ok"] is True and type(answer["pid"]) is int, answer
            other = RemoteVehicles(env, "run1")
            other.wait_ready(["t4"])
            assert raw_call(other, names, "t4") == answer
            assert sorted(children(p.pid)) == sorted([first, answer["pid"]])
            started = [line for line in log.read_text().splitlines() if " started as pid " in line]
            assert len(started) == 2, started
            assert "answered a repeated request dup-1 from the cache" in log.read_text()
            # a new id is a new request: the same vehicles again are refused, nothing started
            again = raw_call(other, [spawn(id="dup-2", run="run1", vehicle_ids=[2, 3], scenario=text)], "t4")
            assert again["ok"] is False and "already started" in again["error"], again
            assert len(children(p.pid)) == 2
        finally:
            remote.close()
            if other is not None:
                other.close()


@pytest.mark.slow  # a ROS run with an agent: about 20 s
def test_a_remote_vehicle_process_that_fails_fails_the_run_with_its_host_named(tmp_path):
    """The agent's own --launch-prefix wraps what it starts: here `sh -c 'exit 3'`, so each vehicle
    process "fails" at once with status 3. The run (on loopback) ends at once: exit 1, one line that
    names the vehicles, the pid and the host; the bag is finalized by the world."""
    from platoon_ros.ros import domain

    with domain.acquire(namespace="/host_agent_test") as held:  # shared with the run's namespace
        env = domain.ros_environment(held.domain_id)
        log = tmp_path / "agent.log"
        with host_agent(env, log, "t2", "--launch-prefix", "sh -c 'exit 3'") as agent:
            r = platoon_cli(
                "run",
                str(CONFIG / "ring_povm.yaml"),
                "--duration",
                "1",
                "--out",
                str(tmp_path / "bag"),
                "--hosts",
                "t2",
                "--vehicles-per-process",
                "6",
                "--domain-id",
                str(held.domain_id),
                "--namespace",
                "p",
                timeout=120,
                env=env,
            )
            assert r.returncode == 1, r.stderr
            fail = [line for line in r.stderr.splitlines() if "exited with status 3 during the run" in line]
            assert fail and "on host t2)" in fail[0] and "vehicle(s) [1, 2, 3, 4, 5, 6]" in fail[0] + r.stderr, r.stderr
            assert (tmp_path / "bag" / "metadata.yaml").exists()
            await_true(lambda: "exit statuses" in log.read_text(), 30, "the agent did not report the stop")
            assert "exit statuses {" in log.read_text() and ": 3" in log.read_text()
            assert agent.poll() is None


@pytest.mark.slow  # a ROS run with an agent: about 20 s
def test_ctrl_c_to_a_run_with_hosts_stops_every_remote_process_and_finalizes_the_bag(tmp_path):
    """SIGINT to `platoon run --hosts` mid-run: exit 130, the bag finalized, the agent told to stop
    the run, and every vehicle process it started gone (by pid); the agent serves on."""
    from platoon_ros import bag
    from platoon_ros.ros import domain

    with ExitStack() as stack:  # the lease is released last, after the agent has stopped
        held = stack.enter_context(domain.acquire(namespace="/host_agent_test"))
        env = domain.ros_environment(held.domain_id)
        log = tmp_path / "agent.log"
        agent = stack.enter_context(host_agent(env, log, "t3"))
        err = tmp_path / "run.err"
        argv = [str(VENV_BIN / "platoon"), "run", str(CONFIG / "ring_povm.yaml"), "--duration", "600"]
        argv += ["--out", str(tmp_path / "bag"), "--hosts", "t3", "--vehicles-per-process", "6"]
        argv += ["--domain-id", str(held.domain_id), "--namespace", "q"]
        run = subprocess.Popen(argv, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=err.open("w"))
        try:
            stepping = re.compile(r"\[world\] t = .* step [1-9]")  # a progress line past step 0
            await_true(lambda: stepping.search(err.read_text()) or run.poll() is not None, 120, "no step")
            assert run.poll() is None, err.read_text()
            pids = [int(line.rsplit(" ", 1)[1]) for line in log.read_text().splitlines() if "started as pid" in line]
            assert len(pids) == 2 and all(alive(p) for p in pids)
            run.send_signal(signal.SIGINT)
            assert run.wait(timeout=60) == 130, err.read_text()
            assert not [p for p in pids if alive(p)]
            assert "stopped (asked)" in log.read_text()
            recorded = bag.read_run(tmp_path / "bag")
            assert recorded.complete and len(recorded.step) >= 1
            assert agent.poll() is None
        finally:
            if run.poll() is None:
                run.kill()
                run.wait()


@pytest.mark.slow  # a ROS run of six remote vehicle processes: about 25 s
def test_a_kill_vehicle_fault_of_a_remote_vehicle_is_carried_out_by_its_agent(tmp_path):
    """kill_vehicle of vehicle 5, which runs on agent t5: the world asks t5 to SIGKILL that process
    (by the pid t5 reported starting it), t5 reaps it (exit -9) before the step is published, and the
    brake policy answers for it from the fault's step on, bit for bit as the engine has it; exit 3."""
    from platoon_ros import bag, codec, engine
    from platoon_ros.ros import domain
    from platoon_ros.scenario import load_scenario

    overrides = [
        "vehicles.count=6",
        "road.length=132",
        "simulation.duration=4",
        "safety.timeout_policy=brake",
        "faults=[{kind: kill_vehicle, time: 1.5, vehicle: 5}]",
    ]
    with ExitStack() as stack:  # the lease is released last, after the agent has stopped
        held = stack.enter_context(domain.acquire(namespace="/host_agent_test"))
        env = domain.ros_environment(held.domain_id)
        log = tmp_path / "agent.log"
        agent = stack.enter_context(host_agent(env, log, "t5"))
        sets = [a for o in overrides for a in ("--set", o)]
        r = platoon_cli(
            "run",
            str(CONFIG / "ring_povm.yaml"),
            *sets,
            "--out",
            str(tmp_path / "bag"),
            "--hosts",
            "t5",
            "--time-mode",
            "lockstep",
            "--domain-id",
            str(held.domain_id),
            "--namespace",
            "k",
            timeout=180,
            env=env,
        )
        assert r.returncode == 3, r.stderr
        assert "faults: kill_vehicle x1; reactions: timeout_policy x1; dead vehicle(s) [5]" in r.stdout
        started = {}
        for line in log.read_text().splitlines():
            if " started as pid " in line:
                started[line.split("vehicle(s) [", 1)[1].split("]", 1)[0]] = int(line.rsplit(" ", 1)[1])
        assert sorted(started) == ["1", "2", "3", "4", "5", "6"]
        doomed = started["5"]
        assert f"(pid {doomed}) killed on request: -9" in log.read_text()
        assert not alive(doomed) and not [p for p in started.values() if alive(p)]
        rec = bag.read_run(tmp_path / "bag")
        (policy,) = [e for e in rec.events if e["kind"] == "timeout_policy"]
        assert policy["step"] == 15 and policy["vehicle_id"] == 5
        assert f"process {doomed} on host t5 killed by its agent (exit status -9)" in policy["detail"]
        ref = engine.simulate(load_scenario(CONFIG / "ring_povm.yaml", overrides))
        for name in ("position", "velocity", "acceleration"):
            assert getattr(rec, name).tobytes() == getattr(ref, name)[:, 0].tobytes(), name
        steps = [codec.decode_command(d)[2] for _t, d in bag.read_topic(tmp_path / "bag", "/k/vehicle_5/cmd")]
        assert max(steps) == 14  # it never answered the kill step
        assert agent.poll() is None


@pytest.mark.slow  # a ROS run with two agents, one killed: about 40 s
def test_an_agent_killed_mid_run_takes_its_children_and_the_run_ends_under_the_fault_policy(tmp_path):
    """On loopback (test_multihost.py does it across network namespaces): SIGKILL to agent t9 mid-run.
    Its vehicle process dies with it (parent-death signal, checked by pid while the run goes on), the
    launcher reports the host vanished, the world's step timeout applies the hold policy to vehicles
    4..6, the run ends with exit status 3, and t8's process is gone afterwards while t8 serves on."""
    from platoon_ros.ros import domain

    hosts_file = tmp_path / "hosts.yaml"
    hosts_file.write_text("t8: [1, 2, 3]\nt9: [4, 5, 6]\n")
    with ExitStack() as stack:  # the lease is released last, after the agents have stopped
        held = stack.enter_context(domain.acquire(namespace="/host_agent_test"))
        env = domain.ros_environment(held.domain_id)
        agents, logs = {}, {}
        for name in ("t8", "t9"):
            logs[name] = tmp_path / f"{name}.log"
            agents[name] = stack.enter_context(host_agent(env, logs[name], name))
        err = tmp_path / "run.err"
        argv = [str(VENV_BIN / "platoon"), "run", str(CONFIG / "ring_povm.yaml"), "--out", str(tmp_path / "bag")]
        argv += ["--set", "vehicles.count=6", "--set", "road.length=132", "--duration", "200"]  # ~15 s of steps
        argv += ["--hosts-file", str(hosts_file), "--vehicles-per-process", "3", "--step-timeout", "2"]
        argv += ["--time-mode", "lockstep", "--domain-id", str(held.domain_id), "--namespace", "v"]
        run = subprocess.Popen(
            argv, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=err.open("w"), text=True
        )

        def started(name: str) -> list[int]:
            lines = logs[name].read_text().splitlines()
            return [int(line.rsplit(" ", 1)[1]) for line in lines if "started as pid" in line]

        try:
            stepping = re.compile(r"\[world\] t = .* step [1-9]")
            await_true(lambda: stepping.search(err.read_text()) or run.poll() is not None, 120, "no step")
            assert run.poll() is None, err.read_text()
            (doomed,), (kept,) = started("t9"), started("t8")
            os.kill(agents["t9"].pid, signal.SIGKILL)
            await_true(lambda: not alive(doomed), 10, "the killed agent's child outlived it")
            assert run.poll() is None  # its death is the parent-death signal's, not the run's end
            out, _ = run.communicate(timeout=120)
            text = err.read_text()
            assert run.returncode == 3, (out, text[-3000:])
            assert "[launcher] host t9 vanished" in text and "vehicle(s) [4, 5, 6] fall under the fault policy" in text
            assert "dead vehicle(s) [4, 5, 6]" in out, out
            assert not alive(kept) and agents["t8"].poll() is None
        finally:
            if run.poll() is None:
                run.kill()
                run.wait()


def test_remote_clients_leave_the_process_environment_as_they_found_it(lease):
    """The launcher's agent clients set the DDS variables only while their context starts: two of
    them, closed in the order they were opened (not nested), leave os.environ unchanged (seen: the
    second restored the first's ROS_DOMAIN_ID, and every later run of the test process took it)."""
    from platoon_ros.ros import domain
    from platoon_ros.ros.hosts import DDS_KEYS, RemoteVehicles

    before = {key: os.environ.get(key) for key in DDS_KEYS}
    env = domain.ros_environment(lease.domain_id)
    opened = [RemoteVehicles(env, "run1")]
    try:
        assert {key: os.environ.get(key) for key in DDS_KEYS} == before  # not while it runs either
        opened.append(RemoteVehicles(env, "run2"))
        assert {key: os.environ.get(key) for key in DDS_KEYS} == before
    finally:
        for remote in opened:  # first opened, first closed
            remote.close()
    assert {key: os.environ.get(key) for key in DDS_KEYS} == before
    assert before["ROS_DOMAIN_ID"] != str(lease.domain_id)
