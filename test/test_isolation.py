"""Two runs at once on one machine never see each other's messages.

Run A (N = 12) and run B (N = 6) start together without ``--domain-id``; the launcher's
allocator gives them different domains. A separate subscriber on A's domain, with the
transports the runs use, must then receive A's states and scenario and nothing of B's, and
each bag must hold only its own run.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import textwrap
import time

import pytest
from conftest import CONFIG, VENV_BIN

from platoon_ros import bag

LISTEN = textwrap.dedent("""
    import json, sys, time, rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy, DurabilityPolicy, HistoryPolicy
    from platoon_msgs.msg import PlatoonState
    from std_msgs.msg import String
    import yaml
    rclpy.init()
    node = rclpy.create_node("isolation_probe")
    counts, names, last = {}, [], [0]
    def on_state(m):
        counts[len(m.position)] = counts.get(len(m.position), 0) + 1
        last[0] = m.step
    node.create_subscription(PlatoonState, "/world/states", on_state,
                             QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    node.create_subscription(String, "/world/scenario", lambda m: names.append(yaml.safe_load(m.data)["name"]),
                             QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                        durability=DurabilityPolicy.TRANSIENT_LOCAL))
    end = time.monotonic() + float(sys.argv[1])
    while time.monotonic() < end and last[0] < int(sys.argv[2]):
        rclpy.spin_once(node, timeout_sec=0.05)
    print(json.dumps({"counts": counts, "names": names, "last": last[0]}), flush=True)
""")


class Launch:
    def __init__(self, tmp_path, name: str, *args: str):
        self.out = tmp_path / name
        self.err_path = tmp_path / f"{name}.stderr"
        self.err = open(self.err_path, "w")
        self.proc = subprocess.Popen(
            [
                str(VENV_BIN / "platoon"),
                "run",
                str(CONFIG / "ring_povm.yaml"),
                "--set",
                f"name={name}",
                *args,
                "--backend",
                "ros",
                "--out",
                str(self.out),
            ],
            stdout=subprocess.DEVNULL,
            stderr=self.err,
            start_new_session=True,
            env={**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"},
        )

    def domain_id(self, timeout: float = 60) -> int:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            m = re.search(r"ROS_DOMAIN_ID=(\d+)", self.err_path.read_text())
            if m:
                return int(m.group(1))
            assert self.proc.poll() is None, self.err_path.read_text()
            time.sleep(0.05)
        raise AssertionError(f"no domain on stderr: {self.err_path.read_text()}")

    def stop(self) -> None:
        if self.proc.poll() is None:  # the launcher forwards SIGTERM and stops its own children
            os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        self.err.close()


@pytest.fixture
def launches(tmp_path):
    started: list[Launch] = []

    def start(name: str, *args: str) -> Launch:
        started.append(Launch(tmp_path, name, *args))
        return started[-1]

    try:
        yield start
    finally:
        for launch in started:
            launch.stop()


def test_two_concurrent_runs_get_different_domains_and_never_cross(launches):
    from platoon_ros.ros import domain

    # realtime: each run lasts 10 s of wall clock, so the probe is surely listening for most of it
    a = launches("iso_a", "--set", "simulation.duration=10", "--time-mode", "realtime")
    b = launches(
        "iso_b",
        "--set",
        "vehicles.count=6",
        "--set",
        "road.length=132",
        "--set",
        "simulation.duration=10",
        "--time-mode",
        "realtime",
    )
    da, db = a.domain_id(), b.domain_id()
    assert da != db
    env = domain.ros_environment(da, {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"})
    probe = subprocess.Popen(
        [sys.executable, "-c", LISTEN, "90", "100"],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        out, err = probe.communicate(timeout=120)
    finally:
        if probe.poll() is None:
            os.killpg(probe.pid, signal.SIGKILL)
            probe.wait()
    assert probe.returncode == 0, err
    seen = json.loads(out)
    assert seen["names"] == ["iso_a"]  # A's latched scenario, and not B's
    assert set(seen["counts"]) == {"12"}  # only 12-vehicle states: none of B's 6-vehicle ones
    assert seen["counts"]["12"] >= 20 and seen["last"] == 100
    for launch, n in ((a, 12), (b, 6)):
        assert launch.proc.wait(timeout=120) == 0, launch.err_path.read_text()
        run = bag.read_run(launch.out)
        assert run.complete and run.position.shape == (101, n)
        assert run.scenario.name == launch.out.name
