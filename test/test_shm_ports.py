"""The Fast DDS shared-memory ports a killed participant leaves no longer crash the domain's next run.

The hazard, shown first on a bare rclpy participant: a participant of domain D killed with SIGKILL
leaves its port files in /dev/shm; with their allocator damaged (as a kill in the middle of an
update can leave it, and as eProsima/Fast-DDS#6501 reproduces it: 1 KiB overwritten near the end,
no listener lock) the next participant of D dies of SIGSEGV while it starts. Then: giving the
domain back (``DomainLease.close``) and taking it (``platoon run --domain-id D``) both remove
them, and a port a live process listens on is never touched (unit test on a private directory).
"""

from __future__ import annotations

import fcntl
import os
import resource
import signal
import subprocess
import sys
import textwrap

from conftest import CONFIG, VENV_BIN

from platoon_ros.ros import domain, shm_ports
from platoon_ros.ros.runtime import die_with_parent

PARTICIPANT = textwrap.dedent("""
    import sys, time, rclpy
    from std_msgs.msg import Float64
    rclpy.init()
    node = rclpy.create_node("shm_probe")
    node.create_publisher(Float64, "/shm_probe", 10)
    node.create_subscription(Float64, "/shm_probe", lambda m: None, 10)
    print("up", flush=True)
    time.sleep(float(sys.argv[1]))
    node.destroy_node()
    rclpy.shutdown()
""")


def no_core_dump() -> None:
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))  # the crash is expected: no core file anywhere
    die_with_parent(signal.SIGKILL)


def dds_env(domain_id: int) -> dict[str, str]:
    return dict(
        os.environ,
        ROS_DOMAIN_ID=str(domain_id),
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        FASTDDS_BUILTIN_TRANSPORTS="SHM",  # as a run's processes (domain.ros_environment)
    )


def port_files(domain_id: int) -> list[str]:
    ids = shm_ports.domain_ports(domain_id)
    pre = shm_ports.PREFIX
    return sorted(
        n for n in os.listdir("/dev/shm") if n.startswith(pre) and n[len(pre) :].isdigit() and int(n[len(pre) :]) in ids
    )


def poison(domain_id: int) -> list[str]:
    """A participant of the domain killed with SIGKILL, then every port file of the domain damaged
    as in Fast-DDS#6501 and its lock files removed: the names damaged."""
    probe = subprocess.Popen(
        [sys.executable, "-c", PARTICIPANT, "60"],
        env=dds_env(domain_id),
        stdout=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: die_with_parent(signal.SIGKILL),
    )
    try:
        assert probe.stdout.readline().strip() == "up"
    finally:
        probe.kill()
        probe.wait(timeout=30)
    names = port_files(domain_id)
    for name in names:
        path = f"/dev/shm/{name}"
        size = os.path.getsize(path)
        with open(path, "r+b") as f:
            f.seek(size - 1500)
            f.write(bytes(range(256)) * 4)
        for lock in ("_el", "_sl"):
            try:
                os.unlink(path + lock)
            except FileNotFoundError:
                pass
    return names


def test_a_damaged_port_kills_a_participant_and_the_domain_lease_removes_such_ports(tmp_path):
    lease = domain.acquire()
    d = lease.domain_id
    try:
        damaged = poison(d)
        assert damaged, "the killed participant left no port file of its domain"
        bare = subprocess.run(
            [sys.executable, "-c", PARTICIPANT, "0.2"],
            env=dds_env(d),
            capture_output=True,
            text=True,
            timeout=60,
            preexec_fn=no_core_dump,
        )
        assert bare.returncode == -signal.SIGSEGV, (bare.returncode, bare.stderr[-300:])  # the hazard is real
        damaged = poison(d)
        assert damaged
    finally:
        lease.close()  # gives the domain back: its unheard ports go
    assert not set(damaged) & set(port_files(d)), port_files(d)

    # taken again by a run (no lease of ours in between): the run removes them before it starts
    damaged = poison(d)
    assert damaged
    out = tmp_path / "run"
    run = subprocess.run(
        [
            str(VENV_BIN / "platoon"),
            "run",
            str(CONFIG / "ring_povm.yaml"),
            "--backend",
            "ros",
            "--domain-id",
            str(d),
            "--set",
            "vehicles.count=3",
            "--set",
            "road.length=66",
            "--set",
            "simulation.duration=2",
            "--vehicles-per-process",
            "3",
            "--no-progress",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr[-600:]
    assert "21/21 steps" in run.stdout, run.stdout[-400:]


def test_only_unheard_ports_of_the_domain_are_removed(tmp_path):
    d = 7
    first = 7400 + 250 * d
    assert shm_ports.domain_ports(d) == range(first, first + 250)
    names = {
        "heard_el": first + 11,  # a listener holds _el
        "heard_sl": first + 13,  # a listener holds _sl (shared)
        "stale_el": first + 15,  # _el left by a dead listener: nobody holds it
        "bare": first + 17,  # no lock file at all
        "last": first + 249,
        "next_domain": first + 250,
        "below": first - 1,
    }
    for port in names.values():
        (tmp_path / f"fastdds_port{port}").write_bytes(b"x")
        (tmp_path / f"sem.fastdds_port{port}_mutex").write_bytes(b"m")
    (tmp_path / "fastdds_0123456789abcdef").write_bytes(b"segment")  # a participant's segment: not a port
    held = []
    for key, how in (("heard_el", fcntl.LOCK_EX), ("heard_sl", fcntl.LOCK_SH)):
        suffix = "_el" if key == "heard_el" else "_sl"
        fd = os.open(tmp_path / f"fastdds_port{names[key]}{suffix}", os.O_RDONLY | os.O_CREAT, 0o666)
        fcntl.flock(fd, how)
        held.append(fd)
    (tmp_path / f"fastdds_port{names['stale_el']}_el").write_bytes(b"")
    try:
        removed = shm_ports.remove_unheard_ports(d, tmp_path)
    finally:
        for fd in held:
            os.close(fd)
    assert removed == [names["stale_el"], names["bare"], names["last"]]
    left = sorted(p.name for p in tmp_path.iterdir())
    gone = {names[k] for k in ("stale_el", "bare", "last")}
    for port in names.values():
        assert (f"fastdds_port{port}" in left) == (port not in gone)
        assert (f"sem.fastdds_port{port}_mutex" in left) == (port not in gone)
    assert f"fastdds_port{names['stale_el']}_el" not in left
    assert f"fastdds_port{names['heard_el']}_el" in left and f"fastdds_port{names['heard_sl']}_sl" in left
    assert "fastdds_0123456789abcdef" in left


def test_ports_are_cleaned_only_while_nobody_else_holds_the_domain(tmp_path, monkeypatch):
    # namespaced runs share a domain: one of them may be starting a participant (its port file
    # exists before its listener lock), so only the first to take it and the last to leave clean
    monkeypatch.setenv("PLATOON_DOMAIN_LOCK_DIR", str(tmp_path))
    cleaned: list[int] = []
    monkeypatch.setattr(domain, "remove_unheard_ports", lambda d: cleaned.append(d) or [])
    a = domain.acquire(5, namespace="/a")
    assert cleaned == [5]
    b = domain.acquire(5, namespace="/b")
    assert cleaned == [5]
    a.close()
    assert cleaned == [5]
    b.close()
    assert cleaned == [5, 5]
    whole = domain.acquire()
    assert cleaned == [5, 5, whole.domain_id]
    whole.close()
    assert cleaned == [5, 5, whole.domain_id, whole.domain_id]
    fresh_shared = domain.acquire(namespace="/c")
    assert cleaned[-1] == fresh_shared.domain_id and len(cleaned) == 5
    fresh_shared.close()
    assert len(cleaned) == 6
