"""The Foxglove bridge node: a live ROS run's topics forwarded to a LiveView.

It subscribes raw (the bytes are decoded with the codec's total decoders, no rclpy message
objects; bytes that do not decode are dropped and counted in ``malformed``) and forwards the
bytes that decode as they are, on the view's ros2msg channels of the same names relative to the
run's namespace, every message stamped with its sim time (see :mod:`platoon_ros.live_channels`):

- ``world/states``, ``world/events``, ``world/scenario`` always (step 0 waits for the bridge's
  states and scenario readers: the view gets every step), each state as JSON on ``/platoon/state`` too;
- ``/clock``, ``vehicle_<k>/position`` and ``vehicle_<k>/cmd`` only while a Foxglove client is
  subscribed to that channel (the view's :meth:`~platoon_ros.live.LiveView.demanded`): a run that
  nobody watches in such detail carries no extra reader. A broadcast is stamped with the slot it
  was published at, a command with the step it answers (``step * dt``, the bag's log times in lockstep).

``BridgeThread`` runs it beside the launcher in the ``platoon run --backend ros --foxglove``
process, on the run's domain; the subscriptions change in its thread only.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

from platoon_ros import bag as bagio
from platoon_ros import codec
from platoon_ros.live import LiveView, state_message
from platoon_ros.live_channels import ros_name
from platoon_ros.model.spec import Scenario
from platoon_ros.ros.analysis_node import scenario_of
from platoon_ros.ros.interface import ACCELERATION_COMMAND, CLOCK, EVENTS_TOPIC, SCENARIO_TOPIC, STATES_TOPIC

MAX_PENDING = 10_000  # states kept while the scenario has not arrived
DRAIN_S = 2.0  # on stop: forward what has arrived for at most this long (a run's last step)
QUIET_S = 0.2  # ... and stop once nothing arrived for this long


class FoxgloveBridge:
    def __init__(self, node: Any, view: LiveView):
        from platoon_msgs.msg import PlatoonState, WorldEvent
        from std_msgs.msg import String

        from platoon_ros.ros import qos

        self.node, self.view, self.qos = node, view, qos.OBSERVER
        self.scenario: Scenario | None = None
        self.dt_ns = 0
        self.pending: list[bytes] = []  # states that arrived before the scenario
        self.malformed = 0
        self.received = 0  # messages taken, forwarded or not
        self.on_demand: dict[str, Any] = {}  # channel -> its subscription while a client wants it
        self.demand_version = -1
        node.create_subscription(String, SCENARIO_TOPIC, self._on_scenario, qos.LATCHED, raw=True)
        node.create_subscription(PlatoonState, STATES_TOPIC, self._on_state, qos.OBSERVER, raw=True)
        node.create_subscription(WorldEvent, EVENTS_TOPIC, self._on_event, qos.OBSERVER, raw=True)

    def follow_demand(self) -> None:
        """Subscribe to the on-demand channels a client wants, and drop those no client wants."""
        if self.view.listener.version == self.demand_version:  # the common case: one attribute read
            return
        version, wanted = self.view.demanded()
        self.demand_version = version
        for channel in [c for c in self.on_demand if c not in wanted]:
            self.node.destroy_subscription(self.on_demand.pop(channel))
        for channel in sorted(wanted - set(self.on_demand)):
            msg_class, callback = self._handler(channel)
            self.on_demand[channel] = self.node.create_subscription(
                msg_class, ros_name(channel), callback, self.qos, raw=True
            )

    def _handler(self, channel: str) -> tuple[type, Callable[[bytes], None]]:
        from platoon_msgs.msg import AccelerationCommand, VehicleState
        from rosgraph_msgs.msg import Clock

        msgtype = self.view.ros_types[channel]
        if msgtype == CLOCK:
            return Clock, lambda data: self._forward(channel, data, codec.decode_clock)
        if msgtype == ACCELERATION_COMMAND:
            return AccelerationCommand, lambda data: self._forward(channel, data, self._command_time)
        return VehicleState, lambda data: self._forward(channel, data, self._broadcast_time)

    def _command_time(self, data: bytes) -> int:
        return codec.decode_command(data)[2] * self.dt_ns

    def _broadcast_time(self, data: bytes) -> int:
        return codec.decode_vehicle_state(data)[6] * self.dt_ns

    def _forward(self, channel: str, data: bytes, stamp_of: Callable[[bytes], int]) -> None:
        self.received += 1
        if self.scenario is None and stamp_of != codec.decode_clock:
            return  # no dt yet (the latched scenario comes first; a client that asks this early misses little)
        try:
            stamp = stamp_of(data)
        except codec.Malformed:
            self.malformed += 1
            return
        self.view.publish_ros(channel, data, stamp)

    def _on_scenario(self, data: bytes) -> None:
        self.received += 1
        if self.scenario is None:
            self.scenario = scenario_of(data)
            if self.scenario is None:
                self.malformed += 1
                return
            self.dt_ns = int(round(self.scenario.simulation.dt * 1e9))  # the world's (world/node.py)
            self.view.publish_scenario(self.scenario)
            self.view.publish_ros(bagio.SCENARIO_TOPIC, data, 0)  # the view's channels: root names
            for d in self.pending:
                self.received -= 1  # counted when it came
                self._on_state(d)
            self.pending.clear()

    def _on_state(self, data: bytes) -> None:
        self.received += 1
        if self.scenario is None:
            if len(self.pending) < MAX_PENDING:
                self.pending.append(bytes(data))
            return
        try:
            stamp, step, x, v, a = codec.decode_platoon_state(data)
        except codec.Malformed:
            self.malformed += 1
            return
        self.view.publish_state(state_message(self.scenario, step, stamp / 1e9, x, v, a), stamp)
        self.view.publish_ros(bagio.STATES_TOPIC, data, stamp)

    def _on_event(self, data: bytes) -> None:
        self.received += 1
        try:
            stamp = codec.decode_event(data)[0]
        except codec.Malformed:
            self.malformed += 1
            return
        self.view.publish_ros(bagio.EVENTS_TOPIC, data, stamp)


class BridgeThread(threading.Thread):
    """The bridge node spinning in a thread on ``domain_id`` until :meth:`stop`."""

    def __init__(self, view: LiveView, domain_id: int, namespace: str | None = None):
        super().__init__(name="foxglove-bridge", daemon=True)
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
        # in the platoon's namespace: the relative topic names resolve to its topics
        self.node = rclpy.create_node("platoon_foxglove_bridge", context=self.context, namespace=namespace or "/")
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.bridge = FoxgloveBridge(self.node, view)
        self._stopping = threading.Event()

    def run(self) -> None:
        import time

        while not self._stopping.is_set():
            self.bridge.follow_demand()
            self.executor.spin_once(timeout_sec=0.05)
        # the run is over: what the last step sent may still wait in the readers' queues
        deadline = time.monotonic() + DRAIN_S
        while time.monotonic() < deadline:
            before = self.bridge.received
            self.executor.spin_once(timeout_sec=QUIET_S)
            if self.bridge.received == before:
                break

    def stop(self) -> None:
        self._stopping.set()
        self.join(timeout=5 + DRAIN_S)
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()
