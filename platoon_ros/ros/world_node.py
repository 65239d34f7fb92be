"""``world_node``: the true state, the physics, the disturbances and the channel of a run.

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
import os
import select
import signal
import sys
import time
from pathlib import Path

import numpy as np

from platoon_ros import bag as bagio
from platoon_ros import cdr, jsonout
from platoon_ros.model import world as world_model
from platoon_ros.model.channel import stamp_step
from platoon_ros.model.vehicle import inputs_of
from platoon_ros.model.faults import FaultPlan, timeout_acceleration
from platoon_ros.model.platoon import Platoon, channel_plan, disturbance_plan, headways, initial_state
from platoon_ros.ros import qos, wire
from platoon_ros.ros.runtime import POLL_NS, ServiceThread, StopFlag, Waiter, init_rclpy, set_scheduling
from platoon_ros.ros.vehicle_node import (MORE_FRAME, VEHICLE_EVENTS_TOPIC, cmd_topic, ego_topic, node_name,
                                          position_topic)
from platoon_ros.ros.world_intake import DISTURB_TOPIC, UNKNOWN_NODE, WorldIntake, intake_qos  # noqa: F401

# 3: the run finished, but faults were seen (injected, or a vehicle that died or went silent)
EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_FAULTS, EXIT_INTERRUPTED = 0, 1, 2, 3, 130
# How long the world waits for a killed vehicle's process to be gone.
KILL_WAIT_S = 5.0
# How long, at the end, for outside readers to acknowledge every state and event (flush_observers).
OBSERVER_ACK_S = 5.0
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
    "observers": (0, "step 0 also waits (up to graph_timeout) until /world/states and /world/scenario each "
                  "have this many readers that are not vehicles (a live view, a recorder, a live analysis)", True),
    "progress": (True, "print progress (simulated time, steps/s, real-time factor) on stderr", False),
    "summary_file": ("", "write the run summary as JSON here at the end", True),
    "supervised": (False, "the launcher restarts dead vehicle processes (--supervise): in lockstep, wait "
                   "(up to graph_timeout) for a dead process's restart before the next step", True),
    "pids_file": ("", "JSON {vehicle id: pid} (the launcher writes it): kill_vehicle faults kill these "
                  "processes and a dead one is noticed at once; re-read when a vehicle is dead", True),
    "stop_reason_file": ("", "the launcher writes here, before its SIGINT, why it stops the run (a vehicle "
                         "process failed): the run then ends 'failed' with that reason, not 'interrupted'", True),
}


class StepRecorder:
    """The run's bag: ``add`` queues a record, ``flush`` writes the queue (once per step).

    Chunks end every second of simulated time (``bagio.CHUNK_NS`` of log time) and are handed
    to the OS at once, so a world killed hard loses at most the last second. A failed write
    (a full disk) raises ``bagio.BagWriteFailed`` once; the bag then keeps its complete chunks.
    """

    def __init__(self, directory: str, compression: str | None, topics: list[tuple[str, str, dict]]):
        self.writer = bagio.BagWriter(directory, compression)
        for name, msgtype, qos_fields in topics:
            self.writer.add_topic(name, msgtype, bagio.Qos(**qos_fields))
        self._queue: list[tuple[str, int, bytes]] = []
        # test hook (no real trigger for an unexpected world exception exists): raise at this flush
        hook = os.environ.get("PLATOON_TEST_WORLD_RAISE_AT_FLUSH", "")
        self._raise_at = int(hook) if hook.isdigit() else -1
        self._flushes = 0

    def add(self, topic: str, log_time_ns: int, data: bytes) -> None:
        self._queue.append((topic, log_time_ns, data))

    def flush(self) -> None:
        self._flushes += 1
        if self._flushes == self._raise_at:
            raise ZeroDivisionError(f"PLATOON_TEST_WORLD_RAISE_AT_FLUSH={self._raise_at}: injected")
        self._write_queue()

    def _write_queue(self) -> None:
        write = self.writer.write
        queue, self._queue = self._queue, []
        for topic, log_time_ns, data in queue:
            write(topic, log_time_ns, data)

    def sync(self) -> None:
        """End the open chunk now (the scenario, before step 0)."""
        self.writer.flush()

    def states_durable(self) -> int:
        """States in complete chunks: what the bag keeps whatever happens next."""
        return self.writer.durable.get(bagio.STATES_TOPIC, 0)

    def close(self, custom_data: dict[str, str]) -> str | None:
        """Write what is queued and finalize; the one-line reason if the bag could not be written."""
        if self.writer.failed is None:
            try:
                self._write_queue()
            except bagio.BagWriteFailed:
                pass
        self.writer.close(custom_data)
        return self.writer.failed


class RunFailed(Exception):
    """The run cannot go on; ``str(err)`` is the one-line reason."""


class Interrupted(Exception):
    pass


class WorldNode(WorldIntake):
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
        self.fp = FaultPlan.from_scenario(scenario, self.plan)
        self.faulty_channel = self.fp.changes_channel
        self.fault_events: dict[int, list] = {}
        for f_step, category, kind, vid, value, detail in self.fp.timeline():
            if category == FAULT:  # reactions are the vehicles' and the world's own, reported as they happen
                self.fault_events.setdefault(f_step, []).append((kind, vid, value, detail))
        self.kills: dict[int, list[int]] = {}
        for k_step, vid in self.fp.kills:
            self.kills.setdefault(k_step, []).append(vid)
        safety = scenario["safety"]
        self.policy, self.brake = safety["timeout_policy"], safety["brake_deceleration"]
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
            for k in inputs_of(p, self.road, i):
                self.listeners[k] += 1

        noop = lambda _m: None  # noqa: E731 - taken by the wait loop
        self.pub_clock = node.create_publisher(Clock, "/clock", qos.STEP)
        self.pub_states = node.create_publisher(PlatoonState, bagio.STATES_TOPIC, qos.STEP)
        self.pub_scenario = node.create_publisher(String, bagio.SCENARIO_TOPIC, qos.LATCHED)
        self.pub_events = node.create_publisher(WorldEvent, bagio.EVENTS_TOPIC, qos.STEP)
        self.pub_ego = [node.create_publisher(VehicleState, ego_topic(i), qos.EGO) for i in range(1, n + 1)]
        self.pub_pos = [node.create_publisher(VehicleState, position_topic(k), qos.BROADCAST)
                        for k in range(1, n + 1)]
        intake_profile = intake_qos()
        self.sub_cmd = [node.create_subscription(AccelerationCommand, cmd_topic(i), noop, intake_profile, raw=True)
                        for i in range(1, n + 1)]
        # operator requests, off the step's critical path: KEEP_LAST bounds what a flood can queue
        self.sub_disturb = node.create_subscription(String, DISTURB_TOPIC, noop, qos.STEP, raw=True)
        self.sub_vevents = node.create_subscription(WorldEvent, VEHICLE_EVENTS_TOPIC, noop, intake_profile,
                                                    raw=True)
        self.cmd_route = {s: i for i, s in enumerate(self.sub_cmd)}
        self.waiter = Waiter(node.context, [*self.sub_cmd, self.sub_disturb, self.sub_vevents])
        # rclpy's publish() minus its type checks, on the hot path
        self.raw_clock = self.pub_clock.handle.publish_raw
        self.raw_states = self.pub_states.handle.publish_raw
        self.raw_ego = [p.handle.publish_raw for p in self.pub_ego]
        self.raw_pos = [p.handle.publish_raw for p in self.pub_pos]
        self.bag: StepRecorder | None = None
        self.bag_dir = ""
        self.pos_topics = [position_topic(k) for k in range(1, n + 1)]
        self.cmd_topics = [cmd_topic(i) for i in range(1, n + 1)]
        self.queued_disturbances: list[tuple[bytes, bytes]] = []  # (CDR, sender gid)
        self.last_cmd = np.zeros(n)
        self.held_commands = 0
        self.late_commands = 0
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
        self.pids_mtime = 0.0
        # Command identity: the publisher gid of the node that runs each vehicle.
        self.cmd_gid: list[bytes | None] = [None] * n
        self.rogue_reported: set[bytes] = set()
        self.ignored_commands = 0
        self.vehicle_events = 0
        self.finished: set[int] = set()  # vehicles that said they sent their last command
        self.init_intake()
        self._state_type = VehicleState

    # ----- set-up -------------------------------------------------------------------------------------
    def open_bag(self, directory: str, compression: str | None) -> None:
        """Open the bag and record the scenario first."""
        from dataclasses import asdict

        from platoon_ros.scenario import dump

        step, latched = asdict(qos.BAG_STEP), asdict(qos.BAG_LATCHED)
        topics = [(bagio.SCENARIO_TOPIC, bagio.STRING, latched), (bagio.STATES_TOPIC, bagio.PLATOON_STATE, step),
                  (bagio.EVENTS_TOPIC, bagio.WORLD_EVENT, step), (bagio.CLOCK_TOPIC, bagio.CLOCK, step)]
        topics += [(t, bagio.VEHICLE_STATE, asdict(qos.BAG_BROADCAST)) for t in self.pos_topics]
        topics += [(t, bagio.ACCELERATION_COMMAND, step) for t in self.cmd_topics]
        self.bag = StepRecorder(directory, compression, topics)
        self.bag_dir = str(Path(directory))
        self.bag.add(bagio.SCENARIO_TOPIC, 0, cdr.string(dump(self.s)))
        self.bag.flush()
        self.bag.sync()  # a bag that is readable at all holds the scenario

    # ----- liveness and identity -----------------------------------------------------------------------
    def read_pids(self) -> bool:
        """(Re)read ``pids_file``; True if it exists. A dead vehicle with a new pid is rejoining."""
        try:
            mtime = os.stat(self.pids_file).st_mtime
        except OSError:
            return False
        if mtime == self.pids_mtime:
            return True
        self.pids_mtime = mtime
        try:
            pids = {int(k): int(v) for k, v in json.loads(Path(self.pids_file).read_text()).items()}
        except (OSError, ValueError):
            return False
        for vid, pid in pids.items():
            i = vid - 1
            if not 0 <= i < self.n or self.pids.get(vid) == pid:
                continue
            self.pids[vid] = pid
            old = self.pidfds.pop(i, None)
            if old is not None:
                os.close(old)
            try:
                self.pidfds[i] = os.pidfd_open(pid)
            except OSError:
                continue
            if self.dead[i]:
                self.rejoining[i] = pid
        return True

    def exited(self) -> list[int]:
        """Indices of live vehicles whose process has exited (a pidfd turns readable)."""
        fds = {fd: i for i, fd in self.pidfds.items() if not self.dead[i]}
        if not fds:
            return []
        poller = select.poll()
        for fd in fds:
            poller.register(fd, select.POLLIN)
        return sorted(fds[fd] for fd, _ev in poller.poll(0))

    def vehicle_gids(self, i: int) -> list[bytes]:
        """Gids of the publishers on vehicle i+1's cmd topic that belong to the node named ``vehicle_<i+1>``."""
        return [bytes(e.endpoint_gid) for e in self.node.get_publishers_info_by_topic(self.cmd_topics[i])
                if e.node_name == node_name(i + 1)]

    def bind_commands(self, i: int, old: bytes | None = None) -> bool:
        """Bind vehicle i+1's commands to the gid of its node's cmd publisher (one other than
        ``old``, after a restart). True once bound; only then are its commands applied."""
        gids = [g for g in self.vehicle_gids(i) if g != old]
        if gids:
            self.cmd_gid[i] = gids[-1]
        return bool(gids)

    def mark_dead(self, j: int, i: int, kind: str, detail: str) -> None:
        vid = i + 1
        self.dead[i] = True
        self.event(j, FAULT, kind, vid, math.nan, detail)
        self.event(j, REACTION, "timeout_policy", vid, self.brake if self.policy == "brake" else math.nan,
                   f"vehicle {vid} does not answer: the world applies '{self.policy}' from step {j}")

    def apply_policy(self, j: int) -> None:
        for i in range(self.n):
            if self.dead[i]:
                prev = self.acc[j - 1, i] if j else None
                self.acc[j, i] = timeout_acceleration(self.policy, prev, self.vel[j, i], self.brake, self.p.dt)

    def kill(self, j: int, vid: int) -> None:
        """A ``kill_vehicle`` fault: SIGKILL the vehicle's process (pid from the launcher) and wait
        until it is gone, before step j is published; from step j the policy answers for it."""
        i = vid - 1
        pid = self.pids.get(vid)
        how = "no pid known (run without the launcher): its commands are ignored from now on"
        if pid is not None and i in self.pidfds:
            how = (f"process {pid} killed" if self._sigkill(i, pid)
                   else f"process {pid} sent SIGKILL but still there after {KILL_WAIT_S:g} s")
        self.dead[i] = True
        if self.supervised and pid is not None and self.time_mode == "lockstep":
            self.restart_due.add(i)
        self.event(j, REACTION, "timeout_policy", vid, self.brake if self.policy == "brake" else math.nan,
                   f"vehicle {vid} killed ({how}): the world applies '{self.policy}' from step {j}")

    def _sigkill(self, i: int, pid: int) -> bool:
        """SIGKILL vehicle i+1's process and wait (up to KILL_WAIT_S) until its pidfd says it is gone."""
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        gone = select.poll()
        gone.register(self.pidfds[i], select.POLLIN)
        return bool(gone.poll(KILL_WAIT_S * 1000))

    def await_rejoin(self, j: int) -> None:
        """A restarted vehicle process (new pid): wait (up to graph_timeout) until its node is in the
        graph again, then wait for it from step j on."""
        for i, pid in list(self.rejoining.items()):
            deadline = time.monotonic() + self.graph_timeout
            self.event(j, REACTION, "restarted", i + 1, float(pid),
                       f"vehicle {i + 1}'s process was restarted as pid {pid}: waiting for it to rejoin")
            old = self.cmd_gid[i]
            old_events = {g for g, k in self.event_vehicle.items() if k == i}
            # both of its new node's publishers: an event the world cannot name would be foreign
            while not (self.bind_commands(i, old) and self.bind_events(i, old_events)):
                if self.stop.stopped:
                    raise Interrupted()
                if time.monotonic() > deadline or self.pidfds.get(i) is None or self._gone(i):
                    break
                self._idle(20_000_000)
            else:
                self.dead[i] = False
                self.rejoin_step = j  # its first answer may take longer: graph_timeout, not step_timeout
                self.event(j, REACTION, "rejoined", i + 1, float(pid),
                           f"vehicle {i + 1} restarted (pid {pid}) and rejoins at step {j}")
            del self.rejoining[i]

    def await_restart(self) -> None:
        """Supervised lockstep: before the next step, wait (up to graph_timeout) until the launcher
        has restarted the dead processes, so a vehicle misses exactly the step at which it died."""
        deadline = time.monotonic() + self.graph_timeout
        while not self.restart_due <= set(self.rejoining) and time.monotonic() < deadline:
            if self.stop.stopped:
                raise Interrupted()
            self.read_pids()
            self._idle(20_000_000)
        self.restart_due.clear()

    def _gone(self, i: int) -> bool:
        poller = select.poll()
        poller.register(self.pidfds[i], select.POLLIN)
        return bool(poller.poll(0))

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
        return all(i in bound or self.bind_events(i) for i in range(self.n))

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
                raise RunFailed(f"{seen} of {self.observers} observer(s) on /world/states and /world/scenario "
                                f"within {timeout_s:g} s")
            self._idle(20_000_000)

    def observers_matched(self) -> int:
        vehicles = {node_name(i) for i in range(1, self.n + 1)}
        scenario = sum(1 for e in self.node.get_subscriptions_info_by_topic(bagio.SCENARIO_TOPIC)
                       if e.node_name not in vehicles)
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
        if self.restart_due:
            self.await_restart()
        if self.pids_file and any(self.dead):
            self.read_pids()  # a restarted vehicle process has a new pid
        for kind, vid, value, detail in self.fault_events.get(j, ()):
            self.event(j, FAULT, kind, vid, value, detail)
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
                    xs, vs, a_s = x[k], v[k], applied[k]
                else:
                    xs, vs = float(pos[s, k]), float(vel[s, k])
                    a_s = float(acc[s - 1, k]) if s else 0.0
            else:  # before the first real message: the step-0 state extrapolated back
                xs = float(pos[0, k] + vel[0, k] * (s * dt))
                vs, a_s = float(vel[0, k]), 0.0
            data = encode(stamp_step(s) * self.dt_ns, k + 1, xs, vs, a_s, j)
            publish(data)
            broadcasts.append((self.pos_topics[k], data))
        # the ego states last: a vehicle woken by its ego state mostly holds its inputs already
        for i, publish in enumerate(self.raw_ego):
            publish(encode(t_ns, i + 1, x[i], v[i], applied[i], j))
        bag = self.bag
        if bag is not None:  # while the vehicles compute: the last step's commands and states, this one's broadcasts
            add = bag.add
            add(bagio.CLOCK_TOPIC, t_ns, clock)
            for topic, data in broadcasts:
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

    def _publish_faulty(self, j: int) -> list[tuple[str, bytes]]:
        """Every copy the fault plan publishes at slot j (``FaultPlan.published``: outages, drops,
        duplicates, reordering, corruptions, clock skew). All copies of a slot but the last carry
        ``header.frame_id = MORE_FRAME``, so a receiver knows when slot j of a link is complete."""
        out = []
        encode = wire.vehicle_state
        for k, publish in enumerate(self.raw_pos):
            copies = self.fp.published(k + 1, j, self.pos, self.vel, self.acc)
            last = len(copies) - 1
            for c, (stamp, x, v, a) in enumerate(copies):
                stamp_ns = int(round(stamp * 1e9))
                if c < last:
                    data = self._state_with_frame(stamp_ns, k + 1, x, v, a, j, MORE_FRAME)
                else:
                    data = encode(stamp_ns, k + 1, x, v, a, j)
                publish(data)
                out.append((self.pos_topics[k], data))
        return out

    def _state_with_frame(self, stamp_ns, vid, x, v, a, j, frame) -> bytes:
        from rclpy.serialization import serialize_message

        msg = self._state_type()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        msg.header.frame_id = frame
        msg.vehicle_id, msg.position, msg.velocity, msg.acceleration, msg.step = vid, x, v, a, j
        return serialize_message(msg)

    def _collect_lockstep(self, j: int) -> None:
        dead = self.dead
        have = list(dead)  # the dead are not waited for
        self._got = sum(have)
        t0 = time.monotonic()
        deadline = t0 + (self.graph_timeout if j == self.rejoin_step else self.step_timeout)
        waiter, take = self.waiter, self._take
        while self._got < self.n:
            ready = waiter.wait(POLL_NS)
            for sub in ready:
                take(sub, j, have)
            if self._got >= self.n:
                break
            if self.stop.stopped:
                raise Interrupted()
            if not ready and self.pidfds:  # a quiet wait: has a process we wait for died?
                for i in self.exited():
                    if not have[i]:
                        self.mark_dead(j, i, "vehicle_dead", f"vehicle {i + 1}'s process "
                                       f"(pid {self.pids.get(i + 1)}) exited before answering step {j}")
                        if self.supervised and self.time_mode == "lockstep":
                            self.restart_due.add(i)
                        have[i] = True
                        self._got += 1
            if time.monotonic() > deadline:
                self.on_step_timeout(j, [i + 1 for i in range(self.n) if not have[i]])
                break
        if any(dead):
            self.apply_policy(j)
        if j == self.rejoin_step:
            self.event(j, INFO, "rejoin_wait", 0, time.monotonic() - t0,
                       f"step {j}: {time.monotonic() - t0:.3f} s until a rejoining vehicle answered")
        self.last_cmd[:] = self.acc[j]

    def on_step_timeout(self, j: int, missing: list[int]) -> None:
        """A missed lockstep deadline: each missing vehicle is marked dead (later steps do not
        wait for it) and falls under ``safety.timeout_policy`` from step j on. Supervised, a
        vehicle whose process is alive but silent (stalled) is killed, so the launcher restarts it."""
        for vid in missing:
            self.mark_dead(j, vid - 1, "step_timeout",
                           f"vehicle {vid} sent no command for step {j} within {self.step_timeout:g} s")
            if self.supervised and self.time_mode == "lockstep":
                self._kill_stalled(j, vid)

    def _kill_stalled(self, j: int, vid: int) -> None:
        i, pid = vid - 1, self.pids.get(vid)
        if pid is None or i not in self.pidfds or self._gone(i):
            return  # no pid known, or it is dying anyway: the pidfd path restarts it
        others = sorted(v for v, p in self.pids.items() if p == pid and v != vid)
        if others:  # killing it would kill healthy vehicles too
            self.event(j, INFO, "stalled_kept", vid, float(pid), f"vehicle {vid}'s process {pid} is silent but "
                       f"also runs vehicle(s) {others}: not killed, so not restarted")
            return
        self._sigkill(i, pid)
        self.restart_due.add(i)
        self.event(j, REACTION, "stalled_killed", vid, float(pid), f"vehicle {vid}'s process {pid} is alive but "
                   f"silent: killed, so that the supervising launcher restarts it")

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
            if self.dead[i]:
                continue
            if not have[i]:
                self.acc[j, i] = self.last_cmd[i]
                self.held_commands += 1
                self.event(j, REACTION, "command_held", i + 1, float(self.last_cmd[i]),
                           f"vehicle {i + 1}: no command for step {j} by its deadline, last one held")
        if any(self.dead):
            self.apply_policy(j)
        self.last_cmd[:] = self.acc[j]

    # ----- events -------------------------------------------------------------------------------------
    def event(self, j: int, category: int, kind: str, vid: int, value: float, detail: str) -> None:
        t_ns = max(j, 0) * self.dt_ns
        data = cdr.world_event(t_ns, max(j, 0), category, kind, vid, value, detail)
        self.pub_events.publish(data)
        if self.bag is not None:
            self.bag.add(bagio.EVENTS_TOPIC, t_ns, data)
        self.events.append((j, kind, vid, category))

    def _collisions(self, j: int) -> None:
        h = headways(self.pos[j], self.p.ring_length)
        below = h < self.p.vehicle_length
        for k in np.flatnonzero(below & ~self.below):
            self.event(j, COLLISION, "collision", int(k) + 1, float(h[k]),
                       f"vehicle {k + 1} headway {h[k]:.3f} m < vehicle length")
        self.below = below

    # ----- reporting ----------------------------------------------------------------------------------
    def report_progress(self, now: float) -> None:
        done = self.step_done + 1
        wall = max(now - self.t_start, 1e-9)
        sim = self.step_done * self.p.dt
        rate = done / wall
        print(f"[world] t = {sim:7.1f} / {self.steps * self.p.dt:g} s  step {self.step_done}/{self.steps}  "
              f"{rate:7.0f} steps/s  real-time factor {sim / wall:6.1f}x", file=sys.stderr, flush=True)

    def close(self, status: str, reason: str) -> dict:
        """Finalize the bag (``custom_data`` status and reason) and return the run summary. A bag
        that cannot be written (a full disk) turns the status into ``failed`` with that reason."""
        start = getattr(self, "t_start", None)
        wall = None if start is None else getattr(self, "t_end", time.monotonic()) - start
        done = self.step_done + 1
        if self.bag is not None:
            failed = self._close_bag(status, reason, done)
            if failed is not None and status != "failed":
                status, reason = "failed", self._bag_failure(failed)
        collisions = sum(1 for e in self.events if e[1] == "collision")
        return {
            "status": status, "reason": reason, "time_mode": self.time_mode,
            "steps": self.steps, "steps_done": done, "states_published": self.states_published,
            "wall_time_s": wall, "steps_per_s": done / wall if wall else None,
            "collisions": collisions, "events": len(self.events),
            "held_commands": self.held_commands, "late_commands": self.late_commands,
            "faults": self._counts(FAULT), "reactions": self._counts(REACTION),
            "dead_vehicles": [i + 1 for i in range(self.n) if self.dead[i]],
            "ignored_commands": self.ignored_commands,
            "world_cpu_s": getattr(self, "cpu_s", None),
            "bag": self.bag_dir,
            "states_in_bag": self.bag.states_durable() if self.bag is not None else 0,
        }

    def _bag_failure(self, why: str) -> str:
        """The one-line reason of a failed recording: what failed, and what the bag still holds."""
        kept = self.bag.states_durable() if self.bag is not None else 0
        held = f"steps 0..{kept - 1}" if kept else "no state"
        return f"recording stopped after step {self.step_done}: {why}; the bag holds {held}"

    def _counts(self, category: int) -> dict[str, int]:
        out: dict[str, int] = {}
        for e in self.events:
            if e[3] == category:
                out[e[1]] = out.get(e[1], 0) + 1
        return out

    def _close_bag(self, status: str, reason: str, done: int) -> str | None:
        """The reason the bag could not be written, or None."""
        return self.bag.close({"backend": "ros", "time_mode": self.time_mode, "status": status,
                               "reason": reason, "states_published": str(self.states_published),
                               "steps_done": str(done), "held_commands": str(self.held_commands),
                               "faults": json.dumps(self._counts(FAULT))})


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
    if not set_scheduling("world_node") or not init_rclpy(argv, "world_node"):
        return EXIT_USAGE
    node = None
    world = None
    services = None
    summary_file = ""
    prm: dict = {}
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
        world.pids_file = prm["pids_file"]
        world.supervised = bool(prm["supervised"])
        world.graph_timeout = float(prm["graph_timeout"])
        if prm["observers"] < 0:
            raise ScenarioError(f"parameter observers = {prm['observers']}: must be >= 0")
        world.observers = int(prm["observers"])
        services = ServiceThread(node.context, [node]).start()
        world.publish_scenario()
        if prm["bag_dir"]:
            world.open_bag(prm["bag_dir"], compression)
        world.wait_graph(float(prm["graph_timeout"]))
        if prm["progress"]:
            print(f"[world] graph complete: {world.n} vehicles matched"
                  + (f"; waiting for {world.observers} observer(s) on /world/states and /world/scenario"
                     if world.observers else "")
                  + (f"; holding {prm['start_hold']:g} s before step 0" if prm["start_hold"] > 0 else ""),
                  file=sys.stderr, flush=True)
        world.wait_observers(float(prm["graph_timeout"]))
        if prm["start_hold"] > 0:
            world.hold(float(prm["start_hold"]))
        world.run(bool(prm["progress"]))
        world.finish_events()
        world.flush_observers()
        if world._counts(FAULT):
            status, reason, code = "faults", "finished with faults: " + ", ".join(
                f"{kind} x{count}" for kind, count in world._counts(FAULT).items()), EXIT_FAULTS
    except bagio.BagWriteFailed as err:  # a full disk: the complete chunks stay readable
        status, reason, code = "failed", world._bag_failure(str(err)) if world else str(err), EXIT_FAILED
    except (ScenarioError, bagio.BagError) as err:
        status, reason, code = "error", str(err), EXIT_USAGE
    except ParameterException as err:
        status, reason, code = "error", f"bad parameter: {str(err).splitlines()[0]}", EXIT_USAGE
    except RunFailed as err:
        status, reason, code = "failed", str(err), EXIT_FAILED
    except Interrupted:
        done = world.step_done if world is not None else -1
        why = _stop_reason(prm.get("stop_reason_file", "") if prm else "")
        if why:  # the launcher stopped the run because a process of it failed
            status, reason, code = "failed", why, EXIT_FAILED
        else:
            status, reason, code = "interrupted", f"stopped by signal {stop.signal} after step {done}", \
                EXIT_INTERRUPTED
    except Exception as err:  # noqa: BLE001 - a bug or an unforeseen failure: a finalized bag that says so
        status, reason, code = "crashed", _one_line(err), EXIT_FAILED
    finally:
        try:
            summary = world.close(status, reason) if world is not None else {"status": status, "reason": reason}
        except Exception as err:  # noqa: BLE001 - the summary must still be written
            summary = {"status": "crashed", "reason": f"finalizing the run: {_one_line(err)}"}
        if summary["status"] != status and code in (EXIT_OK, EXIT_FAULTS, EXIT_INTERRUPTED):
            code = EXIT_FAILED  # the bag could not be finalized
        if summary_file:
            tmp = Path(summary_file + ".tmp")
            tmp.write_text(jsonout.dumps(summary))
            tmp.replace(summary_file)
        elif summary["reason"]:
            print(f"world_node: {summary['status']}: {summary['reason']}", file=sys.stderr)
        if services is not None:
            services.stop()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code


def _one_line(err: BaseException) -> str:
    """``Type: message``, first line, at most 300 characters."""
    text = str(err).strip().splitlines()
    line = f"{type(err).__name__}: {text[0]}" if text else type(err).__name__
    return line if len(line) <= 300 else line[:297] + "..."


def _stop_reason(path: str) -> str:
    """The launcher's one-line reason for stopping the run (written before its SIGINT), or ""."""
    if not path:
        return ""
    try:
        with open(path, "rb") as f:
            text = f.read(1000).decode("utf-8", "replace")
    except OSError:
        return ""
    lines = text.strip().splitlines()
    return lines[0] if lines else ""


def main_exit() -> None:
    sys.exit(main())


if __name__ == "__main__":
    main_exit()
