"""``vehicle_node --no-parameter-services``: its nodes are in the graph with their topics but offer no
parameter services (the launcher passes it to a process of more than ``SERVICES_UP_TO`` vehicles);
without it every node offers rclpy's six."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest
from conftest import CONFIG

from platoon_ros.ros import domain

PARAMETER_SERVICES = {
    "describe_parameters",
    "get_parameter_types",
    "get_parameters",
    "get_type_description",
    "list_parameters",
    "set_parameters",
    "set_parameters_atomically",
}


def _services_of(flag: list[str]) -> dict[str, set[str]]:
    """{node: its service names' last part} of vehicles 1 and 2 in one vehicle_node process."""
    import rclpy

    with domain.acquire() as lease:
        env = {**os.environ, **domain.ros_environment(lease.domain_id), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
        scenario = CONFIG / "ring_povm.yaml"
        proc = subprocess.Popen(
            [sys.executable, "-m", "platoon_ros.ros.vehicle_node", "--vehicle-ids", "1,2", *flag, "--ros-args"]
            + ["-p", f"scenario_file:={scenario}"],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
        )
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=lease.domain_id)
        try:
            probe = rclpy.create_node("probe", context=context)
            deadline = time.monotonic() + 60
            want = 0 if flag else 2  # nodes whose parameter services must show up
            while True:
                names = set(probe.get_node_names())
                got = {
                    n: {name.rsplit("/", 1)[1] for name, _ in probe.get_service_names_and_types_by_node(n, "/")}
                    for n in ("vehicle_1", "vehicle_2")
                    if n in names
                }
                subs = [probe.get_subscriber_names_and_types_by_node(n, "/") for n in got]
                seen = len(got) == 2 and all(any(t.endswith("/ego_state") for t, _ in s) for s in subs)
                if seen and sum("get_parameters" in v for v in got.values()) >= want:
                    break
                assert proc.poll() is None, proc.stderr.read().decode() if proc.stderr else ""
                assert time.monotonic() < deadline, f"the vehicle nodes never showed up as expected: {got}"
                time.sleep(0.05)
            if flag:  # an absence cannot be awaited: look again after a second of discovery
                time.sleep(1.0)
                got = {
                    n: {name.rsplit("/", 1)[1] for name, _ in probe.get_service_names_and_types_by_node(n, "/")}
                    for n in got
                }
            return got
        finally:
            proc.kill()  # our own child, by its handle
            proc.wait(timeout=10)
            context.try_shutdown()


@pytest.mark.parametrize("flag", [[], ["--no-parameter-services"]])
def test_parameter_services_are_offered_unless_the_flag_says_no(flag):
    got = _services_of(flag)
    for node, services in got.items():
        if flag:
            assert services & PARAMETER_SERVICES == set(), (node, services)
        else:
            assert {"get_parameters", "set_parameters", "list_parameters"} <= services, (node, services)
