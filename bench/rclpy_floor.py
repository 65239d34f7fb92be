"""The floor: the rclpy round trip of one small message between two processes.

``measure`` starts two child processes of this file on a private ROS domain: ``echo`` answers
every ``/bench/ping`` (std_msgs/Float64) on ``/bench/pong``, ``ping`` times publish -> answer.
Two loop styles are measured:

- ``executor``: rclpy's default, a ``SingleThreadedExecutor`` and ``spin_once`` (the issue's floor);
- ``waitset``: the runtime's own lean loop (``platoon_ros.ros.runtime.Waiter`` and raw
  ``take_message``), the floor of what the runtime's hot path does.

The ping side also times an idle ``spin_once(timeout_sec=0)`` and one ``publish``.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import time

STYLES = ("executor", "waitset")


def measure(style: str, trips: int, batches: int, warmup: int, timeout: float = 120.0) -> dict:
    """Round-trip seconds per batch (each the median of ``trips``) and the idle/publish costs."""
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from common import PYTHON, BenchError, acquire_domain, ros_env

    with acquire_domain() as lease:
        env = ros_env(lease.domain_id)
        me = os.path.abspath(__file__)
        echo = subprocess.Popen(
            [PYTHON, me, "echo", "--style", style],
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,
        )
        try:
            ping = subprocess.run(
                [
                    PYTHON,
                    me,
                    "ping",
                    "--style",
                    style,
                    "--trips",
                    str(trips),
                    "--batches",
                    str(batches),
                    "--warmup",
                    str(warmup),
                ],
                env=env,
                stdin=subprocess.DEVNULL,
                capture_output=True,
                text=True,
                timeout=timeout,
            )
        finally:
            _stop(echo)
        if ping.returncode != 0:
            tail = (ping.stderr.strip().splitlines() or ["no output"])[-1]
            raise BenchError(f"rclpy round trip ({style}) failed: {tail}")
        result = json.loads(ping.stdout)
        result["domain_id"] = lease.domain_id
        return result


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


# ----- the two child roles ------------------------------------------------------------------------------
def _node(name: str):
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    return rclpy.create_node(name)


def _qos():
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


def echo(style: str) -> int:
    from std_msgs.msg import Float64

    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    parent = os.getppid()
    node = _node("bench_echo")
    pong = node.create_publisher(Float64, "/bench/pong", _qos())
    if style == "executor":
        from rclpy.executors import SingleThreadedExecutor

        node.create_subscription(Float64, "/bench/ping", pong.publish, _qos())
        ex = SingleThreadedExecutor()
        ex.add_node(node)
        while not stop and os.getppid() == parent:
            ex.spin_once(timeout_sec=0.2)
    else:
        from platoon_ros.ros.runtime import Waiter, take_all

        sub = node.create_subscription(Float64, "/bench/ping", lambda _m: None, _qos(), raw=True)
        waiter = Waiter(node.context, [sub])
        while not stop and os.getppid() == parent:
            for s in waiter.wait(200_000_000):
                for data in take_all(s):
                    pong.publish(data)
    node.destroy_node()
    return 0


def ping(style: str, trips: int, batches: int, warmup: int) -> int:
    from std_msgs.msg import Float64

    node = _node("bench_ping")
    pub = node.create_publisher(Float64, "/bench/ping", _qos())
    got = []
    if style == "executor":
        from rclpy.executors import SingleThreadedExecutor

        sub = node.create_subscription(Float64, "/bench/pong", got.append, _qos())
        ex = SingleThreadedExecutor()
        ex.add_node(node)

        def wait_answer():
            while not got:
                ex.spin_once(timeout_sec=1.0)
            got.clear()
    else:
        from platoon_ros.ros.runtime import Waiter, take_all

        sub = node.create_subscription(Float64, "/bench/pong", lambda _m: None, _qos(), raw=True)
        waiter = Waiter(node.context, [sub])

        def wait_answer():
            n = 0
            while not n:
                for s in waiter.wait(1_000_000_000):
                    n += len(take_all(s))

    deadline = time.monotonic() + 30
    while pub.get_subscription_count() < 1 or sub.get_publisher_count() < 1:
        if time.monotonic() > deadline:
            print("the echo process never matched", file=sys.stderr)
            return 1
        time.sleep(0.01)
    msg = Float64(data=1.0)
    if style == "waitset":
        from rclpy.serialization import serialize_message

        msg = serialize_message(msg)
    for _ in range(warmup):
        pub.publish(msg)
        wait_answer()
    per_batch = []
    for _ in range(batches):
        samples = []
        for _ in range(trips):
            t = time.perf_counter()
            pub.publish(msg)
            wait_answer()
            samples.append(time.perf_counter() - t)
        per_batch.append(statistics.median(samples))
    out = {"style": style, "round_trip_s": per_batch, "trips": trips}
    # the costs the issue names: one publish, and an idle spin_once (nothing ready)
    pubs = 1000
    lonely = node.create_publisher(Float64, "/bench/nobody", _qos())
    one = Float64(data=1.0)
    t = time.perf_counter()
    for _ in range(pubs):
        lonely.publish(one)
    out["publish_s"] = (time.perf_counter() - t) / pubs
    if style == "executor":
        samples = []
        for _ in range(200):
            t = time.perf_counter()
            ex.spin_once(timeout_sec=0)
            samples.append(time.perf_counter() - t)
        out["idle_spin_once_s"] = statistics.median(samples)
    print(json.dumps(out))
    node.destroy_node()
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("role", choices=("echo", "ping"))
    ap.add_argument("--style", choices=STYLES, default="executor")
    ap.add_argument("--trips", type=int, default=1000)
    ap.add_argument("--batches", type=int, default=3)
    ap.add_argument("--warmup", type=int, default=200)
    args = ap.parse_args(argv)
    if args.role == "echo":
        return echo(args.style)
    return ping(args.style, args.trips, args.batches, args.warmup)


if __name__ == "__main__":
    sys.exit(main())
