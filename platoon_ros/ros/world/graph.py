"""Before step 0 and after the last step: the graph and the observers the world waits for, and the
idle loop that keeps taking messages meanwhile."""

from __future__ import annotations

import time

from platoon_ros import cdr
from platoon_ros.errors import show_ids
from platoon_ros.ros.interface import node_of
from platoon_ros.ros.runtime import POLL_NS
from platoon_ros.ros.world.outcome import OBSERVER_ACK_S, Interrupted, RunFailed
from platoon_ros.ros.world.state import WorldState


class GraphWaits(WorldState):
    """Waits before step 0 and after the last step. (Part of ``WorldNode``.)"""

    def publish_scenario(self) -> None:
        from platoon_ros.scenario import dump

        self.pub_scenario.publish(cdr.string(dump(self.s)))

    def graph_complete(self) -> bool:
        """Every vehicle's subscriptions and command publisher are matched with ours."""
        if any(p.get_subscription_count() < 1 for p in self.pub_ego):
            return False
        if any(p.get_subscription_count() < self.listeners[k] for k, p in enumerate(self.pub_pos, 1)):
            return False
        if not all(s.get_publisher_count() >= 1 for s in self.sub_cmd):
            return False
        if self.pids_file and not self.read_pids():
            return False
        if not all(self.cmd_gid[i] is not None or self.bind_commands(i) for i in range(self.n)):
            return False
        bound = set(self.event_vehicle.values())
        if len(bound) >= self.n:
            return True
        publishers = self.event_publishers()  # one graph query for every vehicle still unbound
        return all(i in bound or self.bind_events(i, publishers=publishers) for i in range(self.n))

    def wait_graph(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while not self.graph_complete():
            if self.stop.stopped:
                raise Interrupted()
            if time.monotonic() > deadline:
                raise RunFailed(f"the graph did not complete within {timeout_s:g} s: {self.missing_in_graph()}")
            self._idle(20_000_000)

    def missing_in_graph(self) -> str:
        ego = [i for i, p in enumerate(self.pub_ego, 1) if p.get_subscription_count() < 1]
        cmd = [i for i, s in enumerate(self.sub_cmd, 1) if s.get_publisher_count() < 1]
        unbound = [i + 1 for i in range(self.n) if self.cmd_gid[i] is None and i + 1 not in ego + cmd]
        return (
            f"no ego_state subscriber for vehicle(s) {show_ids(ego) if ego else '-'}, "
            f"no cmd publisher for vehicle(s) {show_ids(cmd) if cmd else '-'}"
        ) + (
            f", no single node that both publishes vehicle_<i>/cmd and subscribes to vehicle_<i>/ego_state "
            f"for vehicle(s) {show_ids(unbound)}"
            if unbound
            else ""
        )

    def wait_observers(self, timeout_s: float) -> None:
        """Until ``observers`` readers of the run are matched on both topics an observer needs:
        /world/states and the latched /world/scenario (counted without vehicle nodes, which may
        read it too). A live view, recorder or live analysis then gets every step from step 0,
        and the scenario even if the run is over before it would have matched later."""
        deadline = time.monotonic() + timeout_s
        while (seen := self.observers_matched()) < self.observers:
            if self.stop.stopped:
                raise Interrupted()
            if time.monotonic() > deadline:
                raise RunFailed(
                    f"{seen} of {self.observers} observer(s) on /world/states and /world/scenario "
                    f"within {timeout_s:g} s"
                )
            self._idle(20_000_000)

    def observers_matched(self) -> int:
        vehicles = set(self.vehicle_index)  # bound at graph completion
        scenario = sum(
            1 for e in self.node.get_subscriptions_info_by_topic(self.scenario_topic) if node_of(e) not in vehicles
        )
        return min(self.pub_states.get_subscription_count(), scenario)

    def hold(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            if self.stop.stopped:
                raise Interrupted()
            self._idle(min(POLL_NS, int((deadline - time.monotonic()) * 1e9) + 1))

    def _idle(self, timeout_ns: int) -> None:
        for sub in self.waiter.wait(timeout_ns):
            self._take(sub, -1, None)

    def finish_events(self) -> None:
        """After the last step: take every live vehicle's last events (each says 'finished' after
        its last command), so the bag holds every reaction; at most step_timeout s."""
        deadline = time.monotonic() + self.step_timeout
        while any(not self.dead[i] and i + 1 not in self.finished for i in range(self.n)):
            if time.monotonic() > deadline or self.stop.stopped:
                return
            self._idle(20_000_000)

    def flush_observers(self, timeout_s: float = OBSERVER_ACK_S) -> None:
        """Before the world exits: its reliable readers (observers of /world/states, /world/events,
        /world/scenario) acknowledge every sample. A reader that the world counted as matched may
        not have matched the world yet when the first steps went out; it gets them repaired from
        the writer's history, which needs the writer alive until then."""
        from rclpy.duration import Duration

        for pub in (self.pub_states, self.pub_events, self.pub_scenario):
            if pub.get_subscription_count():
                pub.wait_for_all_acked(Duration(nanoseconds=int(timeout_s * 1e9)))
