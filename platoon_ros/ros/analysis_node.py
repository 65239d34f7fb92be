"""A live analysis node: the offline metrics of :mod:`platoon_ros.analysis`, computed from a live graph.

It takes ``/world/scenario`` (transient-local) and ``/world/states`` (raw bytes, decoded with
the codec's total decoders the bag reader uses; bytes that do not decode are dropped and
counted in ``malformed``), keeps every state by its step, and when the run
is complete (steps + 1 states), on a signal, or at a timeout, hands the arrays to
:func:`platoon_ros.analysis.analyze`, the same function ``platoon analyze`` calls on a bag.
Fed by ``platoon replay``, it gives the same numbers as the offline analysis of that bag.
"""

from __future__ import annotations

import time

import numpy as np

from platoon_ros import analysis, codec
from platoon_ros.errors import InputError
from platoon_ros.model.spec import Scenario
from platoon_ros.ros.interface import SCENARIO_TOPIC, STATES_TOPIC
from platoon_ros.scenario import recorded
from platoon_ros.untrusted import load_yaml


class LiveAnalysis:
    def __init__(self, node):
        from platoon_msgs.msg import PlatoonState
        from std_msgs.msg import String

        from platoon_ros.ros import qos

        self.scenario: Scenario | None = None
        self.states: dict[int, tuple[int, np.ndarray, np.ndarray, np.ndarray]] = {}
        self.stopping = False
        self.malformed = 0  # messages that were not what their topic says
        node.create_subscription(String, SCENARIO_TOPIC, self._on_scenario, qos.LATCHED, raw=True)
        node.create_subscription(PlatoonState, STATES_TOPIC, self._on_state, qos.OBSERVER, raw=True)

    def _on_scenario(self, data: bytes) -> None:
        if self.scenario is None:
            self.scenario = scenario_of(data)
            self.malformed += self.scenario is None

    def _on_state(self, data: bytes) -> None:
        try:
            stamp, step, x, v, a = codec.decode_platoon_state(data)
        except codec.Malformed:
            self.malformed += 1
            return
        self.states[int(step)] = (stamp, x.copy(), v.copy(), a.copy())

    @property
    def expected(self) -> int | None:
        if self.scenario is None:
            return None
        return self.scenario.steps + 1

    @property
    def complete(self) -> bool:
        return self.expected is not None and len(self.states) >= self.expected

    def result(self, transient: float, epsilon: float) -> dict:
        """The metrics of what arrived (``complete`` says whether it was the whole run)."""
        if self.scenario is None:
            raise RuntimeError(f"no {SCENARIO_TOPIC} received")
        if not self.states:
            raise RuntimeError(f"no {STATES_TOPIC} received")
        steps = sorted(self.states)
        stamp = np.array([self.states[j][0] for j in steps], dtype=np.int64) / 1e9
        pos, vel, acc = (np.vstack([self.states[j][i] for j in steps]) for i in (1, 2, 3))
        s = analysis.series(self.scenario, stamp, pos, vel, acc)
        return {"bag": None, "complete": self.complete, **analysis.analyze(s, transient, epsilon)}


def scenario_of(data: bytes) -> Scenario | None:
    """The scenario a ``/world/scenario`` message holds (validated), or None if it holds none."""
    try:
        got = load_yaml(codec.decode_string(data, what=SCENARIO_TOPIC), SCENARIO_TOPIC)
        return recorded(got) if isinstance(got, dict) else None
    except InputError:  # not YAML, or not a valid scenario (ScenarioError is an InputError)
        return None


def analyze_live(
    transient: float,
    epsilon: float,
    timeout: float | None,
    domain_id: int | None = None,
    ready=None,
    namespace: str | None = None,
) -> dict:
    """Subscribe, wait until the run is complete (or a signal, or ``timeout`` s), return the metrics.

    ``ready`` is called once the subscriptions exist (e.g. to print that the node is listening).
    ``namespace``: the platoon's (``platoon run --namespace``); the node runs in it.
    """
    from platoon_ros.ros.runtime import stop_on_signals, tool_node

    with tool_node("platoon_analysis", domain_id, namespace) as (node, executor):
        live = LiveAnalysis(node)
        stop_on_signals(live)
        if ready is not None:
            ready()
        deadline = None if timeout is None else time.monotonic() + timeout
        while not live.stopping and not live.complete:
            executor.spin_once(timeout_sec=0.05)
            if deadline is not None and time.monotonic() >= deadline:
                break
        return live.result(transient, epsilon)
