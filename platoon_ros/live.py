"""Live view: a run served over the Foxglove WebSocket protocol (``foxglove-sdk``), on loopback by default.

:class:`LiveView` owns a Foxglove server and three JSON channels:

- ``/platoon/state``: one message per step, ``{step, time, position[], velocity[], acceleration[],
  headway[], min_headway}`` with arrays over vehicles 1..N (the open-road leader's headway is null);
- ``/platoon/events``: ``{step, time, kind, vehicle_id, value, detail}`` (collisions, disturbances, faults);
- ``/platoon/scenario``: the resolved scenario, once at the start.

``stream_result`` plays an in-process run at its recorded pace (times ``rate``); the ROS
backend's bridge node (``platoon_ros.ros.foxglove_bridge``) calls the same ``publish_*``
methods with what it receives on ``/world/states`` and ``/world/events``. The layout in
``config/foxglove_layout.json`` plots these channels.
"""

from __future__ import annotations

import json
import math
import sys
import threading
import time

import numpy as np

from platoon_ros.model.platoon import headways
from platoon_ros.model.spec import Scenario

STATE_TOPIC = "/platoon/state"
EVENTS_TOPIC = "/platoon/events"
SCENARIO_TOPIC = "/platoon/scenario"
DEFAULT_PORT = 8765
DEFAULT_HOST = "127.0.0.1"

_NUMBERS = {"type": "array", "items": {"type": ["number", "null"]}}
STATE_SCHEMA = {
    "type": "object",
    "properties": {
        "step": {"type": "integer"},
        "time": {"type": "number", "description": "simulated time [s]"},
        "position": _NUMBERS,
        "velocity": _NUMBERS,
        "acceleration": _NUMBERS,
        "headway": {**_NUMBERS, "description": "h_i = x_{i+1} - x_i [m], vehicle i at index i - 1"},
        "min_headway": {"type": "number"},
    },
}
EVENT_SCHEMA = {
    "type": "object",
    "properties": {
        "step": {"type": "integer"},
        "time": {"type": "number"},
        "kind": {"type": "string"},
        "vehicle_id": {"type": "integer"},
        "value": {"type": "number"},
        "detail": {"type": "string"},
    },
}


def _clean(values) -> list:
    return [None if not math.isfinite(v) else float(v) for v in np.asarray(values, dtype=float).tolist()]


def state_message(scenario: Scenario, step: int, time_s: float, position, velocity, acceleration) -> dict:
    """The JSON of one step on ``/platoon/state``."""
    h = headways(np.asarray(position, dtype=float), scenario.road.length if scenario.road.ring else None)
    finite = h[np.isfinite(h)]
    return {
        "step": int(step),
        "time": float(time_s),
        "position": _clean(position),
        "velocity": _clean(velocity),
        "acceleration": _clean(acceleration),
        "headway": _clean(h),
        "min_headway": float(finite.min()) if finite.size else None,
    }


def _first_subscriber_listener():
    """A foxglove ServerListener whose ``subscribed`` event is set when a client subscribes to the states."""
    from foxglove.websocket import ServerListener

    class FirstSubscriber(ServerListener):
        def __init__(self):
            self.subscribed = threading.Event()
            self.unsubscribed = threading.Event()

        def on_subscribe(self, client, channel) -> None:
            if channel.topic == STATE_TOPIC:
                self.subscribed.set()

        def on_unsubscribe(self, client, channel) -> None:
            if channel.topic == STATE_TOPIC:
                self.unsubscribed.set()

    return FirstSubscriber()


def layout_json(count: int = 12) -> str:
    """The Foxglove layout of ``config/foxglove_layout.json``: headway and velocity plots, events, raw state.

    Built with the SDK's own layout types, so the file stays valid for the SDK's version.
    """
    import foxglove.layouts as fl

    def series(field: str, unit: str) -> list:
        return [
            fl.PlotSeries(value=f"{STATE_TOPIC}.{field}[{i}]", label=f"{unit} {i + 1}", timestamp_method="receiveTime")
            for i in range(count)
        ]

    def plot(title: str, field: str, unit: str) -> fl.PlotPanel:
        return fl.PlotPanel(
            title=title, config=fl.PlotConfig(paths=series(field, unit), show_legend=True, x_axis_val="timestamp")
        )

    minimum = fl.PlotPanel(
        title="minimum headway [m]",
        config=fl.PlotConfig(
            paths=[
                fl.PlotSeries(value=f"{STATE_TOPIC}.min_headway", label="min headway", timestamp_method="receiveTime")
            ]
        ),
    )
    layout = fl.Layout(
        content=fl.SplitContainer(
            direction="column",
            items=[
                fl.SplitItem(
                    proportion=2,
                    content=fl.SplitContainer(
                        direction="row",
                        items=[
                            fl.SplitItem(content=plot("headway h_i [m]", "headway", "h")),
                            fl.SplitItem(content=plot("velocity v_i [m/s]", "velocity", "v")),
                        ],
                    ),
                ),
                fl.SplitItem(
                    proportion=1,
                    content=fl.SplitContainer(
                        direction="row",
                        items=[
                            fl.SplitItem(content=minimum),
                            fl.SplitItem(content=plot("acceleration a_i [m/s^2]", "acceleration", "a")),
                            fl.SplitItem(
                                content=fl.RawMessagesPanel(
                                    title="events", config=fl.RawMessagesConfig(topic_path=EVENTS_TOPIC)
                                )
                            ),
                        ],
                    ),
                ),
            ],
        )
    )
    return json.dumps(json.loads(layout.to_json()), indent=1) + "\n"


class LiveView:
    """A Foxglove WebSocket server with the platoon channels. ``port=0`` picks a free port."""

    def __init__(self, port: int = DEFAULT_PORT, host: str = DEFAULT_HOST, name: str = "platoon_ros"):
        import foxglove

        self.context = foxglove.Context()
        self.listener = _first_subscriber_listener()
        self.server = foxglove.start_server(
            name=name, host=host, port=port, context=self.context, server_listener=self.listener
        )
        self.host = host
        self.port = self.server.port
        self.state = foxglove.Channel(STATE_TOPIC, schema=STATE_SCHEMA, context=self.context)
        self.events = foxglove.Channel(EVENTS_TOPIC, schema=EVENT_SCHEMA, context=self.context)
        self.scenario = foxglove.Channel(SCENARIO_TOPIC, message_encoding="json", context=self.context)
        self.published = 0

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def wait_for_client(self, timeout: float) -> bool:
        """Block until a client subscribes to ``/platoon/state`` (True) or ``timeout`` s pass (False)."""
        return self.listener.subscribed.wait(timeout)

    def publish_scenario(self, scenario: Scenario) -> None:
        self.scenario.log(scenario.to_dict())

    def publish_state(self, message: dict, log_time_ns: int | None = None) -> None:
        self.state.log(message, log_time=log_time_ns)
        self.published += 1

    def publish_event(self, event: dict, log_time_ns: int | None = None) -> None:
        self.events.log(event, log_time=log_time_ns)

    def close(self, linger: float = 2.0) -> None:
        """Stop serving. A subscribed client gets up to ``linger`` s to receive the tail of the
        stream (stopping at once drops what is still queued) or to leave on its own."""
        if self.listener.subscribed.is_set():
            self.listener.unsubscribed.wait(linger)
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
    view.publish_scenario(s)
    start = time.monotonic()
    for j in range(result.position.shape[0]):
        if stop is not None and stop.is_set():
            break
        delay = start + j * dt / rate - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        t_ns = int(round(j * dt * 1e9))
        view.publish_state(
            state_message(s, j, j * dt, result.position[j, run], result.velocity[j, run], result.acceleration[j, run]),
            t_ns,
        )
        for k, h in collisions.get(j, ()):
            view.publish_event(
                {
                    "step": j,
                    "time": j * dt,
                    "kind": "collision",
                    "vehicle_id": int(k),
                    "value": float(h),
                    "detail": f"vehicle {k} headway {h:.3f} m < vehicle length",
                },
                t_ns,
            )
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
        "--foxglove-wait",
        type=_non_negative,
        default=30.0,
        metavar="S",
        help="wait up to S s for a client to subscribe before the run starts (default: %(default)s)",
    )


def _open_view(args) -> LiveView:
    from platoon_ros.cli import UsageError

    try:
        view = LiveView(args.foxglove, args.foxglove_host)
    except Exception as err:  # port in use, bad address: the SDK's own message
        raise UsageError(f"--foxglove {args.foxglove}: cannot serve on {args.foxglove_host}: {err}") from None
    print(
        f"foxglove: serving {view.url} (channels {STATE_TOPIC}, {EVENTS_TOPIC}, {SCENARIO_TOPIC}); "
        f"layout: config/foxglove_layout.json",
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

    view = _open_view(args)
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
        view = _open_view(args)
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
