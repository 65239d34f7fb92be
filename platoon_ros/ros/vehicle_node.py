"""``vehicle_node``: one vehicle's controller as an rclpy node (several per process if asked).

Vehicle i subscribes to exactly its ``/vehicle_<i>/ego_state`` and the broadcasts
``/vehicle_<k>/position`` that its law needs (``model.vehicle.inputs_of``, from the controller's inputs), and publishes
``/vehicle_<i>/cmd``. This module is the process: its flags and parameters, and its loop (one wait set over
every hosted vehicle's subscriptions); what one vehicle holds, refuses and answers is
``vehicle_controller.VehicleController``, what it takes from whom ``vehicle_intake`` (docs/design/network-input.md).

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
import faulthandler
import re
import sys
import time
from typing import Any

from platoon_ros.errors import InputError, PlatoonError
from platoon_ros.model.platoon import Platoon
from platoon_ros.model.spec import Scenario
from platoon_ros.ros import vehicle_adapter, vehicle_sensed
from platoon_ros.ros import vehicle_intake as intake
from platoon_ros.ros.interface import (  # noqa: F401 (the names tests and tools take from here)
    INFO,
    MORE_FRAME,
    VEHICLE_EVENTS_TOPIC,
    cmd_topic,
    ego_topic,
    node_name,
    position_topic,
)
from platoon_ros.ros.runtime import (
    POLL_NS,
    ServiceThread,
    StopFlag,
    Waiter,
    bounded_teardown,
    init_rclpy,
    set_scheduling,
    sim_time,
)
from platoon_ros.ros.vehicle_controller import VehicleController

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2
# After the last step, how long a vehicle waits for the world to take its last command.
LINGER_S = 10.0
# While a hosted vehicle's command topic is not matched yet, the loop looks again this often.
UNMATCHED_POLL_NS = 2_000_000


def declare_parameters(node: Any, vehicle_id: int) -> tuple[int, str]:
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


def _vehicle_ids(opts: argparse.Namespace, ros_args: list[str]) -> list[int]:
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


def _vehicle_id_from_params_file(path: str) -> str | None:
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


def _distinct_names(nodes: list[Any], ids: list[int]) -> None:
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
    from rclpy.utilities import remove_ros_args

    argv = sys.argv if argv is None else argv
    parser = argparse.ArgumentParser(prog="vehicle_node", description="one (or several) platoon vehicle nodes")
    parser.add_argument("--vehicle-ids", help="host these vehicles (comma-separated ids) in this process")
    parser.add_argument(
        "--no-parameter-services",
        action="store_true",
        help="its nodes offer no parameter (or type description) services: 14 DDS endpoints fewer per node, "
        "so a large group starts faster",
    )
    opts = parser.parse_args(remove_ros_args(argv)[1:])
    ros_args = argv[argv.index("--ros-args") + 1 :] if "--ros-args" in argv else []
    stop = StopFlag().install()
    try:
        ids = _vehicle_ids(opts, ros_args)
        _one_name_for_all(ids, ros_args)
    except UsageError as err:
        print(f"vehicle_node: error: {err}", file=sys.stderr)
        return EXIT_USAGE
    faulthandler.enable()  # a crash in rclpy or Fast DDS leaves every thread's Python stack on stderr
    if not set_scheduling("vehicle_node") or not init_rclpy(argv, "vehicle_node"):
        return EXIT_USAGE
    nodes: list[Any] = []
    code = EXIT_FAILED
    try:
        code = _host(opts, ros_args, ids, stop, nodes)
    finally:
        with bounded_teardown("vehicle_node", lambda: code):
            for node in nodes:
                node.destroy_node()
            rclpy.try_shutdown()
    return code


def _host(opts: argparse.Namespace, ros_args: list[str], ids: list[int], stop: StopFlag, nodes: list[Any]) -> int:
    """Create the vehicles' nodes (into ``nodes``, for the caller's teardown) and run them: the exit status."""
    from rclpy.exceptions import ParameterException
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from platoon_ros.scenario import load_scenario, resolve

    try:
        controllers = []
        adapters = []
        scenario: Scenario | None = None
        for vid in ids:
            # -r __node:=NAME may rename it: the vehicle_id parameter, not the name, says which vehicle it is
            offer = not opts.no_parameter_services
            overrides = [Parameter("vehicle_id", value=vid)]
            if not offer:  # rclpy's type description service too: the node then offers no service
                overrides.append(Parameter("start_type_description_service", value=False))
            node = Node(node_name(vid), parameter_overrides=overrides, start_parameter_services=offer)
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


class StepLoop:
    """The process's loop over its hosted vehicles: one wait set over every vehicle's
    subscriptions; :meth:`once` is one wake-up (each ready subscription taken, and its vehicle
    answers if it can)."""

    def __init__(self, nodes: list[Any], controllers: list[VehicleController], stop: StopFlag):
        self.nodes, self.controllers, self.stop = nodes, controllers, stop
        self.unmatched = list(controllers)  # whose command the world may not hear yet (VehicleController.world_matched)
        self.running = len(controllers)
        self.next_tick = 0.0
        self.build()

    def build(self) -> None:
        """The wait set: ego states first (a copy's slot is judged against the ego step); a
        vehicle's inputs only once it holds an ego state, so a restarted one knows the step the run is at."""
        controllers = self.controllers
        route = {c.ego_sub: (c, 0) for c in controllers}
        route.update((c.sensor.sub, (c, vehicle_sensed.SENSED)) for c in controllers if c.sensor is not None)
        for c in controllers:
            if c.ego is not None:
                for k, s in c.input_subs.items():
                    route[s] = (c, k)
            c.changed = False
        self.route, self.waiter = route, Waiter(self.nodes[0].context, list(route))

    def start(self) -> None:
        """Match the inputs, bind them to the world, then offer the command topic."""
        pending = list(self.controllers)
        while pending and not self.stop.stopped:
            for c in [c for c in pending if c.inputs_matched() and c.bind()]:
                c.create_command_publisher()
                pending.remove(c)
            if pending:
                self.waiter.wait(5_000_000)

    def once(self) -> None:
        stop, controllers = self.stop, self.controllers
        ready = self.waiter.wait(UNMATCHED_POLL_NS if self.unmatched else POLL_NS)
        if self.unmatched:  # answer the steps they hold once their command topic is matched
            for c in self.unmatched:
                c.try_answer(stop)
            self.unmatched = [c for c in self.unmatched if not c.world_matched()]
            self.running = sum(not x.done for x in controllers)
        now = time.monotonic()
        if now >= self.next_tick:  # one clock read per wake-up, not one tick per hosted vehicle
            self.next_tick = now + intake.TICK_S
            for c in controllers:
                c.tick()
        route = self.route
        for sub in ready:  # each answer as soon as it can go: the world takes it while the rest compute
            c, k = route[sub]
            c.take(sub, k)
            c.try_answer(stop)
            if c.changed:  # its first ego state, or a degraded follower's new input: a new wait set
                self.build()
                break
            if c.done:
                self.running = sum(not x.done for x in controllers)


def run_controllers(nodes: list[Any], controllers: list[VehicleController], stop: StopFlag) -> int:
    """The process's loop (:class:`StepLoop`) until every hosted vehicle sent its last command."""
    loop = StepLoop(nodes, controllers, stop)
    loop.start()
    while loop.running and not stop.stopped:
        loop.once()
    if stop.stopped:
        return EXIT_OK if stop.signal is not None else EXIT_FAILED
    deadline = time.monotonic() + LINGER_S  # let the world take the last commands before we vanish
    while (
        time.monotonic() < deadline
        and not stop.stopped
        and any(c.cmd_pub.get_subscription_count() for c in controllers)
    ):
        loop.waiter.wait(20_000_000)
    return EXIT_OK


def main_exit() -> None:
    sys.exit(main())


if __name__ == "__main__":
    main_exit()
