"""The world's intake: every message it takes from the network (docs/design/world-intake.md).

``WorldIntake`` is the part of ``world_node.WorldNode`` that takes ``/vehicle_<i>/cmd``,
``/vehicles/events`` and ``/world/disturb`` (whose requests ``disturb.RuntimeDisturbances``
queues and applies): bounded per wake-up, rate-limited per sender,
decoded totally (``intake``), and every refusal reported as an event naming the sender.
It uses the node's state (``self.n``, ``self.cmd``, ``self.dead``, the subscriptions,
``self.event`` ...), set up by ``WorldNode.__init__``.
"""

from __future__ import annotations

import math
import time

from platoon_ros import cdr
from platoon_ros.model.faults import FAULT, REACTION, timeout_acceleration
from platoon_ros.ros import intake
from platoon_ros.ros.interface import DISTURB_TOPIC, INFO, UNKNOWN_NODE, VEHICLE_EVENTS_TOPIC, node_of  # noqa: F401
from platoon_ros.ros.world.state import WorldState

# Messages taken from one subscription per wake-up: a flooded topic cannot keep the wait loop
# from the others, from its deadline or from the stop flag.
MAX_TAKE = 64


def intake_qos():
    """The world's inputs keep every sample until it is taken (KEEP_ALL; memory bounded by the
    DDS resource limits): a reader that is full refuses new samples and reliable writers resend
    them, so one flooding writer makes the others wait instead of pushing an honest vehicle's
    command out of a KEEP_LAST history (seen: a lost command, a vehicle timed out). Fast DDS
    holds at most 5000 samples per such reader (its default resource limit, measured here)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE
    )


def _describe(node, gid: bytes) -> str:
    """A sender as the graph knows it: its node's name (if discovery named it) and its gid."""
    if node is None or node.node_name == UNKNOWN_NODE:  # rmw's placeholders until discovery names it
        name = "unknown node"
    else:
        name = f"{node.node_namespace.rstrip('/')}/{node.node_name}"
    return f"{name}, gid {gid.hex()}"


def cmd_budget_key(gid: bytes, i: int) -> bytes:
    """The cmd budget's key of a sender: its gid and the vehicle index (one writer on two cmd
    topics spends two budgets)."""
    return gid + b"%d" % i


class WorldIntake(WorldState):
    def init_intake(self) -> None:
        """Events are taken only from publishers of the vehicle nodes (gid -> vehicle index);
        every input has a per-sender budget."""
        self.event_vehicle: dict[bytes, int] = {}
        # a vehicle's node (/namespace/name) -> its index, once bound (liveness.vehicle_gids)
        self.vehicle_index: dict[str, int] = {}
        self.vehicle_names: dict[int, str] = {}
        self.max_acc = intake.max_acceleration(self.s)
        self.budgets = {
            "cmd": intake.Budget(per_step=4, per_second=50, burst=200),
            "events": intake.Budget(per_step=32, per_second=200, burst=2000),
            "disturb": intake.Budget(per_step=1, per_second=10, burst=20),
        }
        self.reported: set = set()  # (kind, sender, reason) of malformed events, reported once
        self._cmd_sender: dict[int, tuple] = {}  # vehicle index -> its last command sender (_take)

    def _take(self, sub, j: int, have) -> None:
        """At most MAX_TAKE messages of one subscription (the wait loop comes back for more)."""
        if sub is self.sub_disturb:
            self._take_disturbances(j)
            return
        if sub is self.sub_vevents:
            self._take_vehicle_events(j)
            return
        i = self.cmd_route[sub]
        bag = self.bag
        handle, msg_type = sub.handle, sub.msg_type
        spend, steps, now = self.budgets["cmd"].spend, self.step_done + 1, time.monotonic()
        # the last sender's gid as rclpy hands it, its bytes and budget key: no copies for the usual one
        known_raw, gid, key = self._cmd_sender.get(i, (None, b"", b""))
        for _ in range(MAX_TAKE):
            got = handle.take_message(msg_type, True)
            if got is None:
                break
            data, info = got
            raw = info["publisher_gid"]["data"]
            if raw != known_raw:
                known_raw, gid = raw, bytes(raw)
                key = cmd_budget_key(gid, i)
            verdict = spend(key, steps, now)
            if verdict:
                self._flood(verdict, "cmd", key, gid, self.cmd_topics[i], j, i + 1)
                continue
            if gid != self.cmd_gid[i] and not self._from_vehicle(i, gid, j):
                continue
            try:
                vid, step, a = intake.command(data)
                if vid != i + 1 or step > self.steps or (j >= 0 and step > j):
                    raise intake.Malformed(f"command: vehicle_id {vid}, step {step} (the world is at step {j})")
            except intake.Malformed as err:
                self._refused(j, FAULT, "malformed_command", i + 1, math.nan, self.cmd_topics[i], gid, str(err))
                self._stand_in(j, i, have)  # its own node's only message while the world waits: its answer
                continue
            if not -self.max_acc <= a <= self.max_acc:  # NaN, inf or absurd: never integrated
                self._refuse_acceleration(j, i, step, a, gid, have)
                continue
            if bag is not None:
                bag.add(self.cmd_topics[i], max(j, 0) * self.dt_ns, data)
            if self.dead[i]:
                self.ignored_commands += 1
            elif have is not None and step == j and not have[i]:
                self.cmd[j, i] = a
                have[i] = True
                self._got += 1
                self.latency.add(now - self.ego_sent[i])
            elif j >= 0 and step < j:
                self.late_commands += 1
                if step >= 0:
                    self.latency.add(now - self.step_sent[step])
        self._cmd_sender[i] = (known_raw, gid, key)

    def _refuse_acceleration(self, j: int, i: int, step: int, a: float, gid: bytes, have) -> None:
        """A command of vehicle i+1's own node whose acceleration is not finite or beyond
        ``intake.max_acceleration``: never integrated, treated as a missing command."""
        self._refused(
            j,
            FAULT,
            "invalid_command",
            i + 1,
            a,
            self.cmd_topics[i],
            gid,
            f"acceleration {a!r} for step {step} (|a| must be <= {self.max_acc:g} m/s^2)",
        )
        if step == j:
            self._stand_in(j, i, have)

    def _stand_in(self, j: int, i: int, have) -> None:
        """Vehicle i+1's step-j command was refused: in lockstep the timeout policy answers for
        this one step (the vehicle is not marked dead, so the next step waits for it again); in
        realtime nothing is done here, and at the deadline the last command is held
        (``command_held``), as for any missing command."""
        if have is None or have[i] or self.dead[i] or self.time_mode == "realtime":
            return
        prev = self.acc[j - 1, i] if j else None
        self.cmd[j, i] = timeout_acceleration(self.policy, prev, self.vel[j, i], self.brake, self.p.dt)
        have[i] = True
        self._got += 1
        self.event(
            j,
            REACTION,
            "command_replaced",
            i + 1,
            float(self.cmd[j, i]),
            f"vehicle {i + 1}: its command for step {j} refused, the world applies '{self.policy}' for it",
        )

    def _publisher(self, topic: str, gid: bytes):
        return next((e for e in self.node.get_publishers_info_by_topic(topic) if bytes(e.endpoint_gid) == gid), None)

    def _who(self, topic: str, gid: bytes) -> str:
        return _describe(self._publisher(topic, gid), gid)

    def _refused(
        self, j: int, category: int, kind: str, vid: int, value: float, topic: str, gid: bytes, reason: str
    ) -> None:
        """A refused input: one event naming the input, the sender and the reason (cut short)."""
        self.event(j, category, kind, vid, value, f"{topic} from {self._who(topic, gid)}: {intake.cut(reason)}")

    def _flood(self, verdict: int, budget: str, key: bytes, gid: bytes, topic: str, j: int, vid: int) -> None:
        """A message over its sender's budget: dropped; a ``flood`` fault once per window and sender."""
        b = self.budgets[budget]
        if verdict == b.REPORT:
            self.event(
                j,
                FAULT,
                "flood",
                vid,
                float(b.refused(key)),
                f"{topic} from {self._who(topic, gid)}: over its budget ({b.limits()}); its messages "
                f"are dropped (value: dropped so far)",
            )

    def _from_vehicle(self, i: int, gid: bytes, j: int) -> bool:
        """A command from a publisher that is not bound to vehicle i: ignored; reported unless it
        is vehicle i's own restarted node before it has rejoined."""
        self.ignored_commands += 1
        if gid in self.rogue_reported:
            return False
        node = self._publisher(self.cmd_topics[i], gid)
        name = node_of(node)
        # its own restarted node, or one whose node the graph does not know yet (a sample can
        # arrive before discovery names its node): not reported now; a foreign one is on its
        # next command
        if (self.dead[i] or i in self.rejoining) and name in (self.vehicle_names.get(i), UNKNOWN_NODE):
            return False
        if intake.reported_once(self.rogue_reported, gid):
            self.event(
                j,
                FAULT,
                "foreign_command",
                i + 1,
                math.nan,
                f"a command on {self.cmd_topics[i]} from a publisher that is not vehicle {i + 1}'s node "
                f"({_describe(node, gid)}): ignored",
            )
        return False

    def bind_events(
        self, i: int, old: set[bytes] | frozenset = frozenset(), publishers: list[tuple[bytes, str]] | None = None
    ) -> bool:
        """Accept ``/vehicles/events`` from every publisher of vehicle i+1's node; True if it has
        one that is not in ``old`` (the gids of its node before a restart). ``publishers``: the
        topic's (gid, node) from :meth:`event_publishers`, when the caller binds many vehicles at once
        (one graph query for all: at N = 1000 one per vehicle was 10^6 endpoints a poll)."""
        name = self.vehicle_names.get(i)
        if name is None:
            return False
        found = self.event_publishers() if publishers is None else publishers
        gids = [g for g, node in found if node == name]
        for g in gids:
            if len(self.event_vehicle) < 16 * self.n:  # restarts add gids; bounded all the same
                self.event_vehicle[g] = i
                self.budgets["events"].reserve(g)
        return any(g not in old for g in gids)

    def event_publishers(self) -> list[tuple[bytes, str]]:
        """(gid, node) of every publisher on ``/vehicles/events`` the graph knows."""
        return [(bytes(e.endpoint_gid), node_of(e)) for e in self.node.get_publishers_info_by_topic(self.vevents_topic)]

    def _event_sender(self, gid: bytes, j: int) -> int | None:
        """Vehicle index whose node published ``gid`` on /vehicles/events, or None (a foreign
        sender, reported once; or a node discovery has not named yet while a vehicle is dead
        or rejoining: a restarted vehicle's, dropped quietly)."""
        node = self._publisher(self.vevents_topic, gid)
        i = None if node is None else self.vehicle_index.get(node_of(node))
        if i is not None:
            if len(self.event_vehicle) < 16 * self.n:  # restarts add gids; bounded all the same
                self.event_vehicle[gid] = i
                self.budgets["events"].reserve(gid)
            return i
        if node is None and (any(self.dead) or self.rejoining):
            return None
        if intake.reported_once(self.rogue_reported, gid):
            self.event(
                j,
                FAULT,
                "foreign_event",
                0,
                math.nan,
                f"{self.vevents_topic} from a publisher that is no vehicle node of this run "
                f"({_describe(node, gid)}): ignored",
            )
        return None

    def _within_budget(self, sub, budget: str, topic: str, j: int):
        """(data, gid) of at most MAX_TAKE messages of ``sub`` whose sender is within its ``budget``
        (a sender over it is reported as a flood). The cmd topics do the same inline: the hot path."""
        handle, msg_type = sub.handle, sub.msg_type
        spend, steps, now = self.budgets[budget].spend, self.step_done + 1, time.monotonic()
        for _ in range(MAX_TAKE):
            got = handle.take_message(msg_type, True)
            if got is None:
                return
            data, info = got
            gid = bytes(info["publisher_gid"]["data"])
            verdict = spend(gid, steps, now)
            if verdict:
                self._flood(verdict, budget, gid, gid, topic, j, 0)
                continue
            yield data, gid

    def _take_vehicle_events(self, j: int) -> None:
        """Reactions the vehicles report (rejections, degraded/recovered): checked, then
        republished on ``/world/events`` and recorded (re-encoded, so only checked fields go out)."""
        for data, gid in self._within_budget(self.sub_vevents, "events", self.vevents_topic, j):
            i = self.event_vehicle.get(gid)
            if i is None:
                i = self._event_sender(gid, j)
                if i is None:
                    continue
            try:
                step, category, kind, vid, value, detail = intake.event(data)
                if vid != i + 1 or step > self.steps:
                    raise intake.Malformed(f"event {kind}: vehicle_id {vid}, step {step} from vehicle {i + 1}'s node")
            except intake.Malformed as err:
                if intake.reported_once(self.reported, ("malformed_event", gid, str(err)[:40])):
                    self._refused(j, FAULT, "malformed_event", i + 1, math.nan, self.vevents_topic, gid, str(err))
                continue
            if kind == "finished":
                self.finished.add(vid)
                continue
            out = cdr.world_event(step * self.dt_ns, step, category, kind, vid, value, detail)
            self.pub_events.handle.publish_raw(out)
            if self.bag is not None:
                self.bag.add(self.events_topic, step * self.dt_ns, out)
            self.vehicle_events += 1
            self.events.append((step, kind, vid, category))
