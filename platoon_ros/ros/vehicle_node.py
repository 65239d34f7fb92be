"""``vehicle_node``: one vehicle's controller as an rclpy node (several per process if asked).

Vehicle i subscribes to exactly its ``/vehicle_<i>/ego_state`` and the broadcasts
``/vehicle_<k>/position`` that its law needs (``model.vehicle.inputs_of``, from the controller's inputs), and publishes
``/vehicle_<i>/cmd``. It answers step j once it holds its ego state of step j and slot j
(the ``step`` field) of every input link, whatever order DDS delivered them in. The world
publishes exactly one message per link per slot, repeating the newest held state under
loss, so a lost message never stalls a step and the stamp tells a stale one (under duplicate
and reorder faults, the slot's last copy is the one without ``frame_id = "more"``).

Every input is the world's: a copy from any other publisher (``vehicle_intake.bind_world``) is refused
and reported once per sender as ``foreign_broadcast``; bytes that do not decode, a wrong
vehicle id or a slot the run cannot be at yet are refused and change nothing
(docs/design/network-input.md). Each accepted copy goes through a ``model.faults.Receiver``
per sender (NaN/inf, future, out of order, stale, impossible speed or jump are rejected,
logged and reported on ``/vehicles/events``). A follower whose controller declares a fallback
runs it while a message of its ``fallback_when`` links is stale (``model.degradation.FallbackWatch``:
P-OVM/T-OVM to OVM on the leader, the CACCs to ACC on the predecessor or leader), subscribing
then to what the fallback reads if it did not already; the command's ``mode`` names the law
that produced it.

Run by hand, ROS-style::

    vehicle_node --ros-args -p vehicle_id:=3 -p scenario_file:=config/ring_povm.yaml
    vehicle_node --ros-args --params-file vehicles.yaml -p vehicle_id:=3
    vehicle_node --vehicle-ids 1,2,3 --ros-args -p scenario_file:=...   # three nodes, one process

With ``scenario_file`` empty, the node takes the resolved scenario from ``/world/scenario``.
With ``-p ego_source:=odometry`` its ego state comes from ``nav_msgs/Odometry`` and its command goes out
as ``geometry_msgs`` AccelStamped or Twist (``vehicle_adapter``; docs/guide/running-nodes.md).
"""

from __future__ import annotations

if __name__ == "__main__":  # started as a program: hold on to a stop request during start-up
    from platoon_ros.ros.entry import guard

    guard()

import argparse
import math
import re
import sys
import time
from collections import Counter
from typing import Any

from platoon_ros import cdr
from platoon_ros.errors import InputError, PlatoonError
from platoon_ros.model import vehicle as vehicle_model
from platoon_ros.model.degradation import FallbackWatch, triggers
from platoon_ros.model.faults import LEADER_LAWS, REACTION, Receiver, slot_limit
from platoon_ros.model.platoon import Platoon
from platoon_ros.model.spec import Scenario
from platoon_ros.ros import qos, vehicle_adapter, vehicle_sensed, vehicle_switch, wire
from platoon_ros.ros import vehicle_intake as intake
from platoon_ros.ros.interface import (  # noqa: F401
    INFO,
    MORE_FRAME,
    VEHICLE_EVENTS_TOPIC,
    cmd_topic,
    ego_topic,
    node_name,
    position_topic,
)
from platoon_ros.ros.runtime import POLL_NS, ServiceThread, StopFlag, Waiter, init_rclpy, set_scheduling, sim_time

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2
# After the last step, how long a vehicle waits for the world to take its last command.
LINGER_S = 10.0


class VehicleController(intake.GuardedInputs):
    """One vehicle node's state between steps: what it holds of each link, what it answered."""

    def __init__(self, node, p: Platoon, vehicle_id: int, scenario: Scenario, adapter=None):
        from platoon_msgs.msg import AccelerationCommand, VehicleState, WorldEvent

        road = scenario.road.type
        self.node = node
        self.p = p
        self.vehicle_id = vehicle_id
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
        self.book = intake.SenderBook()
        self.refused: Counter = Counter()
        self.next_tick = 0.0
        self.reported: Counter = Counter()  # kind -> events this vehicle sent
        self.input_subs = {k: self._subscribe(k) for k in self.inputs}
        # world.engine sumo with traffic: what its own sensor sees ahead (a human who cut in)
        self.sensor = vehicle_sensed.sensor_of(node, p, vehicle_id, scenario, VehicleState, intake.INPUT_EGO)
        # The safety layer (README "Faults and failure behaviour"): a Receiver per sender, and a
        # FallbackWatch, which switches a follower to its controller's fallback while a trigger
        # link's messages are stale. What only the fallback reads is subscribed to only then.
        from platoon_ros.model.faults import FaultPlan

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
            fallback = own.fallback(own_k)[0]
            self.watch = FallbackWatch(own, fallback.name, {k: limits[k] for k in senders})
            self.fallback_inputs = vehicle_model.senders_of(fallback, road, vehicle_id, n)
        # vehicles.overrides with from_time: the law changes at its switch steps (ros/vehicle_switch.py)
        self.switch = vehicle_switch.LawSwitch(self, p, vehicle_id, limits) if p.switches else None
        self.changed = False  # a subscription was added: the process loop rebuilds its wait set
        self.event_pub = node.create_publisher(WorldEvent, VEHICLE_EVENTS_TOPIC, qos.STEP)
        self.log = node.get_logger()
        self._cmd_type = AccelerationCommand
        self._cmd_matched = False

    def _subscribe(self, k: int):
        return self.node.create_subscription(
            self._state_type, position_topic(k), _noop, intake.INPUT_BROADCAST, raw=True
        )

    def report(self, step: int, category: int, kind: str, value: float, detail: str) -> None:
        step = min(max(step, 0), self.last_step)  # never an absurd step from the input it reports
        self.reported[kind] += 1
        self.event_pub.handle.publish_raw(
            cdr.world_event(step * self.dt_ns, step, category, kind, self.vehicle_id, value, detail)
        )

    def subscriptions(self) -> list:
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
        return super().bind() if self.adapter is None else self.adapter.bind(self)

    def topic_of(self, k: int) -> str:
        return self.adapter.topic if k == 0 and self.adapter is not None else super().topic_of(k)

    def on_ego(self, data) -> None:
        """The world's ego state: used if it decodes, is this vehicle's, finite, not older than the
        held one and within the run; else refused (it changes nothing)."""
        if self.adapter is None:
            got, describe = wire.read_vehicle_state(data), intake.describe
        else:  # an Odometry: its own acceleration is the last command
            got, describe = self.adapter.read(data, self.last_command), self.adapter.describe
        if got is None or isinstance(got, str):
            return self.refuse(0, got or "malformed", describe(data))
        _stamp, vid, x, v, a, _u, step, _last = got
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
        if self.ego is None:
            self.changed = True  # its inputs join the wait set now (run_controllers)
        self.ego = (step, x, v, a)

    def on_sensed(self, data) -> None:
        """The world's ``vehicle_<i>/sensed``: held, or refused (it changes nothing)."""
        reason = self.sensor.offer(data, self.next_step)
        if reason is not None:
            self.refuse(vehicle_sensed.SENSED, reason, intake.describe(data))

    def on_input(self, k: int, data) -> None:
        """One copy of sender k's broadcast from the world, in the order it published them.
        Refused (changing nothing) if it does not decode, names another vehicle or is for a slot
        past ``faults.slot_limit``; else validated by k's Receiver against its slot's time (a
        rejection is logged and reported, and the slot's last copy completes the slot)."""
        got = wire.read_vehicle_state(data)
        if got is None:
            return self.refuse(k, "malformed", intake.describe(data))
        stamp_ns, vid, x, v, a, u, slot, last = got
        if vid != k:
            return self.refuse(k, "wrong_vehicle", intake.describe(data))
        ego = self.ego
        if slot > slot_limit(self.next_step, None if ego is None else ego[0], self.last_step):
            return self.refuse(k, "ahead", intake.describe(data))
        now = slot * self.p.dt
        stamp = stamp_ns / 1e9
        reason = self.receivers[k].offer(now, stamp, x, v, a, u)
        if reason is not None:
            self.rejected_report(
                k,
                f"vehicle {self.vehicle_id} rejected vehicle {k}'s message stamped "
                f"{stamp:.3f} s at slot {slot}: {reason}",
                slot,
            )
        if last and slot > self.complete.get(k, -1):  # an empty frame_id: the slot's last copy
            self.complete[k] = slot

    def try_answer(self, stop: StopFlag) -> None:
        """Answer the ego step if every input link's slot has caught up with it."""
        ego = self.ego
        if ego is None or self.done or self.cmd_pub is None:
            return
        step, x, v, own_acc = ego
        if step < self.next_step:
            return
        complete = self.complete
        for k in self.inputs:
            if complete.get(k, -1) < step:
                return  # slot `step` of link k has not arrived yet (late, not lost)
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
        for k in self.input_subs:
            held = self.receivers[k].held
            if held is None:
                return
            seen[k] = held
        if law != self.own_law and self.own_memory:  # its own law's state runs on, as in the engine
            own = {"acceleration": own_acc, "last_command": self.last_command, "memory": self.memory}
            vehicle_model.command(self.p, self.vehicle_id, step, x, v, seen, **own)
        on_sensed = None
        if self.sensor is not None:  # a non-member ahead: the law (or its fallback) on what it senses
            degraded = watch is not None and watch.degraded
            on_sensed = self.sensor.command(self.p, step, x, v, seen, degraded, own_acc, self.last_command)
        if on_sensed is not None:
            acc, law = on_sensed
        else:
            acc = self._command(step, x, v, seen, law, own_acc)
        self.last_command = acc
        if not self._cmd_matched:
            self._wait_world(stop)
        if self.adapter is None:
            self._publish_raw(wire.acceleration_command(step * self.dt_ns, self.vehicle_id, step, acc, law.encode()))
        else:
            self.adapter.publish(step, acc, v)
        self.next_step = step + 1
        self.done = step >= self.last_step
        if self.done:
            self.tick(final=True)  # every refusal is reported before 'finished'
            self.report(step, INFO, "finished", math.nan, f"vehicle {self.vehicle_id} sent its last command")

    def _command(self, step: int, x: float, v: float, seen: dict, law: str, own_acc: float) -> float:
        return vehicle_model.command(
            self.p,
            self.vehicle_id,
            step,
            x,
            v,
            seen,
            model=law,
            acceleration=own_acc,
            last_command=self.last_command,
            memory=self.memory,
        )

    def _watch(self, step: int, watch: FallbackWatch) -> int | None:
        """Update the degradation at ``step`` (reported on a change); the first fallback input whose
        slot ``step`` has not arrived yet (subscribing to it if needed), or None."""
        dt, vid = self.p.dt, self.vehicle_id
        stamps = {k: None if self.receivers[k].held is None else self.receivers[k].held.stamp for k in watch.limits}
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

    def _wait_world(self, stop: StopFlag) -> None:
        # Once, before the first command: a volatile sample written before the world's
        # subscription matched would never reach it.
        # (a real vehicle's command topic has no world, and maybe no one, on /vehicles/events)
        events = self.adapter is None
        while (
            self.cmd_pub.get_subscription_count() == 0 or (events and self.event_pub.get_subscription_count() == 0)
        ) and not stop.stopped:
            time.sleep(0.002)
        self._cmd_matched = True


def _noop(_msg) -> None:
    """Messages are taken by the wait loop, not by callbacks."""


def declare_parameters(node, vehicle_id: int):
    from rcl_interfaces.msg import IntegerRange, ParameterDescriptor

    from platoon_ros.scenario import MAX_VEHICLES

    node.declare_parameter(
        "vehicle_id",
        vehicle_id,
        ParameterDescriptor(
            description="this vehicle's id, 1..N counted from the back; N is the platoon leader. It decides "
            "the vehicle, whatever the node is called",
            read_only=True,
            integer_range=[IntegerRange(from_value=1, to_value=MAX_VEHICLES, step=1)],
        ),
    )
    node.declare_parameter(
        "scenario_file",
        "",
        ParameterDescriptor(
            description="scenario YAML (the launcher passes the resolved one); empty: take it from world/scenario",
            read_only=True,
        ),
    )
    vehicle_adapter.declare(node)
    return int(node.get_parameter("vehicle_id").value), str(node.get_parameter("scenario_file").value)


def _vehicle_ids(opts, ros_args: list[str]) -> list[int]:
    """From --vehicle-ids, else ``-p vehicle_id:=N``, else the params files' ``vehicle_id``."""
    if opts.vehicle_ids:
        try:
            ids = [int(t) for t in opts.vehicle_ids.split(",") if t.strip()]
        except ValueError:
            raise UsageError(f"--vehicle-ids {opts.vehicle_ids!r}: must be comma-separated integers") from None
        if not ids or any(i < 1 for i in ids) or len(set(ids)) != len(ids):
            raise UsageError(f"--vehicle-ids {opts.vehicle_ids!r}: must be distinct ids >= 1")
        return ids
    found = None
    for n, arg in enumerate(ros_args):
        if arg in ("-p", "--param") and n + 1 < len(ros_args):
            m = re.fullmatch(r"(?:[\w/*]*:)?vehicle_id:=(.*)", ros_args[n + 1])
            if m:
                found = m.group(1)
        if arg == "--params-file" and n + 1 < len(ros_args) and found is None:
            found = _vehicle_id_from_params_file(ros_args[n + 1])
    if found is None:
        raise UsageError("no vehicle id: give -p vehicle_id:=N (in --ros-args) or --vehicle-ids 1,2,3")
    try:
        vid = int(found)
    except (TypeError, ValueError):
        raise UsageError(f"vehicle_id {found!r}: must be an integer >= 1") from None
    if vid < 1:
        raise UsageError(f"vehicle_id {vid}: must be an integer >= 1")
    return [vid]


def _vehicle_id_from_params_file(path: str):
    from platoon_ros.untrusted import load_yaml_file

    try:
        data = load_yaml_file(path, "--params-file") or {}
    except InputError as err:
        raise UsageError(str(err)) from None
    if not isinstance(data, dict):
        raise UsageError(f"--params-file {path!r}: not a YAML mapping of node names")
    ids = {
        str(v["ros__parameters"]["vehicle_id"])
        for v in data.values()
        if isinstance(v, dict) and isinstance(v.get("ros__parameters"), dict) and "vehicle_id" in v["ros__parameters"]
    }
    return ids.pop() if len(ids) == 1 else None


def _one_name_for_all(ids: list[int], ros_args: list[str]) -> None:
    """Several vehicles in one process and a process-wide ``-r __node:=NAME``: refused before any
    node exists (every node would be NAME; the world tells vehicles apart by their nodes)."""
    for n, arg in enumerate(ros_args[:-1]):
        m = re.fullmatch(r"__(?:node|name):=(.*)", ros_args[n + 1]) if arg in ("-r", "--remap") else None
        if m and len(ids) > 1:
            raise UsageError(
                f"--vehicle-ids {','.join(map(str, ids))} with -r {ros_args[n + 1]}: every node of the process "
                f"would be named {m.group(1)}; rename each node on its own (-r vehicle_{ids[0]}:__node:=NAME) "
                f"or run one vehicle per process"
            )


def _distinct_names(nodes, ids: list[int]) -> None:
    """The world tells vehicles apart by their nodes: one process's nodes need distinct names
    (a process-wide ``-r __node:=NAME`` gives them all one; ``-r vehicle_4:__node:=car4`` does not)."""
    names: dict[str, int] = {}
    for node, vid in zip(nodes, ids):
        name = node.get_fully_qualified_name()
        if name in names:
            raise UsageError(
                f"vehicles {names[name]} and {vid} would both be node {name}: rename each node on its own "
                f"(-r vehicle_{vid}:__node:=NAME) or run one vehicle per process"
            )
        names[name] = vid


class UsageError(InputError):
    """A bad flag or parameter of the vehicle process: one line, exit status 2."""


def main(argv: list[str] | None = None) -> int:
    import rclpy
    from rclpy.exceptions import ParameterException
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.utilities import remove_ros_args

    from platoon_ros.scenario import load_scenario, resolve

    argv = sys.argv if argv is None else argv
    parser = argparse.ArgumentParser(prog="vehicle_node", description="one (or several) platoon vehicle nodes")
    parser.add_argument("--vehicle-ids", help="host these vehicles (comma-separated ids) in this process")
    opts = parser.parse_args(remove_ros_args(argv)[1:])
    ros_args = argv[argv.index("--ros-args") + 1 :] if "--ros-args" in argv else []
    stop = StopFlag().install()
    try:
        ids = _vehicle_ids(opts, ros_args)
        _one_name_for_all(ids, ros_args)
    except UsageError as err:
        print(f"vehicle_node: error: {err}", file=sys.stderr)
        return EXIT_USAGE
    if not set_scheduling("vehicle_node") or not init_rclpy(argv, "vehicle_node"):
        return EXIT_USAGE
    nodes = []
    try:
        controllers = []
        adapters = []
        scenario: Scenario | None = None
        for vid in ids:
            # -r __node:=NAME may rename it: the vehicle_id parameter, not the name, says which vehicle it is
            node = Node(node_name(vid), parameter_overrides=[Parameter("vehicle_id", value=vid)])
            nodes.append(node)
            _vid, scenario_file = declare_parameters(node, vid)
            adapters.append(vehicle_adapter.config_of(node, vid))
            if scenario is None:
                if scenario_file:
                    scenario = load_scenario(scenario_file)
                else:
                    scenario = resolve(intake.scenario_from_world(node, stop, UsageError))
            n = scenario.vehicles.count
            if vid > n:
                raise UsageError(f"vehicle_id {vid}: the scenario has vehicles 1..{n}")
            refused = sim_time(node, scenario.simulation.time_mode)
            if refused:
                raise UsageError(refused)
        assert scenario is not None  # ids is never empty (_vehicle_ids)
        _distinct_names(nodes, ids)
        p = Platoon.from_scenario(scenario)
        for node, vid, adapter in zip(nodes, ids, adapters):
            controllers.append(VehicleController(node, p, vid, scenario, adapter))
        services = ServiceThread(nodes[0].context, nodes).start()
        try:
            return run_controllers(nodes, controllers, stop)
        finally:
            services.stop()
    except InputError as err:  # a flag, parameter, scenario or controller: one line, exit 2
        print(f"vehicle_node: error: {err}", file=sys.stderr)
        return EXIT_USAGE
    except PlatoonError as err:  # a failure raised on purpose, not bad input: one line, exit 1
        print(f"vehicle_node: error: {err}", file=sys.stderr)
        return EXIT_FAILED
    except ParameterException as err:
        print(f"vehicle_node: error: bad parameter: {str(err).splitlines()[0]}", file=sys.stderr)
        return EXIT_USAGE
    finally:
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()


def run_controllers(nodes, controllers: list[VehicleController], stop: StopFlag) -> int:
    """The process's loop: one wait set over every hosted vehicle's subscriptions."""

    def wait_set():
        # ego states first (a copy's slot is judged against the ego step); a vehicle's inputs
        # only once it holds an ego state, so a restarted one knows the step the run is at
        route = {c.ego_sub: (c, 0) for c in controllers}
        route.update((c.sensor.sub, (c, vehicle_sensed.SENSED)) for c in controllers if c.sensor is not None)
        for c in controllers:
            if c.ego is not None:
                for k, s in c.input_subs.items():
                    route[s] = (c, k)
            c.changed = False
        return route, Waiter(nodes[0].context, list(route))

    route, waiter = wait_set()
    pending = list(controllers)
    while pending and not stop.stopped:  # match the inputs, bind them to the world, then offer the command topic
        for c in [c for c in pending if c.inputs_matched() and c.bind()]:
            c.create_command_publisher()
            pending.remove(c)
        if pending:
            waiter.wait(5_000_000)
    running = len(controllers)
    next_tick = 0.0
    while running and not stop.stopped:
        ready = waiter.wait(POLL_NS)
        now = time.monotonic()
        if now >= next_tick:  # one clock read per wake-up, not one tick per hosted vehicle
            next_tick = now + intake.TICK_S
            for c in controllers:
                c.tick()
        for sub in ready:
            c, k = route[sub]
            c.take(sub, k)
            c.try_answer(stop)
            if c.changed:  # a degraded follower subscribed to its predecessor
                route, waiter = wait_set()
                break
            if c.done:
                running = sum(not x.done for x in controllers)
    if stop.stopped:
        return EXIT_OK if stop.signal is not None else EXIT_FAILED
    deadline = time.monotonic() + LINGER_S  # let the world take the last commands before we vanish
    while (
        time.monotonic() < deadline
        and not stop.stopped
        and any(c.cmd_pub.get_subscription_count() for c in controllers)
    ):
        waiter.wait(20_000_000)
    return EXIT_OK


def main_exit() -> None:
    sys.exit(main())


if __name__ == "__main__":
    main_exit()
