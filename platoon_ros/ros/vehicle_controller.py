"""One vehicle's state between steps (``VehicleController``): what it holds of each link, when it
can answer a step, and its command. ``vehicle_node`` hosts one or several of them in a process.

The hot path per step (bench/FINDINGS.md, wave 2): a copy is decoded once (``codec``'s one-unpack
path), checked by the sender's ``model.faults.Receiver``, and the command comes from a
``model.vehicle.CommandPlan`` per law, built once (the same controller and bits as
``model.vehicle.command``, without its per-step look-ups).

Realtime (docs/design/lockstep.md, "A vehicle that falls behind"): the world publishes on the
clock, its slot j + 1 broadcasts before its step j + 1 ego states, so a vehicle that has not
answered step j yet may be handed slot j + 1. It holds it (and, when a copy is further ahead,
takes its newest ego state first), then answers its newest ego step with the newest broadcasts:
a vehicle that falls behind skips to the present instead of refusing what is ahead of it.
In lockstep the world publishes slot j + 1 only after it took every step j command, so a copy
beyond ``faults.slot_limit`` is refused as ``ahead`` there, as before.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from typing import Any

from platoon_ros import cdr, codec
from platoon_ros.model import vehicle as vehicle_model
from platoon_ros.model.degradation import FallbackWatch, triggers
from platoon_ros.model.faults import LEADER_LAWS, REACTION, FaultPlan, Receiver, slot_limit
from platoon_ros.model.platoon import Platoon
from platoon_ros.model.spec import Scenario
from platoon_ros.ros import qos, vehicle_adapter, vehicle_sensed, vehicle_switch, wire
from platoon_ros.ros import vehicle_intake as intake
from platoon_ros.ros.interface import INFO, VEHICLE_EVENTS_TOPIC, cmd_topic, ego_topic, position_topic
from platoon_ros.ros.runtime import StopFlag

_decode = codec.decode_vehicle_state
_Malformed = codec.Malformed


# Events held before the world can take them: refusals are rate-limited (vehicle_intake), so
# this is reached only by a flood of many senders; the rest are counted in one log line.
MAX_HELD_REPORTS = 1024


def _noop(_msg: Any) -> None:
    """Messages are taken by the wait loop, not by callbacks."""


class VehicleController(intake.GuardedInputs):
    """One vehicle node's state between steps: what it holds of each link, what it answered."""

    def __init__(self, node: Any, p: Platoon, vehicle_id: int, scenario: Scenario, adapter: Any = None):
        from platoon_msgs.msg import AccelerationCommand, VehicleState, WorldEvent

        road = scenario.road.type
        self.node = node
        self.p = p
        self.vehicle_id = vehicle_id
        self.realtime = scenario.simulation.time_mode == "realtime"
        self.inputs = vehicle_model.inputs_of(p, road, vehicle_id)
        self.dt_ns = int(round(p.dt * 1e9))
        self.last_step = p.steps
        self.ego: tuple[int, float, float, float] | None = None  # (step, position, velocity, acceleration)
        self.last_command = 0.0  # what this vehicle commanded at the step before
        self.memory: dict[str, float] = {}  # its controller's state from step to step
        self.complete: dict[int, int] = {}  # sender -> newest complete slot
        self.next_step = 0
        self.done = False
        self.cmd_pub: Any = None  # an rclpy publisher, from create_command_publisher
        self._state_type = VehicleState
        # ego_source odometry (vehicle_adapter): the ego state from nav_msgs/Odometry, the command as
        # geometry_msgs; None: both from and to the world
        self.adapter = None if adapter is None else vehicle_adapter.OdometryAdapter(node, adapter, vehicle_id, p.dt)
        if self.adapter is None:
            self.ego_sub = node.create_subscription(
                VehicleState, ego_topic(vehicle_id), _noop, intake.INPUT_EGO, raw=True
            )
        else:
            self.ego_sub = self.adapter.subscription
        # Who may publish the inputs: the world's gid per topic (0: the ego state, k: sender k),
        # bound before the command publisher is offered (bind_world); refused copies by reason.
        self.world_prefix: bytes | None = None
        self.world_gid: dict[int, bytes] = {}
        self._take_plans: dict[int, tuple[Any, bytes | None, list[int] | None, Any, Any, Any]] = {}  # intake.take
        self.book = intake.SenderBook()
        self.refused: Counter[str] = Counter()
        self.next_tick = 0.0
        self.reported: Counter[str] = Counter()  # kind -> events this vehicle sent
        self.input_subs: dict[int, Any] = {k: self._subscribe(k) for k in self.inputs}
        # world.engine sumo with traffic: what its own sensor sees ahead (a human who cut in)
        self.sensor = vehicle_sensed.sensor_of(node, p, vehicle_id, scenario, VehicleState, intake.INPUT_EGO)
        # The safety layer (docs/design/faults.md): a Receiver per sender, and a FallbackWatch,
        # which switches a follower to its controller's fallback while a trigger link's messages
        # are stale. What only the fallback reads is subscribed to only then.
        limits = FaultPlan.limits_of(scenario)
        self.receivers = {k: Receiver(limits[k]) for k in range(1, p.count + 1)}
        n = p.count
        own, own_k = vehicle_model.law_of(p, vehicle_id)  # its own (vehicles.overrides)
        self.own_law = own.name
        self.own_memory = bool(own.memory)
        self.watch: FallbackWatch | None = None
        self.fallback_inputs: tuple[int, ...] = ()
        senders = triggers(own, p.ring, vehicle_id, n)
        if senders:
            got = own.fallback(own_k)
            assert got is not None  # a law with trigger links declares its fallback (degradation.triggers)
            fallback = got[0]
            self.watch = FallbackWatch(own, fallback.name, {k: limits[k] for k in senders})
            self.fallback_inputs = vehicle_model.senders_of(fallback, road, vehicle_id, n)
        self.plans: dict[str, tuple[vehicle_model.CommandPlan, bytes]] = {}  # law -> (its plan, mode bytes)
        self._held_of = [(k, self.receivers[k]) for k in self.input_subs]  # what a command reads
        # vehicles.overrides with from_time: the law changes at its switch steps (ros/vehicle_switch.py)
        self.switch = vehicle_switch.LawSwitch(self, p, vehicle_id, limits) if p.switches else None
        self.changed = False  # a subscription was added: the process loop rebuilds its wait set
        self.parked: dict[int, list[Any]] = {}  # sender -> lockstep copies one slot ahead (_park)
        self.event_pub = node.create_publisher(WorldEvent, VEHICLE_EVENTS_TOPIC, qos.STEP)
        self.log = node.get_logger()
        self._cmd_type = AccelerationCommand
        self._cmd_matched = False
        self._publish_raw: Any = None
        self._held: list[bytes] = []  # events reported before the world can take them (report)
        self.dropped_reports = 0

    def _subscribe(self, k: int) -> Any:
        return self.node.create_subscription(
            self._state_type, position_topic(k), _noop, intake.INPUT_BROADCAST, raw=True
        )

    def report(self, step: int, category: int, kind: str, value: float, detail: str) -> None:
        """An event on /vehicles/events; held (in order) until the world can take it (:meth:`flush_reports`)."""
        step = min(max(step, 0), self.last_step)  # never an absurd step from the input it reports
        self.reported[kind] += 1
        data = cdr.world_event(step * self.dt_ns, step, category, kind, self.vehicle_id, value, detail)
        if not self._held and self._events_ready():
            self.event_pub.handle.publish_raw(data)
        elif len(self._held) < MAX_HELD_REPORTS:
            self._held.append(data)
        else:
            self.dropped_reports += 1

    def _events_ready(self) -> bool:
        """The world takes this vehicle's events once it has bound them, before its step 0 ego
        state, and a volatile sample reaches only a reader the writer has matched: a refusal of a
        copy taken before (the ego and sensed topics are taken from the start) waits for both."""
        if self.ego is None:
            return False
        return self.adapter is not None or self._cmd_matched or self.event_pub.get_subscription_count() > 0

    def flush_reports(self, final: bool = False) -> None:
        """The held events, in the order they were reported (``final``: now, whoever listens)."""
        if self._held and (final or self._events_ready()):
            publish = self.event_pub.handle.publish_raw
            for data in self._held:
                publish(data)
            self._held.clear()
            if self.dropped_reports:
                self.log.warning(
                    f"vehicle {self.vehicle_id}: {self.dropped_reports} events over {MAX_HELD_REPORTS} held"
                )

    def tick(self, final: bool = False) -> None:
        self.flush_reports()
        super().tick(final)
        self.flush_reports(final)

    def subscriptions(self) -> list[Any]:
        extra = [] if self.sensor is None else [self.sensor.sub]
        return [self.ego_sub, *self.input_subs.values(), *extra]

    def inputs_matched(self) -> bool:
        return all(s.get_publisher_count() > 0 for s in self.subscriptions())

    def create_command_publisher(self) -> None:
        """Only once every input is matched: the world's matched cmd subscription then tells
        it that this vehicle can hear step 0."""
        if self.adapter is not None:
            self.cmd_pub = self.adapter.create_publisher()
            return
        self.cmd_pub = self.node.create_publisher(self._cmd_type, cmd_topic(self.vehicle_id), qos.STEP)
        self._publish_raw = self.cmd_pub.handle.publish_raw  # rclpy's publish() minus its type checks

    def bind(self) -> bool:
        return super().bind() if self.adapter is None else bool(self.adapter.bind(self))

    def topic_of(self, k: int) -> str:
        return str(self.adapter.topic) if k == 0 and self.adapter is not None else super().topic_of(k)

    def on_ego(self, data: Any) -> None:
        """The world's ego state: used if it decodes, is this vehicle's, finite, not older than the
        held one and within the run; else refused (it changes nothing)."""
        if self.adapter is None:
            try:
                _stamp, vid, x, v, a, _u, step, _frame = _decode(data)
            except _Malformed:
                return self.refuse(0, "malformed", intake.describe(data))
            describe = intake.describe
        else:  # an Odometry: its own acceleration is the last command
            got = self.adapter.read(data, self.last_command)
            if got is None or isinstance(got, str):
                return self.refuse(0, got or "malformed", self.adapter.describe(data))
            _stamp, vid, x, v, a, _u, step, _last = got
            describe = self.adapter.describe
        reason = (
            "wrong_vehicle"
            if vid != self.vehicle_id
            else "beyond_run"
            if step > self.last_step
            else "not_finite"
            if not (math.isfinite(x) and math.isfinite(v))
            else "out_of_order"
            if self.ego is not None and step < self.ego[0]
            else None
        )
        if reason is not None:
            return self.refuse(0, reason, describe(data))
        first = self.ego is None
        self.ego = (step, x, v, a)
        if self.parked:
            self._unpark()
        if first:
            self.changed = True  # its inputs join the wait set now (vehicle_node.StepLoop.build)
            self.flush_reports()

    def on_sensed(self, data: Any) -> None:
        """The world's ``vehicle_<i>/sensed``: held, or refused (it changes nothing)."""
        assert self.sensor is not None  # only its subscription routes here
        reason = self.sensor.offer(data, self.next_step)
        if reason is not None:
            self.refuse(vehicle_sensed.SENSED, reason, intake.describe(data))

    def slot_limit(self) -> int:
        """The newest slot this vehicle may take now (``faults.slot_limit``; in realtime one more:
        the world publishes slot j + 1's broadcasts before step j + 1's ego states)."""
        ego = self.ego
        limit = slot_limit(self.next_step, None if ego is None else ego[0], self.last_step)
        return min(limit + 1, self.last_step) if self.realtime else limit

    def on_input(self, k: int, data: Any) -> None:
        """One copy of sender k's broadcast from the world, in the order it published them.
        Refused (changing nothing) if it does not decode, names another vehicle or is for a slot
        past :meth:`slot_limit`; else validated by k's Receiver against its slot's time (a
        rejection is logged and reported, and the slot's last copy completes the slot)."""
        try:
            stamp_ns, vid, x, v, a, u, slot, frame = _decode(data)
        except _Malformed:
            return self.refuse(k, "malformed", intake.describe(data))
        if vid != k:
            return self.refuse(k, "wrong_vehicle", intake.describe(data))
        if slot > self.slot_limit():
            # realtime: the world sent this slot after a newer ego state than the one held; take it
            if not (self.realtime and self._newer_ego() and slot <= self.slot_limit()):
                if not self.realtime and slot == self.slot_limit() + 1 and self._park(k, data):
                    return  # lockstep, one step ahead: a restarted vehicle's held ego lags (see _park)
                return self.refuse(k, "ahead", intake.describe(data))
        stamp = stamp_ns / 1e9
        reason = self.receivers[k].offer(slot * self.p.dt, stamp, x, v, a, u)
        if reason is not None:
            self.rejected_report(
                k,
                f"vehicle {self.vehicle_id} rejected vehicle {k}'s message stamped "
                f"{stamp:.3f} s at slot {slot}: {reason}",
                slot,
            )
        if not frame and slot > self.complete.get(k, -1):  # an empty frame_id: the slot's last copy
            self.complete[k] = slot

    def _newer_ego(self) -> bool:
        """Take the ego states waiting now (realtime, a copy ahead of the held one); True if one was newer."""
        before = self.ego
        self.take(self.ego_sub, 0)
        return self.ego is not before

    def try_answer(self, stop: StopFlag) -> None:
        """Answer the ego step if every input link's slot has caught up with it."""
        ego = self.ego
        if ego is None or self.done or self.cmd_pub is None:
            return
        step, x, v, own_acc = ego
        if step < self.next_step:
            return
        if not self._cmd_matched and not self.world_matched():
            return  # the process loop comes back (vehicle_node: a short wait while one is unmatched)
        complete = self.complete
        behind = False
        for k in self.inputs:
            got = complete.get(k, -1)
            if got < step:
                return  # slot `step` of link k has not arrived yet (late, not lost)
            behind = behind or got > step
        if behind and self.realtime:
            return  # its deadline is past: the world sent the next step (its ego state follows), answer that
        if self.sensor is not None and not self.sensor.ready(step):
            return  # what its sensor sees at `step` has not arrived yet
        if self.switch is not None:
            self.switch.at(step)
        law = self.own_law
        watch = self.watch
        if watch is not None:
            if self._watch(step, watch) is not None:
                return  # a fallback input subscribed just now: slot `step` of it comes from the history
            law = watch.law
        seen = {}
        for k, receiver in self._held_of:
            held = receiver.held
            if held is None:
                return
            seen[k] = held
        if law != self.own_law and self.own_memory:  # its own law's state runs on, as in the engine
            vehicle_model.command(
                self.p, self.vehicle_id, step, x, v, seen, None, own_acc, self.last_command, self.memory
            )
        plan, mode = self.plans.get(law) or self._plan(law, step)
        on_sensed = None
        if self.sensor is not None:  # a non-member ahead: the law (or its fallback) on what it senses
            degraded = watch is not None and watch.degraded
            on_sensed = self.sensor.command(self.p, step, x, v, seen, degraded, own_acc, self.last_command)
        if on_sensed is not None:
            acc, law = on_sensed
            mode = law.encode()
        else:
            acc = plan(step, x, v, seen, own_acc, self.last_command, self.memory)
        self.last_command = acc
        if self.adapter is None:
            # wire's name, looked up at the call: test/poison_site replaces it to send poisoned commands
            self._publish_raw(wire.acceleration_command(step * self.dt_ns, self.vehicle_id, step, acc, mode))
        else:
            self.adapter.publish(step, acc, v)
        self.next_step = step + 1
        if self.parked:
            self._unpark()
        self.done = step >= self.last_step
        if self.done:
            self.tick(final=True)  # every refusal is reported before 'finished'
            self.report(step, INFO, "finished", math.nan, f"vehicle {self.vehicle_id} sent its last command")

    def _plan(self, law: str, step: int) -> tuple[vehicle_model.CommandPlan, bytes]:
        """The command plan of ``law`` (its own, or its fallback's), built at its first use in the
        stretch of steps of one controller schedule (``LawSwitch.at`` forgets the plans at a switch)."""
        plan = vehicle_model.CommandPlan(self.p, self.vehicle_id, law, step)
        got = self.plans[law] = (plan, law.encode())
        return got

    def _watch(self, step: int, watch: FallbackWatch) -> int | None:
        """Update the degradation at ``step`` (reported on a change); the first fallback input whose
        slot ``step`` has not arrived yet (subscribing to it if needed), or None."""
        dt, vid = self.p.dt, self.vehicle_id
        stamps = {k: None if (h := self.receivers[k].held) is None else h.stamp for k in watch.limits}
        change = watch.update(step * dt, stamps)
        if change is not None:
            k, age = watch.stalest
            leader_law = self.own_law in LEADER_LAWS
            if change == "degraded":
                what = "leader message" if leader_law else f"vehicle {k}'s message"
                detail = f"vehicle {vid}: {what} {age:.3g} s old, falls back from {self.own_law} to {watch.law}"
            else:
                what = "fresh leader message" if leader_law else "fresh messages"
                detail = f"vehicle {vid}: {what}, back to {self.own_law}"
            self.log.warning(detail)
            self.report(step, REACTION, change, age, detail)
        if not watch.degraded:
            return None
        for k in self.fallback_inputs:
            if k not in self.input_subs:
                self.input_subs[k] = self._subscribe(k)  # lazily: it gets slot `step` from the history
                self._held_of = [(s, self.receivers[s]) for s in self.input_subs]
                self.changed = True  # bound to the world's gid at its first copy (_late_bind)
                self.report(
                    step,
                    INFO,
                    "subscribed",
                    float(k),
                    f"vehicle {vid} subscribes to {position_topic(k)} for {watch.law} (its inputs are stale)",
                )
            if self.complete.get(k, -1) < step:
                return k
        return None

    def world_matched(self) -> bool:
        """Whether the world's subscriptions to this vehicle's command (and events) have matched:
        a volatile sample written before would never reach it. Checked, never waited for, so one
        vehicle of a large group does not hold up the others (a real vehicle's command topic has no
        world, and maybe no one on /vehicles/events)."""
        events = self.adapter is None
        self._cmd_matched = self.cmd_pub.get_subscription_count() > 0 and (
            not events or self.event_pub.get_subscription_count() > 0
        )
        return self._cmd_matched

    def _wait_world(self, stop: StopFlag) -> None:
        """Until :meth:`world_matched` (tests that drive one controller by hand)."""
        while not self.world_matched() and not stop.stopped:
            time.sleep(0.002)
