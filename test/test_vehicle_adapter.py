"""The standard-message vehicle adapter: a real vehicle_node process driven by nav_msgs/Odometry.

A separate rclpy process (fake_odometry_world.py) plays the vehicle (Odometry) and the world
(the other vehicles' VehicleState broadcasts) step by step; the vehicle node's AccelStamped or
Twist commands are checked against the T-OVM law written out here, and bad odometry must be
refused and reported without disturbing a single command.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import CONFIG

from platoon_ros import api
from platoon_ros.ros import domain
from platoon_ros.scenario import dump

HERE = Path(__file__).resolve().parent
FAKE = HERE / "fake_odometry_world.py"
VID, N, STEPS, DT = 5, 12, 10, 0.1
A, B = 0.8, 0.4
H_MIN, H_MAX, V_MAX = 7.0, 37.0, 20.0  # config/ring_povm.yaml's cosine optimal velocity


def V(h: float) -> float:
    """The paper's (ovf1): 0 below h_min, v_max above h_max, a half cosine between."""
    s = min(max((h - H_MIN) / (H_MAX - H_MIN), 0.0), 1.0)
    return V_MAX / 2 * (1 - math.cos(math.pi * s))


def tovm(x: float, v: float, x_ahead: float, x_leader: float, to_leader: int) -> float:
    """T-OVM: a [V(x_{i+1} - x_i) - v_i] + b [V((x_N - x_i) / (N - i)) - v_i]."""
    return A * (V(x_ahead - x) - v) + B * (V((x_leader - x) / to_leader) - v)


@pytest.fixture
def lease():
    with domain.acquire() as held:  # held while both processes use the domain
        yield held


def scenario_file(tmp_path: Path) -> Path:
    s = api.load_scenario(
        CONFIG / "ring_povm.yaml",
        {"model.type": "tovm", "model.a": A, "model.b": B, "simulation.duration": STEPS * DT},
    )
    path = tmp_path / "scenario.yaml"
    path.write_text(dump(s), encoding="utf-8")
    return path


def drive(lease, tmp_path: Path, command_type: str, bad: bool = False) -> tuple[dict, int, str]:
    """(what the fake printed, the vehicle node's exit status, its stderr)."""
    env = domain.ros_environment(lease.domain_id)
    odom, cmd = "/car5/odom", f"/car5/{command_type}"
    node = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "platoon_ros.ros.vehicle_node",
            "--ros-args",
            "-p",
            f"vehicle_id:={VID}",
            "-p",
            f"scenario_file:={scenario_file(tmp_path)}",
            "-p",
            "ego_source:=odometry",
            "-p",
            f"odometry_topic:={odom}",
            "-p",
            f"command_type:={command_type}",
            "-p",
            f"command_topic:={cmd}",
        ],
        env=env,
        stderr=subprocess.PIPE,
        text=True,
    )
    fake = subprocess.Popen(
        [sys.executable, str(FAKE), str(VID), str(N), str(STEPS), str(DT), odom, cmd, command_type]
        + (["--bad"] if bad else []),
        env=env,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        out, _ = fake.communicate(timeout=120)
        _, err = node.communicate(timeout=60)
    finally:
        for p in (fake, node):  # on failure too: only the two processes this test started
            if p.poll() is None:
                p.kill()
                p.wait(timeout=10)
    got = json.loads(out.strip().splitlines()[-1])
    assert "error" not in got, (got, err)
    return got, node.returncode, err


def expected(states: dict, j: int) -> float:
    s = states[str(j)]
    x, v = s[str(VID)]
    return tovm(x, v, s[str(VID + 1)][0], s[str(N)][0], N - VID)


def test_accel_stamped_commands_follow_the_law_from_odometry(lease, tmp_path):
    got, code, err = drive(lease, tmp_path, "accel_stamped")
    assert code == 0, err
    cmds = got["commands"]
    assert [c[0] for c in cmds] == list(range(STEPS + 1))  # one command per step, in order
    for step, acc, ns, frame in cmds:
        assert ns == step * 100_000_000 and frame == "base_link"  # stamped step dt, the vehicle's frame
        assert math.isclose(acc, expected(got["states"], step), rel_tol=1e-12, abs_tol=1e-12), step
    assert len({round(c[1], 9) for c in cmds}) > 1  # the inputs move: the commands are no constant


def test_twist_commands_integrate_the_speed_and_bad_odometry_is_refused(lease, tmp_path):
    got, code, err = drive(lease, tmp_path, "twist", bad=True)
    assert code == 0, err
    cmds = got["commands"]
    assert len(cmds) == STEPS + 1  # the refused odometry produced no command
    for step, speed, _ns, _frame in cmds:
        _x, v = got["states"][str(step)][str(VID)]
        assert math.isclose(speed, v + expected(got["states"], step) * DT, rel_tol=1e-12, abs_tol=1e-12), step
    rejected = [d for kind, d in got["events"] if kind == "rejected"]
    for reason in ("not_finite", "wrong_frame", "malformed", "out_of_order"):
        assert [d for d in rejected if f"on /car5/odom: {reason}" in d], (reason, rejected)
    assert len(rejected) == 4
    assert "frame_id 'map'" in next(d for d in rejected if "wrong_frame" in d)
    foreign = [d for kind, d in got["events"] if kind == "foreign_broadcast"]
    assert len(foreign) == 1 and "on /car5/odom from a publisher" in foreign[0] and "/intruder" in foreign[0], foreign


@pytest.mark.parametrize(
    "param, message",
    [
        ("ego_source:=gps", "ego_source 'gps': must be one of world, odometry"),
        ("command_type:=cmd_vel", "command_type 'cmd_vel': must be one of accel_stamped, twist"),
    ],
)
def test_a_bad_adapter_parameter_is_one_line_and_exit_2(lease, tmp_path, param, message):
    env = domain.ros_environment(lease.domain_id)
    got = subprocess.run(
        [
            sys.executable,
            "-m",
            "platoon_ros.ros.vehicle_node",
            "--ros-args",
            "-p",
            "vehicle_id:=5",
            "-p",
            f"scenario_file:={scenario_file(tmp_path)}",
            "-p",
            param,
        ],
        env={**env, "PYTHONPATH": os.environ.get("PYTHONPATH", "")},
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert got.returncode == 2
    assert got.stderr.strip().splitlines() == [f"vehicle_node: error: {message}"]
