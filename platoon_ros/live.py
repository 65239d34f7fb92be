"""Live view: a run served over the Foxglove WebSocket protocol (``foxglove-sdk``), on loopback by default.

:class:`LiveView` owns a Foxglove server (reached through
:class:`platoon_ros.foxglove_proxy.SubprotocolProxy`, so clients offering ``foxglove.websocket.v1``
or ``foxglove.sdk.v1`` connect) and the channels of :mod:`platoon_ros.live_channels`, every
message stamped in sim time: the run's ROS topics with their ros2msg schemas (``/world/*``; on
the ROS backend also ``/clock`` and each vehicle's ``/vehicle_<k>/position`` and ``/vehicle_<k>/cmd``,
bridged only while a client subscribes to them), and the JSON ``/platoon/state`` and
``/platoon/scenario``.

``stream_result`` plays an in-process run at its recorded pace (times ``rate``); the ROS
backend's bridge node (``platoon_ros.ros.foxglove_bridge``) calls the same ``publish_*``
methods with what it receives (``publish_ros`` with the bytes as they arrived). The layout
(:func:`layout_json` for the run's N; ``config/foxglove_layout.json`` is N = 12) plots these channels.
"""

from __future__ import annotations

import math
import sys
import threading
import time

from platoon_ros.bag import EVENTS_TOPIC as ROS_EVENTS_TOPIC
from platoon_ros.bag import SCENARIO_TOPIC as ROS_SCENARIO_TOPIC
from platoon_ros.bag import STATES_TOPIC
from platoon_ros.live_channels import (
    EVENTS_TOPIC,
    ROS_CHANNELS,
    SCENARIO_TOPIC,
    STATE_SCHEMA,
    STATE_TOPIC,
    layout_json,
    state_message,
    vehicle_channels,
)
from platoon_ros.model.spec import Scenario

__all__ = ["EVENTS_TOPIC", "ROS_CHANNELS", "SCENARIO_TOPIC", "STATE_TOPIC", "LiveView", "layout_json", "state_message"]

DEFAULT_PORT = 8765
DEFAULT_HOST = "127.0.0.1"


def _subscription_listener():
    """A foxglove ServerListener that counts the clients subscribed to each channel: ``subscribed``
    is set at the first subscription to the states; ``version`` changes with any (un)subscription."""
    from foxglove.websocket import ServerListener

    class Subscriptions(ServerListener):
        def __init__(self):
            self.subscribed = threading.Event()
            self.unsubscribed = threading.Event()
            self.lock = threading.Lock()
            self.counts: dict[str, int] = {}
            self.version = 0

        def on_subscribe(self, client, channel) -> None:
            with self.lock:
                self.counts[channel.topic] = self.counts.get(channel.topic, 0) + 1
                self.version += 1
            if channel.topic == STATE_TOPIC:
                self.subscribed.set()

        def on_unsubscribe(self, client, channel) -> None:
            with self.lock:
                self.counts[channel.topic] = max(0, self.counts.get(channel.topic, 0) - 1)
                self.version += 1
            if channel.topic == STATE_TOPIC:
                self.unsubscribed.set()

        def demanded(self) -> set[str]:
            with self.lock:
                return {topic for topic, n in self.counts.items() if n > 0}

    return Subscriptions()


class LiveView:
    """A Foxglove WebSocket server with the platoon channels. ``port=0`` picks a free port.
    ``vehicles`` N > 0 adds the N vehicles' channels, ``clock`` the ``/clock`` channel (:attr:`on_demand`)."""

    def __init__(
        self,
        port: int = DEFAULT_PORT,
        host: str = DEFAULT_HOST,
        name: str = "platoon_ros",
        vehicles: int = 0,
        clock: bool = False,
    ):
        import foxglove

        from platoon_ros.foxglove_proxy import SubprotocolProxy
        from platoon_ros.msgdefs import message_definition

        self.context = foxglove.Context()
        self.listener = _subscription_listener()
        # the SDK's server on a private loopback port; clients reach it through the proxy
        self.server = foxglove.start_server(
            name=name, host="127.0.0.1", port=0, context=self.context, server_listener=self.listener
        )
        try:
            self.proxy = SubprotocolProxy(host, port, self.server.port)
        except Exception:
            self.server.stop()
            raise
        self.host = host
        self.port = self.proxy.port
        self.state = foxglove.Channel(STATE_TOPIC, schema=STATE_SCHEMA, context=self.context)
        self.scenario = foxglove.Channel(SCENARIO_TOPIC, message_encoding="json", context=self.context)
        self.ros_types = {**ROS_CHANNELS, **vehicle_channels(vehicles, clock)}  # topic -> message type
        self.ros = {
            topic: foxglove.Channel(
                topic,
                message_encoding="cdr",
                schema=foxglove.Schema(name=msgtype, encoding="ros2msg", data=message_definition(msgtype).encode()),
                context=self.context,
            )
            for topic, msgtype in self.ros_types.items()
        }
        self.on_demand = frozenset(self.ros) - frozenset(ROS_CHANNELS)  # bridged while a client wants them
        self.published = 0

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def wait_for_client(self, timeout: float) -> bool:
        """Block until a client subscribes to ``/platoon/state`` (True) or ``timeout`` s pass (False)."""
        return self.listener.subscribed.wait(timeout)

    def demanded(self) -> tuple[int, set[str]]:
        """(a number that changes with every (un)subscription, the on-demand channels a client wants now)."""
        return self.listener.version, self.listener.demanded() & self.on_demand

    def publish_scenario(self, scenario: Scenario) -> None:
        self.scenario.log(scenario.to_dict(), log_time=0)  # sim time 0, as in the bag

    def publish_ros(self, topic: str, data: bytes, log_time_ns: int) -> None:
        """A message of one of the ros2msg channels (``self.ros``), as its CDR bytes."""
        self.ros[topic].log(bytes(data), log_time=log_time_ns)

    def publish_state(self, message: dict, log_time_ns: int | None = None) -> None:
        self.state.log(message, log_time=log_time_ns)
        self.published += 1

    def close(self, linger: float = 2.0) -> None:
        """Stop serving. A subscribed client gets up to ``linger`` s to receive the tail of the
        stream (stopping at once drops what is still queued) or to leave on its own."""
        if self.listener.subscribed.is_set():
            self.listener.unsubscribed.wait(linger)
        self.proxy.close()
        self.server.stop()


def stream_result(
    view: LiveView, result, rate: float = 1.0, run: int = 0, stop: threading.Event | None = None, log=sys.stdout
) -> int:
    """Publish an in-process run (``engine.RunResult``) step by step at ``rate`` times its recorded pace."""
    s = result.scenario
    dt = s.simulation.dt
    collisions: dict[int, list] = {}
    for r, step, k, h in result.collisions:
        if r == run:
            collisions.setdefault(step, []).append((k, h))
    from platoon_ros import codec
    from platoon_ros.scenario import dump

    view.publish_scenario(s)
    view.publish_ros(ROS_SCENARIO_TOPIC, codec.encode_string(dump(s)), 0)
    dt_ns = int(round(dt * 1e9))
    start = time.monotonic()
    for j in range(result.position.shape[0]):
        if stop is not None and stop.is_set():
            break
        delay = start + j * dt / rate - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        t_ns = j * dt_ns  # the bag's stamps (bag.write_run)
        x, v, acc = result.position[j, run], result.velocity[j, run], result.acceleration[j, run]
        view.publish_state(state_message(s, j, j * dt, x, v, acc), t_ns)
        view.publish_ros(STATES_TOPIC, codec.encode_platoon_state(t_ns, j, x, v, acc), t_ns)
        for k, h in collisions.get(j, ()):
            detail = f"vehicle {k} headway {h:.3f} m < vehicle length"
            view.publish_ros(ROS_EVENTS_TOPIC, codec.encode_event(t_ns, j, 0, "collision", k, h, detail), t_ns)
    print(f"foxglove: streamed {view.published} states", file=log, flush=True)
    return view.published


# --- ``platoon run ... --foxglove [PORT]`` ---------------------------------------------------


def _port(text: str) -> int:
    import argparse

    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a port number") from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"{port}: a port is 0..65535")
    return port


def _number(allowed, rule: str):
    """An argparse type: a finite float for which ``allowed(value)`` holds, else 'must be <rule>'."""

    def parse(text: str) -> float:
        import argparse

        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not (math.isfinite(value) and allowed(value)):
            raise argparse.ArgumentTypeError(f"{text!r}: must be {rule}")
        return value

    return parse


_positive = _number(lambda v: v > 0, "> 0")
_non_negative = _number(lambda v: v >= 0, ">= 0")


def add_arguments(parser) -> None:
    """The live-view options of ``platoon run`` (validated by argparse: bad values exit 2 at once)."""
    g = parser.add_argument_group("live view (Foxglove WebSocket)")
    g.add_argument(
        "--foxglove",
        nargs="?",
        type=_port,
        const=DEFAULT_PORT,
        default=None,
        metavar="PORT",
        help=f"serve the run to Foxglove on ws://HOST:PORT (default port {DEFAULT_PORT}; 0 picks one)",
    )
    g.add_argument(
        "--foxglove-host",
        default=DEFAULT_HOST,
        metavar="HOST",
        help="address to listen on (default: %(default)s, loopback only)",
    )
    g.add_argument(
        "--foxglove-rate",
        type=_positive,
        default=1.0,
        metavar="R",
        help="inprocess: stream at R times the recorded pace (default: %(default)s)",
    )
    g.add_argument(
        "--foxglove-layout",
        metavar="FILE",
        help="write a Foxglove layout for the run's N vehicles to FILE (import it in Foxglove; "
        "config/foxglove_layout.json is for 12)",
    )
    g.add_argument(
        "--foxglove-wait",
        type=_non_negative,
        default=30.0,
        metavar="S",
        help="wait up to S s for a client to subscribe before the run starts (default: %(default)s)",
    )


def _open_view(args, scenario: Scenario, vehicles: int = 0, clock: bool = False) -> LiveView:
    from pathlib import Path

    from platoon_ros.cli import UsageError

    layout = "config/foxglove_layout.json"
    if getattr(args, "foxglove_layout", None):
        count = scenario.vehicles.count
        try:
            Path(args.foxglove_layout).write_text(layout_json(count))
        except OSError as err:
            raise UsageError(f"--foxglove-layout {args.foxglove_layout}: cannot write: {err.strerror}") from None
        layout = f"{args.foxglove_layout} ({count} vehicles)"

    try:
        view = LiveView(args.foxglove, args.foxglove_host, vehicles=vehicles, clock=clock)
    except Exception as err:  # port in use, bad address: the SDK's own message
        raise UsageError(f"--foxglove {args.foxglove}: cannot serve on {args.foxglove_host}: {err}") from None
    print(
        f"foxglove: serving {view.url} (channels {STATE_TOPIC}, {SCENARIO_TOPIC}, "
        f"{', '.join(ROS_CHANNELS)}"
        + (
            f"; on demand {'/clock, ' if clock else ''}/vehicle_<k>/position and /vehicle_<k>/cmd, k = 1..{vehicles}"
            if vehicles
            else ""
        )
        + f"); layout: {layout}",
        flush=True,
    )
    if args.foxglove_wait > 0:
        print(f"foxglove: waiting up to {args.foxglove_wait:g} s for a client", flush=True)
        if not view.wait_for_client(args.foxglove_wait):
            print("foxglove: no client yet; running anyway", flush=True)
    return view


def run_inprocess(scenario: Scenario, out, compression: str | None, args) -> int:
    """Run in process, write the bag, then stream the run to Foxglove at the recorded pace."""
    from platoon_ros.runs import run_scenario

    view = _open_view(args, scenario)
    try:
        result = run_scenario(scenario, out, "inprocess", compression=compression).result
        print(f"run {scenario.name}: bag {out}; streaming at {args.foxglove_rate:g}x", flush=True)
        stop = threading.Event()
        try:
            stream_result(view, result, args.foxglove_rate, stop=stop)
        except KeyboardInterrupt:
            stop.set()
            return 130
    finally:
        view.close()
    return 0


def run_ros(scenario: Scenario, out, compression: str | None, options: dict, args, launcher, bridge_thread) -> int:
    """Run on the ROS graph with the Foxglove bridge node beside it, on the run's domain.

    ``launcher`` and ``bridge_thread`` (``ros.foxglove_bridge.BridgeThread``) come from the caller:
    ``ros.foxglove_bridge`` imports this module, so importing it here would be an import cycle.
    """
    from platoon_ros.ros import domain

    # one lease for the bridge and the run (DomainUnavailable: exit 1), held until both are done, so no
    # other run can take the domain between the bridge starting and the launcher starting the nodes
    domain_id, asked = domain.requested(options.get("domain_id"))
    lease = domain.acquire(domain_id, asked=asked, namespace=options.get("namespace"))
    try:
        clock = options.get("clock", True)
        view = _open_view(args, scenario, scenario.vehicles.count, clock)
        bridge = bridge_thread(view, lease.domain_id, options.get("namespace"))
        bridge.start()
        # step 0 waits until the bridge is matched on /world/states and /world/scenario: it gets every step
        options = {**options, "domain_id": lease.domain_id, "observers": options.get("observers", 0) + 1}
        try:
            from platoon_ros.runs import run_scenario

            return run_scenario(
                scenario, out, "ros", compression=compression, progress=not args.no_progress, lease=lease, **options
            ).exit_status
        finally:
            bridge.stop()
            print(f"foxglove: forwarded {view.published} states", flush=True)
            view.close()
    finally:
        lease.close()
