"""Multi-host: DDS between Linux network namespaces on a private test subnet.

Each "host" is a namespace whose only interfaces are loopback and a veth on a bridge that
lives in another namespace (``test/netns.py``). Discovery is ``SUBNET`` and Fast DDS is
limited to UDPv4 (no shared memory, which would bypass the network), so every message
crosses a veth. Nothing is sent on the machine's own interfaces: the namespaces have no
route to them. Everything created is removed, also on failure.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import netns
import pytest
import yaml
from conftest import CONFIG, VENV_BIN

PY = sys.executable


@pytest.fixture(scope="module")
def can_netns():
    try:
        netns.probe()
    except netns.Unavailable as err:
        pytest.skip(f"network namespaces not available here: {err}")


@pytest.fixture
def lab(can_netns):
    made = []

    def make(hosts: int, isolated: int = 0) -> netns.Lab:
        lb = netns.Lab(hosts, isolated)
        made.append(lb)
        return lb

    try:
        yield make
    finally:
        for lb in made:
            lb.close()
        left = {ns for ns in netns.namespaces() for lb in made if ns.startswith(lb.tag)}
        assert not left, f"namespaces left behind: {sorted(left)}"


def dds_env(domain_id: int) -> dict:
    env = dict(os.environ)
    env.update(
        ROS_DOMAIN_ID=str(domain_id),
        ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET",
        FASTDDS_BUILTIN_TRANSPORTS="UDPv4",
        PLATOON_PARENT_PID=str(os.getpid()),
    )
    env.pop("ROS_STATIC_PEERS", None)
    return env


class Procs:
    """Processes started in namespaces; all stopped (by pid, their own process group) on close."""

    def __init__(self):
        self.procs: list[subprocess.Popen] = []

    def start(self, lab: netns.Lab, ns: str, argv: list[str], env: dict, **kw) -> subprocess.Popen:
        opts = dict(stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
        opts.update(kw)
        p = subprocess.Popen([*lab.prefix(ns), *argv], env=env, stdin=subprocess.DEVNULL, **opts)
        self.procs.append(p)
        return p

    def close(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        deadline = time.monotonic() + 10
        for p in self.procs:
            try:
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()


@pytest.fixture
def procs():
    ps = Procs()
    try:
        yield ps
    finally:
        ps.close()


TALKER = textwrap.dedent("""
    import sys, time, rclpy
    from std_msgs.msg import String
    rclpy.init()
    node = rclpy.create_node("talker")
    pub = node.create_publisher(String, "/chatter", 10)
    end = time.monotonic() + float(sys.argv[1])
    n = 0
    while time.monotonic() < end:
        pub.publish(String(data=f"hello {n}"))
        n += 1
        time.sleep(0.05)
    print(n, flush=True)
""")

LISTENER = textwrap.dedent("""
    import sys, time, rclpy
    from std_msgs.msg import String
    rclpy.init()
    node = rclpy.create_node("listener")
    got = []
    node.create_subscription(String, "/chatter", lambda m: got.append(m.data), 10)
    end = time.monotonic() + float(sys.argv[1])
    while time.monotonic() < end and len(got) < int(sys.argv[2]):
        rclpy.spin_once(node, timeout_sec=0.1)
    print(len(got), got[0] if got else "-", flush=True)
""")


@pytest.fixture
def lease():
    """A ROS domain leased for the whole test (the allocator's lock, released at teardown)."""
    from platoon_ros.ros import domain

    with domain.acquire() as held:
        yield held


def test_talker_and_listener_on_two_hosts(lease, lab, procs, tmp_path):  # lease first: released last
    lb = lab(hosts=2, isolated=1)
    env = dds_env(lease.domain_id)
    talker = procs.start(lb, lb.hosts[0], [PY, "-c", TALKER, "25"], env)
    listener = procs.start(lb, lb.hosts[1], [PY, "-c", LISTENER, "25", "5"], env)
    # the control: same domain, same machine, no link to the bridge -> must hear nothing
    deaf = procs.start(lb, lb.isolated[0], [PY, "-c", LISTENER, "6", "1"], env)
    out, err = listener.communicate(timeout=60)
    assert listener.returncode == 0, err
    count, first = out.split()[:2]
    assert int(count) >= 5 and first.startswith("hello"), out
    d_out, d_err = deaf.communicate(timeout=60)
    assert deaf.returncode == 0, d_err
    assert d_out.split()[0] == "0", f"a namespace without a link received messages: {d_out}"
    # and the messages did cross the veth
    assert lb.tx_bytes(lb.hosts[0]) > 0 and lb.tx_bytes(lb.hosts[1]) > 0
    os.killpg(talker.pid, signal.SIGTERM)


# --- the platoon run from one command: `platoon host` on each host, `platoon run --hosts` ----------

PLATOON = str(VENV_BIN / "platoon")
NS = "mh"  # the run's namespace: the test's lease shares the domain with it (below)


@pytest.fixture
def shared_lease():
    """A fresh ROS domain, held for the whole test, shared with a run under a namespace: the
    agents need the domain before ``platoon run --domain-id`` locks it for /NS."""
    from platoon_ros.ros import domain

    with domain.acquire(namespace="/multihost_test") as held:
        yield held


class Agents:
    """``platoon host --name hostK`` in each of the lab's hosts 1..n-2; their pids from their logs."""

    def __init__(self, lb: netns.Lab, procs: Procs, env: dict, tmp: Path):
        self.names, self.procs, self.logs = [], {}, {}
        for k, ns in enumerate(lb.hosts[1:-1], 1):
            name = f"host{k}"
            log = tmp / f"{name}.log"
            self.logs[name] = log
            self.procs[name] = procs.start(
                lb, ns, [PLATOON, "host", "--name", name], env, stdout=log.open("w"), stderr=subprocess.STDOUT
            )
            self.names.append(name)

    def started(self, name: str) -> dict[int, list[int]]:
        """{pid: vehicle ids} of the vehicle processes agent ``name`` reported starting."""
        found = {}
        for line in self.logs[name].read_text().splitlines():
            if " started as pid " in line:
                ids = line.split("vehicle(s) ", 1)[1].split("]", 1)[0] + "]"
                found[int(line.rsplit(" ", 1)[1])] = yaml.safe_load(ids)
        return found


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return Path(f"/proc/{pid}").exists() and "State:\tZ" not in Path(f"/proc/{pid}/status").read_text()


def start_run(lb: netns.Lab, procs: Procs, tmp: Path, domain_id: int, overrides: list[str], extra: list[str] = ()):
    """Agents on hosts 1..n-2; ``platoon run --hosts`` on the last host, its world put on host 0
    by ``--launch-prefix 'ip netns exec HOST0'``. Returns (the run, its stderr file, the agents)."""
    env = dds_env(domain_id)
    env.pop("PLATOON_PARENT_PID")  # the agents and the run are started as a user would
    agents = Agents(lb, procs, env, tmp)
    err = tmp / "run.err"
    argv = [PLATOON, "run", str(CONFIG / "ring_povm.yaml"), "--out", str(tmp / "bag"), "--domain-id", str(domain_id)]
    argv += ["--namespace", NS, "--vehicles-per-process", "4", "--hosts", ",".join(agents.names)]
    argv += ["--launch-prefix", " ".join(lb.prefix(lb.hosts[0])), "--time-mode", "lockstep", *extra]
    for o in overrides:
        argv += ["--set", o]
    run = procs.start(lb, lb.hosts[-1], argv, env, stdout=subprocess.PIPE, stderr=err.open("w"))
    return run, err, agents


def run_across_hosts(lb: netns.Lab, procs: Procs, overrides: list[str], tmp_path: Path, domain_id: int):
    """One command: world on host 0, three vehicle processes on the agents of hosts 1 and 2
    (round robin); the run and its engine twin, the twin built from the scenario file and the overrides."""
    from platoon_ros import bag, engine
    from platoon_ros.scenario import load_scenario

    s = load_scenario(CONFIG / "ring_povm.yaml", overrides)
    run, err, agents = start_run(lb, procs, tmp_path, domain_id, overrides, ["--step-timeout", "30"])
    try:
        out, _ = run.communicate(timeout=180)
    except subprocess.TimeoutExpired:
        pytest.fail("the run did not finish within 180 s")
    assert run.returncode == 0, err.read_text()[-3000:]
    placed = {name: sorted(map(sorted, agents.started(name).values())) for name in agents.names}
    assert placed == {"host1": [[1, 2, 3, 4], [9, 10, 11, 12]], "host2": [[5, 6, 7, 8]]}, placed
    for name in agents.names:  # nothing left behind: every vehicle process the agents started is gone
        assert not [pid for pid in agents.started(name) if alive(pid)], name
        assert agents.procs[name].poll() is None  # and the agents serve on
    return bag.read_run(tmp_path / "bag"), engine.simulate(s)


def assert_bits_equal(run, ref) -> None:
    assert run.complete and list(run.step) == list(range(ref.position.shape[0]))
    for name in ("position", "velocity", "acceleration"):
        assert getattr(run, name).tobytes() == getattr(ref, name)[:, 0].tobytes(), name


@pytest.mark.parametrize(
    "overrides",
    [
        ["simulation.duration=3"],
        ["simulation.duration=3", "network.leader.delay=0.3", "model.type=tovm", "model.b=0.4"],
    ],
    ids=["ideal", "leader_delay"],
)
def test_world_and_vehicles_on_separate_hosts_equal_the_engine(shared_lease, lab, procs, tmp_path, overrides):
    lb = lab(hosts=4)
    run, ref = run_across_hosts(lb, procs, overrides, tmp_path, shared_lease.domain_id)
    assert len(run.step) == 31
    assert_bits_equal(run, ref)
    # the broadcasts went over the network: every host sent on its veth; host 0 runs nothing but
    # the world, there by --launch-prefix alone
    assert all(lb.tx_bytes(h) > 0 for h in lb.hosts)
    # about 1 MB from the world's host; without the prefix (the world beside the launcher) it sends
    # only the kernel's own few hundred bytes
    assert lb.tx_bytes(lb.hosts[0]) > 100_000


def test_netem_delay_and_loss_on_every_veth_leave_a_lockstep_run_equal_to_its_twin(shared_lease, lab, procs, tmp_path):
    """Real network delay and packet loss (tc netem on each host's eth0) only slow a lockstep
    run down: reliable DDS resends what is lost and the world waits for every command, so the
    states stay bit for bit the engine's. Skipped, with the kernel's answer, where netem is missing."""
    lb = lab(hosts=4)
    for host in lb.hosts:
        refusal = lb.netem(host, 20.0, 2.0)
        if refusal is not None:
            pytest.skip(f"tc netem not available in this kernel: 'tc qdisc add ... netem' says {refusal!r}")
    run, ref = run_across_hosts(lb, procs, ["simulation.duration=2"], tmp_path, shared_lease.domain_id)
    assert_bits_equal(run, ref)
    for host in lb.hosts:  # the qdisc was in the path: netem itself sent packets
        shown = subprocess.run(
            ["tc", "-n", host, "-s", "qdisc", "show", "dev", "eth0"],
            capture_output=True,
            text=True,
            check=True,
            timeout=30,
        ).stdout
        assert "netem" in shown and "delay 20" in shown, shown
        sent = int(shown.split("Sent ", 1)[1].split()[0])
        assert sent > 0, shown


def test_the_lab_never_touches_the_root_namespace_and_cleans_up_on_failure(can_netns):
    def root_links() -> set[str]:
        out = subprocess.run(["ip", "-o", "link", "show"], capture_output=True, text=True, check=True).stdout
        return {line.split(":")[1].strip().split("@")[0] for line in out.splitlines()}

    before = root_links()
    with pytest.raises(RuntimeError, match="boom"):
        with netns.Lab(hosts=2, isolated=1) as lb:
            tag = lb.tag
            assert len(lb.hosts) == 2 and all(ns in netns.namespaces() for ns in lb.hosts + [lb.bridge])
            # every veth and the bridge live inside the lab's namespaces, none in the root one
            assert not (root_links() - before) & {"eth0", "v1", "v2", "br0"}
            raise RuntimeError("boom")
    assert not {ns for ns in netns.namespaces() if ns.startswith(tag)}


@pytest.mark.slow  # about 35 s: a 600-step run that ends with four vehicles held
def test_a_host_killed_mid_run_falls_under_the_fault_policy_and_leaves_nothing_behind(
    shared_lease, lab, procs, tmp_path
):
    """SIGKILL to host2's agent mid-run: its vehicle processes die with it (parent-death signal),
    the launcher reports the host vanished, the world's step timeout applies the fault policy
    (hold) to vehicles 5..8 from then on, and the run ends with exit status 3 (faults)."""
    lb = lab(hosts=4)
    run, err, agents = start_run(
        lb,
        procs,
        tmp_path,
        shared_lease.domain_id,
        ["simulation.duration=60"],
        ["--step-timeout", "2"],
    )
    deadline = time.monotonic() + 120
    while "[world] graph complete" not in err.read_text():  # the run is about to start its steps
        assert run.poll() is None and time.monotonic() < deadline, err.read_text()[-3000:]
        time.sleep(0.1)
    doomed = agents.started("host2")
    assert sorted(map(sorted, doomed.values())) == [[5, 6, 7, 8]]
    os.kill(agents.procs["host2"].pid, signal.SIGKILL)  # `ip netns exec` became the agent itself
    out, _ = run.communicate(timeout=120)
    text = err.read_text()
    assert run.returncode == 3, (out, text[-3000:])
    assert "[launcher] host host2 vanished" in text and "vehicle(s) [5, 6, 7, 8] fall under the fault policy" in text
    assert "dead vehicle(s) [5, 6, 7, 8]" in out, out
    for name in agents.names:  # nothing left behind, on either host, checked by pid
        assert not [pid for pid in agents.started(name) if alive(pid)], name
    assert agents.procs["host1"].poll() is None
