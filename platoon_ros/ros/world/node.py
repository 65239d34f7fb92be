"""``world_node`` (this package): the true state, the physics, the disturbances and the channel of a run.

Each step j (README "The lockstep mechanism"):

1. apply the ``set_velocity`` disturbances of step j (scenario and ``/world/disturb``); record
   the faults that start at j (``model.faults.FaultPlan``), kill the processes of
   ``kill_vehicle`` faults (by pid, from the launcher's ``pids_file``);
2. publish ``/clock`` (j dt), every ``/vehicle_<i>/ego_state`` (undelayed, step j) and, for
   every sender k, what the channel delivers at slot j (``model.channel.ChannelPlan``), with
   ``step = j`` and the stamp of the moment it describes: exactly one message, or under
   channel faults every copy of ``FaultPlan.published`` (all but the last marked
   ``frame_id = "more"``);
3. collect ``/vehicle_<i>/cmd`` of step j from every live vehicle (by the ``step`` field, and
   only from the publisher bound to vehicle i's node; every input is checked and rate-limited,
   docs/design/world-intake.md). In lockstep it waits for all of them;
   a vehicle that misses ``step_timeout`` or whose process exits is dead from then on and
   ``safety.timeout_policy`` answers for it. In realtime it takes what arrived by the
   wall-clock deadline and holds the last command of any vehicle that missed it;
4. hand the commands to the step kernel (``model.kernel.StepKernel.finish``: timeout policy,
   vehicle dynamics, acceleration disturbances, integration), the very kernel ``engine.simulate``
   drives, and publish ``/world/states`` of step j.

It records the run itself (``bag_dir``): the very bytes it publishes and the command
bytes it takes, so the bag is what was on the wire. Records are queued and written once per
step, right after the step's messages are published, while the vehicles compute.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from platoon_ros import bag as bagio
from platoon_ros import cdr, codec
from platoon_ros.model import schedule
from platoon_ros.model.channel import stamp_step
from platoon_ros.model.kernel import StepKernel
from platoon_ros.model.spec import Scenario
from platoon_ros.model.vehicle import inputs_of
from platoon_ros.ros import qos, wire
from platoon_ros.ros.interface import (
    CLOCK_TOPIC,
    DISTURBANCE,
    EVENTS_TOPIC,
    FAULT,
    MORE_FRAME,
    SCENARIO_TOPIC,
    STATES_TOPIC,
    VEHICLE_EVENTS_TOPIC,
    cmd_topic,
    ego_topic,
    position_topic,
)
from platoon_ros.ros.runtime import StopFlag, Waiter
from platoon_ros.ros.world import sumo_world
from platoon_ros.ros.world.collect import Collection
from platoon_ros.ros.world.disturb import RuntimeDisturbances
from platoon_ros.ros.world.graph import GraphWaits
from platoon_ros.ros.world.intake import DISTURB_TOPIC, WorldIntake, intake_qos  # noqa: F401
from platoon_ros.ros.world.latency import CommandLatency
from platoon_ros.ros.world.liveness import Liveness
from platoon_ros.ros.world.outcome import (
    Interrupted,
)
from platoon_ros.ros.world.recording import StepRecorder
from platoon_ros.ros.world.reporting import Reporting


class WorldNode(WorldIntake, RuntimeDisturbances, Liveness, GraphWaits, Collection, Reporting):
    """The world of one run: the step kernel's driver on the ROS graph."""

    def __init__(
        self, node, scenario: Scenario, time_mode: str, step_timeout: float, stop: StopFlag, clock: bool = True
    ):
        from platoon_msgs.msg import AccelerationCommand, PlatoonState, VehicleState, WorldEvent
        from rosgraph_msgs.msg import Clock
        from std_msgs.msg import String

        self.node = node
        self.s = scenario
        self.stop = stop
        self.time_mode = time_mode
        self.step_timeout = step_timeout
        # The step kernel owns the order of a step and the state; this node is its driver on the
        # network: it publishes what the kernel's channel delivers and collects the commands.
        self.sumo = sumo_world.start(node, scenario)  # world.engine sumo: SUMO advances the state
        kernel = self.kernel = StepKernel(scenario, runs=1, world_engine=self.sumo.world if self.sumo else None)
        p = self.p = kernel.p
        n = self.n = p.count
        self.steps = p.steps
        self.dt_ns = int(round(p.dt * 1e9))
        self.plan = kernel.plan
        self.fp = kernel.faults
        self.faulty_channel = self.fp.changes_channel
        self.fault_events: dict[int, list] = {}
        for f_step, category, kind, vid, value, detail in self.fp.timeline():
            if category == FAULT:  # reactions are the vehicles' and the world's own, reported as they happen
                self.fault_events.setdefault(f_step, []).append((kind, vid, value, detail))
        self.switch_events: dict[int, list] = {}  # controller_switched (model.schedule), at their step
        for s_step, category, kind, vid, value, detail in schedule.events(p):
            self.switch_events.setdefault(s_step, []).append((category, kind, vid, value, detail))
        self.kills: dict[int, list[int]] = {}
        for k_step, vid in self.fp.kills:
            self.kills.setdefault(k_step, []).append(vid)
        self.policy, self.brake = scenario.safety.timeout_policy, scenario.safety.brake_deceleration
        self.dist = kernel.disturbances  # /world/disturb adds to it
        # (steps + 1, N) views of the kernel's one run
        self.pos, self.vel = kernel.position[:, 0, :], kernel.velocity[:, 0, :]
        self.acc, self.cmd = kernel.acceleration[:, 0, :], kernel.command[:, 0, :]
        self.source = self.plan.source.tolist()  # python ints: cheap to index on the hot path
        self.road = scenario.road.type
        # which vehicles listen to sender k's broadcast
        self.listeners = {k: 0 for k in range(1, n + 1)}
        for i in range(1, n + 1):
            for k in inputs_of(p, self.road, i):
                self.listeners[k] += 1

        noop = lambda _m: None  # noqa: E731 - taken by the wait loop
        # relative names, resolved in the node's namespace; /clock is global (or not published)
        self.clock = clock
        self.pub_clock = node.create_publisher(Clock, CLOCK_TOPIC, qos.STEP) if clock else None
        self.pub_states = node.create_publisher(PlatoonState, STATES_TOPIC, qos.STEP)
        self.pub_scenario = node.create_publisher(String, SCENARIO_TOPIC, qos.LATCHED)
        self.pub_events = node.create_publisher(WorldEvent, EVENTS_TOPIC, qos.STEP)
        # the resolved names: what the graph queries and the bag use
        self.states_topic, self.scenario_topic, self.events_topic = (
            p.topic_name for p in (self.pub_states, self.pub_scenario, self.pub_events)
        )
        self.pub_ego = [node.create_publisher(VehicleState, ego_topic(i), qos.EGO) for i in range(1, n + 1)]
        self.pub_pos = [node.create_publisher(VehicleState, position_topic(k), qos.BROADCAST) for k in range(1, n + 1)]
        intake_profile = intake_qos()
        self.sub_cmd = [
            node.create_subscription(AccelerationCommand, cmd_topic(i), noop, intake_profile, raw=True)
            for i in range(1, n + 1)
        ]
        # operator requests, off the step's critical path: KEEP_LAST bounds what a flood can queue
        self.sub_disturb = node.create_subscription(String, DISTURB_TOPIC, noop, qos.STEP, raw=True)
        self.sub_vevents = node.create_subscription(WorldEvent, VEHICLE_EVENTS_TOPIC, noop, intake_profile, raw=True)
        self.disturb_topic, self.vevents_topic = self.sub_disturb.topic_name, self.sub_vevents.topic_name
        self.cmd_route = {s: i for i, s in enumerate(self.sub_cmd)}
        self.waiter = Waiter(node.context, [*self.sub_cmd, self.sub_disturb, self.sub_vevents])
        # rclpy's publish() minus its type checks, on the hot path
        self.raw_clock = (
            self.pub_clock.handle.publish_raw if self.pub_clock is not None else len
        )  # len: a no-op on bytes
        self.raw_states = self.pub_states.handle.publish_raw
        self.raw_ego = [p.handle.publish_raw for p in self.pub_ego]
        self.raw_pos = [p.handle.publish_raw for p in self.pub_pos]
        self.bag: StepRecorder | None = None
        self.bag_dir = ""
        self.pos_topics = [p.topic_name for p in self.pub_pos]
        self.cmd_topics = [s.topic_name for s in self.sub_cmd]
        self.ego_topics = [p.topic_name for p in self.pub_ego]
        self.queued_disturbances: list[tuple[bytes, bytes]] = []  # (CDR, sender gid)
        self.last_cmd = np.zeros(n)
        self.held_commands = 0
        self.late_commands = 0
        self.latency = CommandLatency((self.steps + 1) * n)
        self.ego_sent = [0.0] * n  # monotonic time of each vehicle's ego state of the current step
        self.step_sent = np.zeros(self.steps + 1)  # ... of a step's first ego state (for late commands)
        self.states_published = 0
        self.events: list[tuple[int, str, int, int]] = []  # (step, kind, vehicle, category)
        self.step_done = -1
        self.below = np.zeros(n, dtype=bool)
        # Liveness: a dead vehicle is not waited for; the timeout policy answers for it.
        self.dead = [False] * n
        self.rejoining: dict[int, int] = {}  # vehicle index -> new pid, after a restart
        self.rejoin_step = -1
        self.supervised = False
        self.restart_due: set[int] = set()  # dead processes the supervising launcher will restart
        self.graph_timeout = 60.0
        self.observers = 0  # readers of /world/states and /world/scenario that step 0 waits for
        self.pids: dict[int, int] = {}  # vehicle id -> pid (from pids_file)
        self.pidfds: dict[int, int] = {}  # vehicle index -> pidfd of its process
        self.pids_file = ""
        self.stop_reason_file = ""
        self.remote: dict[int, tuple[str, int]] = {}
        self.host_client = None
        self.pids_mtime = 0.0
        # Command identity: the publisher gid of the node that runs each vehicle.
        self.cmd_gid: list[bytes | None] = [None] * n
        self.rogue_reported: set[bytes] = set()
        self.ignored_commands = 0
        self.vehicle_events = 0
        self.finished: set[int] = set()  # vehicles that said they sent their last command
        self.init_intake()
        self._state_type = VehicleState

    def open_bag(self, directory: str, compression: str | None) -> None:
        """Open the bag and record the scenario first."""
        from dataclasses import asdict

        from platoon_ros.scenario import dump

        step, latched = asdict(qos.BAG_STEP), asdict(qos.BAG_LATCHED)
        topics = [
            (self.scenario_topic, bagio.STRING, latched),
            (self.states_topic, bagio.PLATOON_STATE, step),
            (self.events_topic, bagio.WORLD_EVENT, step),
        ]
        if self.clock:
            topics.append((CLOCK_TOPIC, bagio.CLOCK, step))
        topics += [(t, bagio.VEHICLE_STATE, asdict(qos.BAG_BROADCAST)) for t in self.pos_topics]
        topics += [(t, bagio.ACCELERATION_COMMAND, step) for t in self.cmd_topics]
        topics += sumo_world.bag_topics(self.sumo, step)
        self.bag = StepRecorder(directory, compression, topics)
        self.bag_dir = str(Path(directory))
        self.bag.add(self.scenario_topic, 0, cdr.string(dump(self.s)))
        self.bag.flush()
        self.bag.sync()  # a bag that is readable at all holds the scenario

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
        dist, kernel = self.dist, self.kernel
        pos, vel, acc, cmd = self.pos, self.vel, self.acc, self.cmd
        kernel.begin(j)
        x, v = pos[j].tolist(), vel[j].tolist()
        applied = acc[j - 1].tolist() if j else [0.0] * self.n
        commanded = cmd[j - 1].tolist() if j else [0.0] * self.n
        clock = cdr.clock(t_ns)
        self.raw_clock(clock)
        encode = wire.vehicle_state
        dt = self.p.dt
        if self.restart_due:
            self.await_restart()
        if self.pids_file and any(self.dead):
            self.read_pids()  # a restarted vehicle process has a new pid
        for kind, vid, value, detail in self.fault_events.get(j, ()):
            self.event(j, FAULT, kind, vid, value, detail)
        for category, kind, vid, value, detail in self.switch_events.get(j, ()):
            self.event(j, category, kind, vid, value, detail)
        for vid in self.kills.get(j, ()):
            self.kill(j, vid)
        if self.rejoining:
            self.await_rejoin(j)
        broadcasts = []
        if self.faulty_channel:
            broadcasts = self._publish_faulty(j)
        for k, publish in enumerate(() if self.faulty_channel else self.raw_pos):
            s = self.source[k][j]
            if s >= 0:
                if s == j:
                    xs, vs, a_s, u_s = x[k], v[k], applied[k], commanded[k]
                else:
                    xs, vs = float(pos[s, k]), float(vel[s, k])
                    a_s, u_s = (float(acc[s - 1, k]), float(cmd[s - 1, k])) if s else (0.0, 0.0)
            else:  # before the first real message: the step-0 state extrapolated back
                xs = float(pos[0, k] + vel[0, k] * (s * dt))
                vs, a_s, u_s = float(vel[0, k]), 0.0, 0.0
            data = encode(stamp_step(s) * self.dt_ns, k + 1, xs, vs, a_s, u_s, j)
            publish(data)
            broadcasts.append((self.pos_topics[k], data))
        # the ego states last: a vehicle woken by its ego state mostly holds its inputs already
        sent, mono = self.ego_sent, time.monotonic
        self.step_sent[j] = mono()
        for i, publish in enumerate(self.raw_ego):
            data = encode(t_ns, i + 1, x[i], v[i], applied[i], commanded[i], j)
            sent[i] = mono()
            publish(data)
        # reports only: after the ego states, while the vehicles compute (a step's events: its faults,
        # switches and kills first, then these)
        for vid, kind, value in dist.events_at(j):
            self.event(j, DISTURBANCE, kind, vid, value, f"{kind} {value:g} on vehicle {vid}")
        self._collisions(j)
        bag = self.bag
        if bag is not None:  # while the vehicles compute: the last step's commands and states, this one's broadcasts
            add = bag.add
            if self.clock:
                add(CLOCK_TOPIC, t_ns, clock)
            for topic, data in broadcasts:
                add(topic, t_ns, data)
            bag.flush()
        if realtime:
            self._collect_realtime(j)
        else:
            self._collect_lockstep(j)
        self.last_cmd[:] = self.cmd[j]
        kernel.finish(j, np.array(self.dead) if any(self.dead) else None)  # policy, dynamics, overrides, advance
        states = cdr.platoon_state(t_ns, j, pos[j], vel[j], acc[j])
        self.raw_states(states)
        self.states_published += 1
        if bag is not None:
            bag.add(self.states_topic, t_ns, states)
        if self.sumo is not None:
            sumo_world.publish(self, self.sumo, j)

    def _publish_faulty(self, j: int) -> list[tuple[str, bytes]]:
        """Every copy the fault plan publishes at slot j (``FaultPlan.published``: outages, drops,
        duplicates, reordering, corruptions, clock skew). All copies of a slot but the last carry
        ``header.frame_id = MORE_FRAME``, so a receiver knows when slot j of a link is complete."""
        out = []
        encode = wire.vehicle_state
        for k, publish in enumerate(self.raw_pos):
            copies = self.fp.published(k + 1, j, self.pos, self.vel, self.acc, self.cmd)
            last = len(copies) - 1
            for c, (stamp, x, v, a, u) in enumerate(copies):
                stamp_ns = int(round(stamp * 1e9))
                if c < last:
                    data = codec.encode_vehicle_state(stamp_ns, k + 1, x, v, a, u, j, frame_id=MORE_FRAME)
                else:
                    data = encode(stamp_ns, k + 1, x, v, a, u, j)
                publish(data)
                out.append((self.pos_topics[k], data))
        return out
