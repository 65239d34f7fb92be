""":class:`FaultPlan`: every fault of a resolved scenario worked out per step, in advance: what the
world publishes (``link``), what receivers hold after validation (``channel``), the degraded slots,
the kills and the event timeline."""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from platoon_ros.model.channel import ChannelPlan
from platoon_ros.model.errors import ScenarioError
from platoon_ros.model.faults.copies import Copy, Corruption, Rejection, corrupt
from platoon_ros.model.faults.kinds import _DROP_SALT, _EPS, FALLBACK_LAW, FAULT, LEADER_LAWS, REACTION
from platoon_ros.model.faults.receivers import ReceiverLimits, stamp_rejection
from platoon_ros.model.faults.timeout import timeout_acceleration
from platoon_ros.model.spec import Fault, Safety, Scenario


class FaultPlan:
    """Every fault of a resolved scenario, worked out per step. Build with :meth:`from_scenario`.

    Attributes (arrays indexed [sender - 1, step or slot]):
      ``link``: the ChannelPlan the world publishes (outage, drop, reorder applied).
      ``channel``: the ChannelPlan receivers act on (``link`` after validation).
      ``held_stamp``: stamp (s) of the message receivers hold after each slot (None without
      channel faults; :meth:`held_stamps` works in both cases).
      ``degraded``: (steps + 1,) bool, slots at which leader-law followers run OVM.
      ``kills``: [(step, vehicle)]; ``killed_from``: (count,) first dead step (steps + 1: never).
      ``skew``: clock offset (s) on the stamp of each described step.
      ``corruptions``: {(sender, described step): Corruption}.
      ``rejections``: every copy receivers reject, in slot order.
    """

    def __init__(self, faults: Sequence[Fault], safety: Safety, model: str, base: ChannelPlan, seed: int):
        self.faults = faults
        self.safety = safety
        self.model = model
        n, steps, dt = base.count, base.steps, base.dt
        self.count, self.steps, self.dt = n, steps, dt
        self.timeout_policy = safety.timeout_policy
        self.brake_deceleration = safety.brake_deceleration
        self.limits = {
            k: ReceiverLimits(
                link.delay + link.jitter + safety.stale_after, safety.max_speed, safety.future_tolerance, dt
            )
            for k, link in base.links.items()
        }
        # Without channel faults nothing below writes to these, so the base arrays are shared
        # (no copies: a fault-free run of 10^7 steps costs nothing here).
        self.changes_channel = any(f.kind != "kill_vehicle" for f in faults)
        lost = base.lost.copy() if self.changes_channel else base.lost
        arrival = base.arrival.copy() if self.changes_channel else base.arrival
        shape = (n, steps + 1)
        self.skew = np.zeros(shape) if self.changes_channel else np.broadcast_to(0.0, shape)
        self.duplicated = np.zeros(shape, dtype=bool) if self.changes_channel else np.broadcast_to(False, shape)
        self.corruptions: dict[tuple[int, int], Corruption] = {}
        self.late: dict[tuple[int, int], list[int]] = {}  # (sender, slot) -> reordered steps arriving then
        self.kills: list[tuple[int, int]] = []
        self.killed_from = np.full(n, steps + 1, dtype=np.int64)
        touched: set[int] = set()
        for idx, f in enumerate(faults):
            k = f.vehicle
            start, end = self._interval(f)
            if f.kind == "kill_vehicle":
                self.kills.append((start, k))
                self.killed_from[k - 1] = min(self.killed_from[k - 1], start)
                continue
            touched.add(k)
            if f.kind == "outage":
                lost[k - 1, start:end] = True
            elif f.kind == "drop":
                u = np.random.default_rng([seed, _DROP_SALT, idx]).random(end - start)
                assert f.probability is not None  # validated: a drop has one (default 1)
                lost[k - 1, start:end] |= u < f.probability
            elif f.kind == "reorder":
                for s in range(start, min(end, steps), 2):
                    arrival[k - 1, s] = max(arrival[k - 1, s], arrival[k - 1, s + 1])
                    self.late.setdefault((k, int(arrival[k - 1, s])), []).append(s)
            elif f.kind == "duplicate":
                self.duplicated[k - 1, start:end] = True
            elif f.kind == "corrupt":
                assert f.value is not None and f.field is not None  # validated
                for s in range(start, end):
                    self.corruptions[(k, s)] = Corruption(f.value, f.field, f.magnitude, idx)
            elif f.kind == "clock_skew":
                assert f.offset is not None  # validated: a clock skew has one
                self.skew[k - 1, start:end] += f.offset
        self.kills.sort()
        self.rejections: list[Rejection] = []
        if self.changes_channel:
            self.link = copy.copy(base)
            self.link.lost, self.link.arrival = lost, arrival
            self.link.source = base.source.copy()
            for k in touched:
                self.link.source[k - 1] = newest_delivered(arrival[k - 1], lost[k - 1], base.links[k].delay_steps(dt))
            self.channel = copy.copy(self.link)
            self.channel.source = self.link.source.copy()
            self.held_stamp = np.maximum(self.link.source, 0) * dt + self._skew_of(self.link.source)
            for k in sorted(touched):
                self._receive(k)
        else:
            self.link = self.channel = base
            self.held_stamp = None  # see held_stamps()
        self.degraded = np.zeros(steps + 1, dtype=bool)
        if model in LEADER_LAWS:
            age = np.arange(steps + 1) * dt - self.held_stamps(n)
            self.degraded = age > self.limits[n].max_age + _EPS

    def held_stamps(self, k: int) -> np.ndarray:
        """Stamp (s) of the message receivers hold from sender k after each slot."""
        if self.held_stamp is not None:
            held: np.ndarray = self.held_stamp[k - 1]
            return held
        stamps: np.ndarray = np.maximum(self.channel.source[k - 1], 0) * self.dt
        return stamps

    @staticmethod
    def limits_of(s: Scenario) -> dict[int, ReceiverLimits]:
        """Each sender's :class:`ReceiverLimits` of a resolved scenario (as the plan's ``limits``),
        without building the plan: what a vehicle node's receivers use."""
        n, dt, safety, net = s.vehicles.count, s.simulation.dt, s.safety, s.network
        out = {}
        for k in range(1, n + 1):
            link = net.leader if k == n else net.predecessor
            out[k] = ReceiverLimits(
                link.delay + link.jitter + safety.stale_after, safety.max_speed, safety.future_tolerance, dt
            )
        return out

    @classmethod
    def from_scenario(cls, s: Scenario, base: ChannelPlan | None = None) -> FaultPlan:
        """The plan of a resolved scenario (``base``: its channel plan, built if not given)."""
        from platoon_ros.model.platoon import channel_plan, laws_of

        # the law whose followers degrade: the scenario's, or the first leader law a vehicle runs
        law = s.model.type
        if law not in LEADER_LAWS:
            law = next((name for name, _k in laws_of(s).values() if name in LEADER_LAWS), law)
        return cls(s.faults, s.safety, law, base or channel_plan(s), s.network.seed)

    @property
    def active(self) -> bool:
        """Whether anything differs from a fault-free run (faults, or a degraded slot)."""
        return bool(self.faults) or bool(self.degraded.any())

    def _interval(self, f: Fault) -> tuple[int, int]:
        start = int(round(f.time / self.dt))
        d = f.duration
        end = self.steps + 1 if d is None else int(round((f.time + d) / self.dt))
        return start, min(max(end, start + 1), self.steps + 1)

    def _skew_of(self, steps_described: np.ndarray) -> np.ndarray:
        rows = np.arange(self.count)[:, None]
        return np.where(steps_described >= 0, self.skew[rows, np.maximum(steps_described, 0)], 0.0)

    def stamp_of(self, k: int, step: int) -> float:
        """The stamp (s) of sender k's message describing ``step``, as receivers see it."""
        return max(step, 0) * self.dt + (float(self.skew[k - 1, step]) if step >= 0 else 0.0)

    def copies(self, k: int, j: int) -> list[Copy]:
        """What the world publishes for sender k at slot j, in order: the regular copy, then extras."""
        s = int(self.link.source[k - 1, j])
        regular = Copy(s, self.stamp_of(k, s), self.corruptions.get((k, s)))
        out = [regular]
        if self.duplicated[k - 1, j]:
            out.append(Copy(s, regular.stamp, regular.corruption, "duplicate"))
        for r in self.late.get((k, j), ()):
            if r < s and not self.link.lost[k - 1, r]:
                out.append(Copy(r, self.stamp_of(k, r), self.corruptions.get((k, r)), "reordered"))
        return out

    def _receive(self, k: int) -> None:
        """Run sender k's copies through the receivers' validation; fill channel and held_stamp."""
        limits = self.limits[k]
        held_step: int | None = None
        held_stamp: float | None = None
        for j in range(self.steps + 1):
            now = j * self.dt
            for c in self.copies(k, j):
                reason = stamp_rejection(now, c.stamp, held_stamp, limits)
                value = c.corruption.value if c.corruption else None
                if value in ("nan", "inf"):
                    reason = "not_finite"
                elif value == "future_stamp" or value == "past_stamp":
                    stamp = corrupt(c.corruption, c.stamp, 0.0, 0.0)[0]
                    reason = stamp_rejection(now, stamp, held_stamp, limits)
                    if reason is None:
                        assert c.corruption is not None  # its value is a stamp corruption's
                        raise ScenarioError(
                            f"faults[{c.corruption.fault}].magnitude = {c.corruption.magnitude!r}: too small, a "
                            f"receiver would accept the stamp at t = {now:.6g} s (use more than "
                            f"safety.stale_after + the link delay)"
                        )
                elif value == "jump" and reason is None:
                    self._check_jump_detectable(c, held_stamp, limits, now)
                    reason = "jump"
                if reason is None:
                    held_step, held_stamp = c.step, c.stamp
                else:
                    self.rejections.append(Rejection(j, k, c.step, reason))
            if held_step is None:
                raise ScenarioError(
                    f"faults: vehicle {k}'s first message is rejected, so its receivers hold "
                    f"nothing valid at t = {now:.6g} s (start the fault after the first step)"
                )
            self.channel.source[k - 1, j] = held_step
            self.held_stamp[k - 1, j] = held_stamp

    def _check_jump_detectable(self, c: Copy, held_stamp: float | None, limits: ReceiverLimits, now: float) -> None:
        # A jump of m metres is surely rejected when m exceeds the apparent motion of a true
        # message (at most max_speed * elapsed) plus the jump check's own reach.
        corruption = c.corruption
        assert corruption is not None and corruption.magnitude is not None  # a jump's copy
        if held_stamp is None:
            raise ScenarioError(
                f"faults[{corruption.fault}].time: a position jump needs an earlier message "
                f"to be detected (move it after the first step)"
            )
        elapsed = abs(c.stamp - held_stamp)
        needed = limits.max_speed * (2 * elapsed + limits.period)
        if corruption.magnitude <= needed:
            raise ScenarioError(
                f"faults[{corruption.fault}].magnitude = {corruption.magnitude!r}: too small "
                f"to be surely detected at t = {now:.6g} s (needs > {needed:.6g} m)"
            )

    def apply_timeouts(
        self, j: int, acceleration: np.ndarray, velocity: np.ndarray, previous: np.ndarray | None
    ) -> None:
        """In place: dead vehicles' accelerations at step j replaced by the timeout policy.

        Arrays have the vehicle on the last axis; ``previous`` is the acceleration applied at j - 1.
        """
        dead = self.killed_from <= j
        if not dead.any():
            return
        prev = None if previous is None else previous[..., dead]
        acceleration[..., dead] = timeout_acceleration(
            self.timeout_policy, prev, velocity[..., dead], self.brake_deceleration, self.dt
        )

    def events_at(self, j: int) -> list[tuple[str, int, float, str]]:
        """(kind, vehicle, value, detail) of the faults that start at step j, for /world/events."""
        out = []
        for f in self.faults:
            start, end = self._interval(f)
            if start != j:
                continue
            value = {"drop": f.probability, "clock_skew": f.offset, "corrupt": f.magnitude}.get(f.kind)
            what = f.kind + (f" {f.value}" if f.kind == "corrupt" else "")
            span = "" if f.kind == "kill_vehicle" else f" for steps {start}..{end - 1}"
            out.append(
                (f.kind, f.vehicle, math.nan if value is None else float(value), f"{what} on vehicle {f.vehicle}{span}")
            )
        return out

    def published(
        self, k: int, j: int, position: Any, velocity: Any, acceleration: Any, command: Any
    ) -> list[tuple[float, float, float, float, float]]:
        """(stamp s, position, velocity, acceleration, command) of each copy the world publishes for
        sender k at slot j, in order, corruptions applied. Histories index as ``history[step][k - 1]``;
        a pre-start copy carries the step-0 state extrapolated back (``ChannelPlan.delivered``)
        with acceleration and command 0."""
        out = []
        for c in self.copies(k, j):
            if c.step >= 0:
                x, v = float(position[c.step][k - 1]), float(velocity[c.step][k - 1])
                a = float(acceleration[c.step - 1][k - 1]) if c.step else 0.0
                u = float(command[c.step - 1][k - 1]) if c.step else 0.0
            else:
                x = float(position[0][k - 1] + velocity[0][k - 1] * c.step * self.dt)
                v, a, u = float(velocity[0][k - 1]), 0.0, 0.0
            stamp, x, v = corrupt(c.corruption, c.stamp, x, v)
            out.append((stamp, x, v, a, u))
        return out

    def timeline(self) -> list[tuple[int, int, str, int, float, str]]:
        """Every fault and every reaction, as (step, category, kind, vehicle, value, detail) in step
        order, for ``/world/events`` (categories of ``platoon_msgs/WorldEvent``: FAULT, REACTION).

        Reactions: 'rejected' (receivers of a sender refused a copy; value = the step it described),
        'degraded' / 'recovered' (leader-law followers to OVM and back; value = leader message age),
        'timeout_policy' (the world applies hold or brake to a dead vehicle from that step).
        """
        out = []
        for j in sorted({self._interval(f)[0] for f in self.faults}):
            for kind, vid, value, detail in self.events_at(j):
                out.append((j, FAULT, kind, vid, value, detail))
        for r in self.rejections:
            out.append(
                (
                    r.slot,
                    REACTION,
                    "rejected",
                    r.sender,
                    float(r.step),
                    f"receivers of vehicle {r.sender} rejected its message of step {r.step}: {r.reason}",
                )
            )
        change = np.flatnonzero(np.diff(np.concatenate(([False], self.degraded))))
        for j in change:
            j = int(j)
            age = j * self.dt - float(self.held_stamps(self.count)[j])
            if self.degraded[j]:
                out.append(
                    (
                        j,
                        REACTION,
                        "degraded",
                        0,
                        age,
                        f"leader message {age:.3g} s old: followers fall back from {self.model} to {FALLBACK_LAW}",
                    )
                )
            else:
                out.append((j, REACTION, "recovered", 0, age, f"fresh leader message: followers back to {self.model}"))
        for step, vid in self.kills:
            if step <= self.steps:
                out.append(
                    (
                        step,
                        REACTION,
                        "timeout_policy",
                        vid,
                        self.brake_deceleration if self.timeout_policy == "brake" else math.nan,
                        f"vehicle {vid} does not answer: the world applies '{self.timeout_policy}'",
                    )
                )
        out.sort(key=lambda e: (e[0], e[1]))
        return out


def newest_delivered(arrival: np.ndarray, lost: np.ndarray, delay_steps: int) -> np.ndarray:
    """The channel's delivery rule for one sender (as in ``ChannelPlan``): at each slot, the newest
    described step that has arrived and was not lost, or the pre-start extrapolation."""
    steps = arrival.size - 1
    slots = np.arange(steps + 1)
    newest = np.full(steps + 1, np.iinfo(np.int64).min, dtype=np.int64)
    ok = ~lost & (arrival <= steps)
    np.maximum.at(newest, arrival[ok], slots[ok])
    newest = np.maximum.accumulate(newest)
    source: np.ndarray = np.maximum(newest, np.minimum(-1, slots - delay_steps))
    return source
