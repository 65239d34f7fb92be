"""The Foxglove bridge node: ``/world/states`` and ``/world/events`` of a live ROS run, forwarded to a LiveView.

It subscribes raw (the bytes are decoded with the project's CDR decoder, no rclpy message
objects) and republishes each state as JSON on ``/platoon/state`` and each event on
``/platoon/events`` (see :mod:`platoon_ros.live`). ``BridgeThread`` runs it beside the
launcher in the ``platoon run --backend ros --foxglove`` process, on the run's domain.
"""

from __future__ import annotations

import threading

import yaml

from platoon_ros import cdr
from platoon_ros.bag import EVENTS_TOPIC, SCENARIO_TOPIC, STATES_TOPIC, _decode_event, _decode_string
from platoon_ros.live import LiveView, state_message


class FoxgloveBridge:
    def __init__(self, node, view: LiveView):
        from platoon_msgs.msg import PlatoonState, WorldEvent
        from platoon_ros.ros import qos
        from std_msgs.msg import String

        self.view = view
        self.scenario: dict | None = None
        self.pending: list[bytes] = []  # states that arrived before the scenario
        node.create_subscription(String, SCENARIO_TOPIC, self._on_scenario, qos.LATCHED, raw=True)
        node.create_subscription(PlatoonState, STATES_TOPIC, self._on_state, qos.OBSERVER, raw=True)
        node.create_subscription(WorldEvent, EVENTS_TOPIC, self._on_event, qos.OBSERVER, raw=True)

    def _on_scenario(self, data: bytes) -> None:
        if self.scenario is None:
            self.scenario = yaml.safe_load(_decode_string(data))
            self.view.publish_scenario(self.scenario)
            for d in self.pending:
                self._on_state(d)
            self.pending.clear()

    def _on_state(self, data: bytes) -> None:
        if self.scenario is None:
            self.pending.append(bytes(data))
            return
        stamp, step, x, v, a = cdr.decode_platoon_state(data)
        self.view.publish_state(state_message(self.scenario, step, stamp / 1e9, x, v, a), stamp)

    def _on_event(self, data: bytes) -> None:
        e = _decode_event(data)
        dt = self.scenario["simulation"]["dt"] if self.scenario else 0.0
        self.view.publish_event({"step": e["step"], "time": e["step"] * dt, "kind": e["kind"],
                                 "vehicle_id": e["vehicle_id"], "value": e["value"], "detail": e["detail"]})


class BridgeThread(threading.Thread):
    """The bridge node spinning in a thread on ``domain_id`` until :meth:`stop`."""

    def __init__(self, view: LiveView, domain_id: int):
        super().__init__(name="foxglove-bridge", daemon=True)
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node("platoon_foxglove_bridge", context=self.context)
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
