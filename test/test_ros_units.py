"""The runtime's pieces that need no live graph: wire encoding, the domain allocator."""

from __future__ import annotations

import subprocess
import sys

import pytest

from platoon_ros.codec import decode
from platoon_ros.ros import domain, wire


def test_vehicle_state_bytes_decode_as_rclpy_serializes_them():
    from platoon_msgs.msg import VehicleState
    from rclpy.serialization import serialize_message

    data = wire.vehicle_state(3_000_000_100, 7, 1.5, -2.5, 0.25, -0.5, 42)
    msg = decode("platoon_msgs/msg/VehicleState", data)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id) == (3, 100, "")
    fields = (msg.vehicle_id, msg.position, msg.velocity, msg.acceleration, msg.command, msg.step)
    assert fields == (7, 1.5, -2.5, 0.25, -0.5, 42)
    ref = VehicleState(vehicle_id=7, position=1.5, velocity=-2.5, acceleration=0.25, command=-0.5, step=42)
    ref.header.stamp.sec, ref.header.stamp.nanosec = 3, 100
    theirs = serialize_message(ref)
    assert len(theirs) == len(data)
    assert wire.decode_vehicle_state(theirs) == (3_000_000_100, 7, 1.5, -2.5, 0.25, -0.5, 42)
    ref.header.frame_id = "base_link"  # the decoder follows any frame_id length
    assert wire.decode_vehicle_state(serialize_message(ref)) == (3_000_000_100, 7, 1.5, -2.5, 0.25, -0.5, 42)


def test_acceleration_command_bytes_decode_as_rclpy_serializes_them():
    from platoon_msgs.msg import AccelerationCommand
    from rclpy.serialization import serialize_message

    data = wire.acceleration_command(1_200_000_000, 3, 12, -0.75, b"tovm")
    msg = decode("platoon_msgs/msg/AccelerationCommand", data)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (1, 200_000_000)
    assert (msg.vehicle_id, msg.step, msg.acceleration, msg.mode) == (3, 12, -0.75, "tovm")
    ref = AccelerationCommand(vehicle_id=3, step=12, acceleration=-0.75, mode="tovm")
    ref.header.stamp.sec, ref.header.stamp.nanosec = 1, 200_000_000
    ref.header.frame_id = "x"
    assert wire.decode_command(serialize_message(ref)) == (1_200_000_000, 3, 12, -0.75, "tovm")


def test_domain_leases_are_exclusive_and_released(tmp_path, monkeypatch):
    monkeypatch.setenv("PLATOON_DOMAIN_LOCK_DIR", str(tmp_path))
    ids = range(40, 43)
    leases = [domain.acquire(ids=ids) for _ in ids]
    assert sorted(lease.domain_id for lease in leases) == [40, 41, 42]
    with pytest.raises(domain.DomainUnavailable, match="no free ROS domain id in 40..42"):
        domain.acquire(ids=ids)
    with pytest.raises(domain.DomainUnavailable, match="--domain-id 41: another platoon run"):
        domain.acquire(41)
    # another process sees the lock too (flock is per open file, across processes)
    other = subprocess.run(
        [sys.executable, "-c", "from platoon_ros.ros import domain; domain.acquire(41)"],
        capture_output=True,
        text=True,
        env={"PLATOON_DOMAIN_LOCK_DIR": str(tmp_path), "PATH": "/usr/bin:/bin"},
    )
    assert other.returncode != 0 and "another platoon run" in other.stderr
    next(lease for lease in leases if lease.domain_id == 41).close()
    again = domain.acquire(41)
    assert again.domain_id == 41
    again.close()
    for lease in leases:
        lease.close()


@pytest.mark.parametrize("bad", [-1, 102, 500, True, 1.5])
def test_domain_id_out_of_range_is_refused(bad):
    with pytest.raises(ValueError, match="must be an integer in 0..101"):
        domain.validate_domain_id(bad)


def test_run_environment_keeps_discovery_on_loopback_unless_overridden():
    env = domain.ros_environment(33, base={"PATH": "/bin"})
    assert env["ROS_DOMAIN_ID"] == "33" and env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert env["FASTDDS_BUILTIN_TRANSPORTS"] == "SHM"
    env = domain.ros_environment(33, base={"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET", "ROS_STATIC_PEERS": "10.99.0.2"})
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET" and env["ROS_STATIC_PEERS"] == "10.99.0.2"
    assert "FASTDDS_BUILTIN_TRANSPORTS" not in env  # a multi-host run needs its UDP transport


def test_the_parameter_service_thread_has_left_its_wait_when_stop_returns(monkeypatch):
    """A vehicle process died by SIGSEGV under load: ``ServiceThread.stop`` gave up joining after
    0.4 s and the nodes were destroyed while the thread still waited on their services (faulthandler:
    the thread in ``ws.wait``, the main thread in ``destroy_node``). Here the thread is held inside a
    request for longer than that bounded join: stop must still return only once it has left."""
    import threading

    import rclpy
    from rcl_interfaces.srv import ListParameters

    from platoon_ros.ros import runtime

    entered, release = threading.Event(), threading.Event()

    def held(_srv) -> None:  # the thread, descheduled under load, in the middle of a request
        entered.set()
        release.wait()

    monkeypatch.setattr(runtime, "_serve", held)
    with domain.acquire() as lease:
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=lease.domain_id)
        try:
            node = rclpy.create_node("served", context=context)
            asker = rclpy.create_node("asker", context=context)
            services = runtime.ServiceThread(context, [node]).start()
            client = asker.create_client(ListParameters, "/served/list_parameters")
            assert client.wait_for_service(timeout_sec=30)
            client.call_async(ListParameters.Request())
            assert entered.wait(timeout=30)
            releaser = threading.Timer(1.0, release.set)  # later than the old join's 0.4 s
            releaser.start()
            services.stop()
            assert release.is_set() and not services._thread.is_alive()
            releaser.join()
            node.destroy_node()  # safe now: nothing waits on its services
            asker.destroy_node()
        finally:
            release.set()
            context.try_shutdown()


TEARDOWN_PROGRAM = """
import sys, threading
from platoon_ros.ros.runtime import bounded_teardown
print("work written", flush=True)
with bounded_teardown("vehicle_node", lambda: int(sys.argv[2]), seconds=float(sys.argv[1])):
    if sys.argv[3] == "hang":
        threading.Event().wait()  # as Fast DDS's teardown did under load: blocked for ever
sys.exit(0)
"""


@pytest.mark.parametrize("mode", ["hang", "quick"])
def test_a_teardown_that_hangs_ends_the_process_with_its_exit_status_and_one_line(mode):
    """A process whose DDS teardown blocks (seen: a world orphaned by its launcher's death, in a
    futex for half an hour) exits past the bound with the run's status and says so; a teardown that
    ends is left alone (status 0, nothing said)."""
    r = subprocess.run(
        [sys.executable, "-c", TEARDOWN_PROGRAM, "0.5", "3", mode], capture_output=True, text=True, timeout=60
    )
    assert r.stdout == "work written\n"
    if mode == "hang":
        assert r.returncode == 3
        assert r.stderr == "vehicle_node: the DDS teardown did not end within 0.5 s: exiting without it\n"
    else:
        assert (r.returncode, r.stderr) == (0, "")
