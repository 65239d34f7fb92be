"""The Foxglove bridge node: ``/world/states`` and ``/world/events`` of a live ROS run, forwarded to a LiveView.

It subscribes raw (the bytes are decoded with the codec's total decoders, no rclpy message
objects; bytes that do not decode are dropped and counted in ``malformed``), forwards the bytes
that decode as they are on the view's ros2msg channels of the same names, and each state as JSON
on ``/platoon/state`` too, every message stamped with its sim time (see :mod:`platoon_ros.live`).
``BridgeThread`` runs it beside the launcher in the ``platoon run --backend ros --foxglove``
process, on the run's domain.
"""

from __future__ import annotations

import threading

from platoon_ros import bag as bagio
from platoon_ros import codec
from platoon_ros.live import LiveView, state_message
from platoon_ros.model.spec import Scenario
from platoon_ros.ros.analysis_node import scenario_of
from platoon_ros.ros.interface import EVENTS_TOPIC, SCENARIO_TOPIC, STATES_TOPIC

MAX_PENDING = 10_000  # states kept while the scenario has not arrived


class FoxgloveBridge:
    def __init__(self, node, view: LiveView):
        from platoon_msgs.msg import PlatoonState, WorldEvent
        from std_msgs.msg import String

        from platoon_ros.ros import qos

        self.view = view
        self.scenario: Scenario | None = None
        self.pending: list[bytes] = []  # states that arrived before the scenario
        self.malformed = 0
        node.create_subscription(String, SCENARIO_TOPIC, self._on_scenario, qos.LATCHED, raw=True)
        node.create_subscription(PlatoonState, STATES_TOPIC, self._on_state, qos.OBSERVER, raw=True)
        node.create_subscription(WorldEvent, EVENTS_TOPIC, self._on_event, qos.OBSERVER, raw=True)

    def _on_scenario(self, data: bytes) -> None:
        if self.scenario is None:
            self.scenario = scenario_of(data)
            if self.scenario is None:
                self.malformed += 1
                return
            self.view.publish_scenario(self.scenario)
            self.view.publish_ros(bagio.SCENARIO_TOPIC, data, 0)  # the view's channels: root names
            for d in self.pending:
                self._on_state(d)
            self.pending.clear()

    def _on_state(self, data: bytes) -> None:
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
        while not self._stopping.is_set():
            self.executor.spin_once(timeout_sec=0.05)

    def stop(self) -> None:
        self._stopping.set()
        self.join(timeout=5)
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()
