"""``world_node``: the true state, the physics, the disturbances and the channel of a run.

Each step j (README "The lockstep mechanism"):

1. apply the ``set_velocity`` disturbances of step j (scenario and ``/world/disturb``);
2. publish ``/clock`` (j dt), every ``/vehicle_<i>/ego_state`` (undelayed, step j) and, for
   every sender k, exactly one ``/vehicle_<k>/position``: what the channel
   (``model.channel.ChannelPlan``) delivers at slot j, with ``step = j`` and the stamp of
   the moment it describes;
3. collect ``/vehicle_<i>/cmd`` of step j from every vehicle (by the ``step`` field). In
   lockstep it waits for all of them, at most ``step_timeout`` s; in realtime it takes what
   arrived by the wall-clock deadline and holds the last command of any vehicle that missed it;
4. apply acceleration disturbances, publish ``/world/states`` of step j and integrate with
   ``model.world.advance``, exactly as ``engine.simulate`` does.

It records the run itself (``bag_dir``): the very bytes it publishes and the command
bytes it takes, so the bag is what was on the wire. Records are queued and written once per
step, right after the step's messages are published, while the vehicles compute.
"""

from __future__ import annotations

if __name__ == "__main__":  # started as a program: hold on to a stop request during start-up
    from platoon_ros.ros.entry import guard

    guard()

import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import yaml

from platoon_ros import bag as bagio
from platoon_ros import cdr
from platoon_ros.model import world as world_model
from platoon_ros.model.channel import stamp_step
from platoon_ros.model.control import inputs_of
from platoon_ros.model.disturbances import DisturbancePlan
from platoon_ros.model.platoon import Platoon, channel_plan, disturbance_plan, headways, initial_state
from platoon_ros.ros import qos, wire
from platoon_ros.ros.runtime import POLL_NS, ServiceThread, StopFlag, Waiter, init_rclpy, take_all
from platoon_ros.ros.vehicle_node import cmd_topic, ego_topic, position_topic

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130
DISTURB_TOPIC = "/world/disturb"
COLLISION, DISTURBANCE, FAULT, REACTION, INFO = 0, 1, 2, 3, 4

PARAMETERS = {
    # name: (default, description, read_only)
    "scenario_file": ("", "scenario YAML to run (the launcher passes the resolved one)", True),
    "bag_dir": ("", "record the run to this rosbag2 directory (must not exist or be empty); empty: no bag", True),
    "compression": ("none", "MCAP chunk compression: none, zstd or lz4", True),
    "time_mode": ("", "lockstep or realtime; empty: the scenario's simulation.time_mode", True),
    "step_timeout": (5.0, "lockstep: seconds to wait for every command of one step before failing", False),
    "graph_timeout": (60.0, "seconds to wait for every vehicle's subscriptions to match before step 0", True),
    "start_hold": (0.0, "seconds to hold between a complete graph and step 0 (for introspection)", True),
    "progress": (True, "print progress (simulated time, steps/s, real-time factor) on stderr", False),
    "summary_file": ("", "write the run summary as JSON here at the end", True),
}


class StepRecorder:
    """The run's bag: ``add`` queues a record, ``flush`` writes the queue (once per step)."""

    def __init__(self, directory: str, compression: str | None, topics: list[tuple[str, str, dict]]):
        self.writer = bagio.BagWriter(directory, compression)
        for name, msgtype, qos_fields in topics:
            self.writer.add_topic(name, msgtype, bagio.Qos(**qos_fields))
        self._queue: list[tuple[str, int, bytes]] = []

    def add(self, topic: str, log_time_ns: int, data: bytes) -> None:
        self._queue.append((topic, log_time_ns, data))

    def flush(self) -> None:
        write = self.writer.write
        for topic, log_time_ns, data in self._queue:
            write(topic, log_time_ns, data)
        self._queue = []

    def close(self, custom_data: dict[str, str]) -> None:
        self.flush()
        self.writer.close(custom_data)


class RunFailed(Exception):
    """The run cannot go on; ``str(err)`` is the one-line reason."""


class Interrupted(Exception):
    pass


class WorldNode:
    def __init__(self, node, scenario: dict, time_mode: str, step_timeout: float, stop: StopFlag):
        from platoon_msgs.msg import AccelerationCommand, PlatoonState, VehicleState, WorldEvent
        from rosgraph_msgs.msg import Clock
        from std_msgs.msg import String

        self.node = node
        self.s = scenario
        self.stop = stop
        self.time_mode = time_mode
        self.step_timeout = step_timeout
        p = self.p = Platoon.from_scenario(scenario)
        n = self.n = p.count
        self.steps = p.steps
        self.dt_ns = int(round(p.dt * 1e9))
        self.plan = channel_plan(scenario)
        self.dist = disturbance_plan(scenario)
        self.profile = world_model.leader_profile(p)
        self.pos = np.empty((p.steps + 1, n))
        self.vel = np.empty((p.steps + 1, n))
        self.acc = np.zeros((p.steps + 1, n))
        self.pos[0], self.vel[0] = initial_state(scenario)
        self.source = self.plan.source.tolist()  # python ints: cheap to index on the hot path
        self.road = scenario["road"]["type"]
        # which vehicles listen to sender k's broadcast
        self.listeners = {k: 0 for k in range(1, n + 1)}
        for i in range(1, n + 1):
            for k in inputs_of(p.model, self.road, i, n):
                self.listeners[k] += 1

        noop = lambda _m: None  # noqa: E731 - taken by the wait loop
        self.pub_clock = node.create_publisher(Clock, "/clock", qos.STEP)
        self.pub_states = node.create_publisher(PlatoonState, bagio.STATES_TOPIC, qos.STEP)
        self.pub_scenario = node.create_publisher(String, bagio.SCENARIO_TOPIC, qos.LATCHED)
        self.pub_events = node.create_publisher(WorldEvent, bagio.EVENTS_TOPIC, qos.STEP)
        self.pub_ego = [node.create_publisher(VehicleState, ego_topic(i), qos.STEP) for i in range(1, n + 1)]
        self.pub_pos = [node.create_publisher(VehicleState, position_topic(k), qos.STEP) for k in range(1, n + 1)]
        self.sub_cmd = [node.create_subscription(AccelerationCommand, cmd_topic(i), noop, qos.STEP, raw=True)
                        for i in range(1, n + 1)]
        self.sub_disturb = node.create_subscription(String, DISTURB_TOPIC, noop, qos.STEP)
        self.cmd_route = {s: i for i, s in enumerate(self.sub_cmd)}
        self.waiter = Waiter(node.context, [*self.sub_cmd, self.sub_disturb])
        # rclpy's publish() minus its type checks, on the hot path
        self.raw_clock = self.pub_clock.handle.publish_raw
        self.raw_states = self.pub_states.handle.publish_raw
        self.raw_ego = [p.handle.publish_raw for p in self.pub_ego]
        self.raw_pos = [p.handle.publish_raw for p in self.pub_pos]
        self.bag: StepRecorder | None = None
        self.bag_dir = ""
        self.pos_topics = [position_topic(k) for k in range(1, n + 1)]
        self.cmd_topics = [cmd_topic(i) for i in range(1, n + 1)]
        self.queued_disturbances: list[str] = []
        self.last_cmd = np.zeros(n)
        self.held_commands = 0
        self.late_commands = 0
        self.states_published = 0
        self.events: list[tuple[int, str, int]] = []  # (step, kind, vehicle)
        self.step_done = -1
        self.below = np.zeros(n, dtype=bool)

    # ----- set-up -------------------------------------------------------------------------------------
    def open_bag(self, directory: str, compression: str | None) -> None:
        """Open the bag and record the scenario first."""
        from dataclasses import asdict

        from platoon_ros.scenario import dump

        step, latched = asdict(qos.BAG_STEP), asdict(qos.BAG_LATCHED)
        topics = [(bagio.SCENARIO_TOPIC, bagio.STRING, latched), (bagio.STATES_TOPIC, bagio.PLATOON_STATE, step),
                  (bagio.EVENTS_TOPIC, bagio.WORLD_EVENT, step), (bagio.CLOCK_TOPIC, bagio.CLOCK, step)]
        topics += [(t, bagio.VEHICLE_STATE, step) for t in self.pos_topics]
        topics += [(t, bagio.ACCELERATION_COMMAND, step) for t in self.cmd_topics]
        self.bag = StepRecorder(directory, compression, topics)
        self.bag_dir = str(Path(directory))
        self.bag.add(bagio.SCENARIO_TOPIC, 0, cdr.string(dump(self.s)))
        self.bag.flush()

    def publish_scenario(self) -> None:
        from platoon_ros.scenario import dump

        self.pub_scenario.publish(cdr.string(dump(self.s)))

    def graph_complete(self) -> bool:
        """Every vehicle's subscriptions and command publisher are matched with ours."""
        if any(p.get_subscription_count() < 1 for p in self.pub_ego):
            return False
        if any(p.get_subscription_count() < self.listeners[k] for k, p in enumerate(self.pub_pos, 1)):
            return False
        return all(s.get_publisher_count() >= 1 for s in self.sub_cmd)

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
        return f"no ego_state subscriber for vehicle(s) {ego or '-'}, no cmd publisher for vehicle(s) {cmd or '-'}"

    def hold(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            if self.stop.stopped:
                raise Interrupted()
            self._idle(min(POLL_NS, int((deadline - time.monotonic()) * 1e9) + 1))

    def _idle(self, timeout_ns: int) -> None:
        for sub in self.waiter.wait(timeout_ns):
            self._take(sub, -1, None)

    # ----- the run ------------------------------------------------------------------------------------
    def run(self, progress: bool) -> None:
        self.t_start = time.monotonic()
        self.cpu_start = time.process_time()
        last_report = self.t_start
        realtime = self.time_mode == "realtime"
        for j in range(self.steps + 1):
            self.step(j, realtime)
            self.step_done = j
            if progress:
                now = time.monotonic()
                if now - last_report >= 1.0:
                    last_report = now
                    self.report_progress(now)
        self.t_end = time.monotonic()
        self.cpu_s = time.process_time() - self.cpu_start

    def step(self, j: int, realtime: bool) -> None:
        if self.stop.stopped:
            raise Interrupted()
        t_ns = j * self.dt_ns
        if self.queued_disturbances:
            self._apply_runtime_disturbances(j)
        dist = self.dist
        pos, vel, acc = self.pos, self.vel, self.acc
        world_model.override_velocity(dist, j, vel[j])
        for vid, kind, value in dist.events_at(j):
            self.event(j, DISTURBANCE, kind, vid, value, f"{kind} {value:g} on vehicle {vid}")
        self._collisions(j)
        x, v = pos[j].tolist(), vel[j].tolist()
        applied = acc[j - 1].tolist() if j else [0.0] * self.n
        clock = cdr.clock(t_ns)
        self.raw_clock(clock)
        encode = wire.vehicle_state
        dt = self.p.dt
        broadcasts = []
        for k, publish in enumerate(self.raw_pos):
            s = self.source[k][j]
            if s >= 0:
                if s == j:
                    xs, vs, a_s = x[k], v[k], applied[k]
                else:
                    xs, vs = float(pos[s, k]), float(vel[s, k])
                    a_s = float(acc[s - 1, k]) if s else 0.0
            else:  # before the first real message: the step-0 state extrapolated back
                xs = float(pos[0, k] + vel[0, k] * (s * dt))
                vs, a_s = float(vel[0, k]), 0.0
            data = encode(stamp_step(s) * self.dt_ns, k + 1, xs, vs, a_s, j)
            publish(data)
            broadcasts.append(data)
        # the ego states last: a vehicle woken by its ego state mostly holds its inputs already
        for i, publish in enumerate(self.raw_ego):
            publish(encode(t_ns, i + 1, x[i], v[i], applied[i], j))
        bag = self.bag
        if bag is not None:  # while the vehicles compute: the last step's commands and states, this one's broadcasts
            add = bag.add
            add(bagio.CLOCK_TOPIC, t_ns, clock)
            for topic, data in zip(self.pos_topics, broadcasts):
                add(topic, t_ns, data)
            bag.flush()
        if realtime:
            self._collect_realtime(j)
        else:
            self._collect_lockstep(j)
        world_model.apply_overrides(dist, j, acc[j])
        states = cdr.platoon_state(t_ns, j, pos[j], vel[j], acc[j])
        self.raw_states(states)
        self.states_published += 1
        if bag is not None:
            bag.add(bagio.STATES_TOPIC, t_ns, states)
        if j < self.steps:
            pos[j + 1], vel[j + 1] = world_model.advance(self.p, dist, j, pos[j], vel[j], acc[j], self.profile)

    def _collect_lockstep(self, j: int) -> None:
        have = [False] * self.n
        self._got = 0
        deadline = time.monotonic() + self.step_timeout
        waiter, take = self.waiter, self._take
        while self._got < self.n:
            for sub in waiter.wait(POLL_NS):
                take(sub, j, have)
            if self._got >= self.n:
                break
            if self.stop.stopped:
                raise Interrupted()
            if time.monotonic() > deadline:
                missing = [i + 1 for i in range(self.n) if not have[i]]
                if not self.on_step_timeout(j, missing):
                    raise RunFailed(f"step {j}: no command from vehicle(s) {missing} within "
                                    f"{self.step_timeout:g} s (step_timeout)")
                break
        self.last_cmd[:] = self.acc[j]

    def on_step_timeout(self, j: int, missing: list[int]) -> bool:
        """The hook for a missed lockstep deadline: fill ``self.acc[j]`` for ``missing`` and
        return True to go on, or return False to end the run (the policy for now)."""
        for vid in missing:
            self.event(j, FAULT, "step_timeout", vid, self.step_timeout,
                       f"vehicle {vid} sent no command for step {j} within {self.step_timeout:g} s")
        return False

    def _collect_realtime(self, j: int) -> None:
        """Wait until the wall-clock end of step j; a vehicle whose step-j command has not come
        by then keeps its last command (hold policy)."""
        have = [False] * self.n
        self._got = 0
        deadline = self.t_start + (j + 1) * self.p.dt
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                break
            for sub in self.waiter.wait(min(POLL_NS, int(left * 1e9) + 1)):
                self._take(sub, j, have)
            if self.stop.stopped:
                raise Interrupted()
        for i in range(self.n):
            if not have[i]:
                self.acc[j, i] = self.last_cmd[i]
                self.held_commands += 1
                self.event(j, REACTION, "command_held", i + 1, float(self.last_cmd[i]),
                           f"vehicle {i + 1}: no command for step {j} by its deadline, last one held")
        self.last_cmd[:] = self.acc[j]

    def _take(self, sub, j: int, have) -> None:
        if sub is self.sub_disturb:
            self.queued_disturbances.extend(m.data for m in take_all(sub))
            return
        i = self.cmd_route[sub]
        bag = self.bag
        for data in take_all(sub):
            _stamp, vid, step, a, _mode = wire.decode_command(data)
            if bag is not None:
                bag.add(self.cmd_topics[i], max(j, 0) * self.dt_ns, data)
            if have is not None and step == j and not have[i]:
                self.acc[j, i] = a
                have[i] = True
                self._got += 1
            elif j >= 0 and step < j:
                self.late_commands += 1

    # ----- events -------------------------------------------------------------------------------------
    def event(self, j: int, category: int, kind: str, vid: int, value: float, detail: str) -> None:
        t_ns = max(j, 0) * self.dt_ns
        data = cdr.world_event(t_ns, max(j, 0), category, kind, vid, value, detail)
        self.pub_events.publish(data)
        if self.bag is not None:
            self.bag.add(bagio.EVENTS_TOPIC, t_ns, data)
        self.events.append((j, kind, vid))

    def _collisions(self, j: int) -> None:
        h = headways(self.pos[j], self.p.ring_length)
        below = h < self.p.vehicle_length
        for k in np.flatnonzero(below & ~self.below):
            self.event(j, COLLISION, "collision", int(k) + 1, float(h[k]),
                       f"vehicle {k + 1} headway {h[k]:.3f} m < vehicle length")
        self.below = below

    def _apply_runtime_disturbances(self, j: int) -> None:
        """``/world/disturb`` messages: one YAML disturbance each, validated like the scenario's."""
        from platoon_ros.scenario import ScenarioError, _validate_disturbance

        texts, self.queued_disturbances = self.queued_disturbances, []
        for text in texts:
            try:
                ev = yaml.safe_load(text)
                _validate_disturbance(self.s, 0, ev)
                start = int(round(ev["time"] / self.p.dt))
                if start < j:
                    raise ScenarioError(f"time = {ev['time']!r}: already past (the world is at t = {j * self.p.dt:g} s)")
            except (yaml.YAMLError, ScenarioError) as err:
                reason = str(err).replace("disturbances[0]", "disturbance")
                self.event(j, INFO, "disturbance_rejected", 0, math.nan, f"{DISTURB_TOPIC}: {reason}")
                continue
            add = DisturbancePlan([ev], self.n, self.steps, self.p.dt)
            d = self.dist
            d.velocity = np.where(np.isfinite(add.velocity), add.velocity, d.velocity)
            d.acceleration = np.where(np.isfinite(add.acceleration), add.acceleration, d.acceleration)
            d.any_velocity = d.any_velocity or add.any_velocity
            d.any_acceleration = d.any_acceleration or add.any_acceleration
            self.event(j, INFO, "disturbance_accepted", ev["vehicle"], math.nan,
                       f"{DISTURB_TOPIC}: {yaml.safe_dump(ev, default_flow_style=True).strip()}")

    # ----- reporting ----------------------------------------------------------------------------------
    def report_progress(self, now: float) -> None:
        done = self.step_done + 1
        wall = max(now - self.t_start, 1e-9)
        sim = self.step_done * self.p.dt
        rate = done / wall
        print(f"[world] t = {sim:7.1f} / {self.steps * self.p.dt:g} s  step {self.step_done}/{self.steps}  "
              f"{rate:7.0f} steps/s  real-time factor {sim / wall:6.1f}x", file=sys.stderr, flush=True)

    def close(self, status: str, reason: str) -> dict:
        wall = getattr(self, "t_end", time.monotonic()) - getattr(self, "t_start", time.monotonic())
        done = self.step_done + 1
        collisions = sum(1 for e in self.events if e[1] == "collision")
        summary = {
            "status": status, "reason": reason, "time_mode": self.time_mode,
            "steps": self.steps, "steps_done": done, "states_published": self.states_published,
            "wall_time_s": wall, "steps_per_s": done / wall if wall > 0 else 0.0,
            "collisions": collisions, "events": len(self.events),
            "held_commands": self.held_commands, "late_commands": self.late_commands,
            "world_cpu_s": getattr(self, "cpu_s", None),
            "bag": self.bag_dir,
        }
        self._close_bag(status, done)
        return summary

    def _close_bag(self, status: str, done: int) -> None:
        if self.bag is not None:
            self.bag.close({"backend": "ros", "time_mode": self.time_mode, "status": status,
                            "states_published": str(self.states_published),
                            "steps_done": str(done), "held_commands": str(self.held_commands)})


def declare_parameters(node) -> dict:
    from rcl_interfaces.msg import ParameterDescriptor

    out = {}
    for name, (default, description, read_only) in PARAMETERS.items():
        node.declare_parameter(name, default, ParameterDescriptor(description=description, read_only=read_only))
        out[name] = node.get_parameter(name).value
    return out


def main(argv: list[str] | None = None) -> int:
    import rclpy
    from rclpy.exceptions import ParameterException
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from platoon_ros.scenario import TIME_MODES, ScenarioError, load_scenario

    argv = sys.argv if argv is None else argv
    stop = StopFlag().install()
    if not init_rclpy(argv, "world_node"):
        return EXIT_USAGE
    node = None
    world = None
    services = None
    summary_file = ""
    status, reason, code = "ok", "", EXIT_OK
    try:
        node = Node("world", parameter_overrides=[Parameter("use_sim_time", value=True)])
        prm = declare_parameters(node)
        summary_file = prm["summary_file"]
        if not prm["scenario_file"]:
            raise ScenarioError("parameter scenario_file: required (-p scenario_file:=FILE.yaml)")
        scenario = load_scenario(prm["scenario_file"])
        time_mode = prm["time_mode"] or scenario["simulation"]["time_mode"]
        if time_mode not in TIME_MODES:
            raise ScenarioError(f"parameter time_mode = {time_mode!r}: must be one of {', '.join(TIME_MODES)}")
        if not prm["step_timeout"] > 0:
            raise ScenarioError(f"parameter step_timeout = {prm['step_timeout']!r}: must be > 0")
        compression = None if prm["compression"] in ("", "none") else prm["compression"]
        world = WorldNode(node, scenario, time_mode, float(prm["step_timeout"]), stop)
        services = ServiceThread(node.context, [node]).start()
        world.publish_scenario()
        if prm["bag_dir"]:
            world.open_bag(prm["bag_dir"], compression)
        world.wait_graph(float(prm["graph_timeout"]))
        if prm["progress"]:
            print(f"[world] graph complete: {world.n} vehicles matched"
                  + (f"; holding {prm['start_hold']:g} s before step 0" if prm["start_hold"] > 0 else ""),
                  file=sys.stderr, flush=True)
        if prm["start_hold"] > 0:
            world.hold(float(prm["start_hold"]))
        world.run(bool(prm["progress"]))
    except (ScenarioError, bagio.BagError) as err:
        status, reason, code = "error", str(err), EXIT_USAGE
    except ParameterException as err:
        status, reason, code = "error", f"bad parameter: {str(err).splitlines()[0]}", EXIT_USAGE
    except RunFailed as err:
        status, reason, code = "failed", str(err), EXIT_FAILED
    except Interrupted:
        done = world.step_done if world is not None else -1
        status, reason, code = "interrupted", f"stopped by signal {stop.signal} after step {done}", EXIT_INTERRUPTED
    finally:
        summary = world.close(status, reason) if world is not None else {"status": status, "reason": reason}
        if summary_file:
            tmp = Path(summary_file + ".tmp")
            tmp.write_text(json.dumps(summary))
            tmp.replace(summary_file)
        elif reason:
            print(f"world_node: {status}: {reason}", file=sys.stderr)
        if services is not None:
            services.stop()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code


def main_exit() -> None:
    sys.exit(main())


if __name__ == "__main__":
    main_exit()
