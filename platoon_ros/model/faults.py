"""Fault injection and the receiver's safety layer, as pure, deterministic plans.

A scenario's ``faults:`` list is a timeline of injected faults (README "Faults and failure
behaviour"); its ``safety:`` mapping sets how vehicles and the world answer them.

Faults on the channel act per sender, like the channel model (``model.channel``): one
broadcast is one transmission, so every receiver of sender k gets the same copies.

- ``outage`` / ``drop``: messages sent (described) in the interval are never delivered.
- ``reorder``: in the interval, messages s and s + 1 (s = start, start + 2, ...) swap: s
  arrives late, right after s + 1, and receivers drop it as out of order.
- ``duplicate``: each copy published at a slot of the interval is published twice.
- ``corrupt``: the message described at a step of the interval carries NaN, inf, a position
  jump, or a stamp from the future or the past.
- ``clock_skew``: the sender's clock is off, so the stamps of its messages are shifted.
- ``kill_vehicle``: the vehicle's process dies; the world answers its step under the
  timeout policy (:func:`timeout_acceleration`).

Receivers check every copy (:func:`validate_broadcast`) and keep the newest valid one; a
follower whose leader message is older than the limit falls back to OVM
(:class:`LeaderWatch`). :class:`FaultPlan` works all of this out in advance from the
scenario: :attr:`FaultPlan.link` is what the world publishes each slot,
:attr:`FaultPlan.channel` what receivers hold after validation, :attr:`FaultPlan.degraded`
the slots at which followers run OVM. The in-process engine delivers from
``FaultPlan.channel``, which is why a lockstep ROS run under faults can equal it.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple, TypeGuard

import numpy as np

from platoon_ros.errors import InputError, show
from platoon_ros.model.channel import ChannelPlan
from platoon_ros.model.errors import ScenarioError
from platoon_ros.model.spec import Fault, Safety, Scenario

FAULT_KINDS = ("kill_vehicle", "outage", "drop", "duplicate", "reorder", "corrupt", "clock_skew")
CORRUPTIONS = ("nan", "inf", "jump", "future_stamp", "past_stamp")
CORRUPT_FIELDS = ("position", "velocity")
TIMEOUT_POLICIES = ("hold", "brake")
# WorldEvent categories (platoon_msgs/msg/WorldEvent.msg)
FAULT, REACTION = 2, 3
# Laws that read the leader's broadcast, and so degrade when it goes stale.
LEADER_LAWS = ("povm", "tovm")
FALLBACK_LAW = "ovm"

SAFETY_DEFAULTS: dict[str, Any] = {
    "stale_after": 1.0,  # s a message may be older than its link's delay + jitter
    "max_speed": 60.0,  # m/s; faster apparent motion is physically impossible
    "future_tolerance": 0.0,  # s a stamp may lie ahead of the receiver's clock
    "timeout_policy": "hold",  # hold | brake: a vehicle that misses the step timeout (--step-timeout)
    "brake_deceleration": 3.0,  # m/s^2, for timeout_policy brake
}

# key -> (required, default); "vehicle" of an outage defaults to the leader (None here).
_COMMON = ("kind", "time")
_KIND_KEYS: dict[str, dict[str, tuple[bool, Any]]] = {
    "kill_vehicle": {"vehicle": (True, None)},
    "outage": {"vehicle": (False, None), "duration": (True, None)},
    "drop": {"vehicle": (True, None), "duration": (False, None), "probability": (False, 1.0)},
    "duplicate": {"vehicle": (True, None), "duration": (False, None)},
    "reorder": {"vehicle": (True, None), "duration": (False, None)},
    "corrupt": {
        "vehicle": (True, None),
        "duration": (False, None),
        "value": (True, None),
        "field": (False, "position"),
        "magnitude": (False, None),
    },
    "clock_skew": {"vehicle": (True, None), "duration": (False, None), "offset": (True, None)},
}
_DEFAULT_MAGNITUDE = {"jump": 1000.0, "future_stamp": 10.0, "past_stamp": 10.0}
_DROP_SALT = 303
_EPS = 1e-9  # s; stamps are multiples of dt, compared after float arithmetic


# --- validation (once, at the edge: called by scenario.resolve) ----------------------------


def _is_number(v: Any) -> TypeGuard[float]:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def validate_faults(faults: Any, count: int, duration: float, dt: float) -> list[dict[str, Any]]:
    """The ``faults:`` list checked and with every default filled in.

    Raises :class:`ScenarioError` with one line naming the key, e.g.
    ``faults[2].vehicle = 99: must be a vehicle id in 1..12``.
    """
    if not isinstance(faults, list):
        raise ScenarioError(f"faults = {show(faults)}: must be a list of fault entries")
    return [_validate_fault(n, f, count, duration, dt) for n, f in enumerate(faults)]


def _validate_fault(n: int, f: Any, count: int, duration: float, dt: float) -> dict[str, Any]:
    key = f"faults[{n}]"
    if not isinstance(f, dict):
        raise ScenarioError(f"{key} = {show(f)}: must be a mapping with a kind and a time")
    kind = f.get("kind")
    if "kind" not in f:
        raise ScenarioError(f"{key}.kind: missing (one of {', '.join(FAULT_KINDS)})")
    if not isinstance(kind, str) or kind not in FAULT_KINDS:
        raise ScenarioError(f"{key}.kind = {show(kind)}: must be one of {', '.join(FAULT_KINDS)}")
    spec = _KIND_KEYS[kind]
    known = (*_COMMON, *spec)
    for k in f:
        if k not in known:
            name = k if isinstance(k, str) and k.isidentifier() and len(k) <= 40 else show(k)
            raise ScenarioError(f"{key}.{name}: unknown key for kind {kind} (known: {', '.join(known)})")
    for k, (required, _d) in {"time": (True, None), **spec}.items():
        if required and k not in f:
            raise ScenarioError(f"{key}.{k}: missing (kind {kind} needs it)")
    out: dict[str, Any] = {"kind": kind}
    t = f["time"]
    if not _is_number(t) or not 0 <= t <= duration:
        raise ScenarioError(f"{key}.time = {show(t)}: must be a number in [0, simulation.duration = {show(duration)}]")
    out["time"] = float(t)
    vehicle = f.get("vehicle", count)
    if not _is_int(vehicle) or not 1 <= vehicle <= count:
        raise ScenarioError(f"{key}.vehicle = {show(vehicle)}: must be a vehicle id in 1..{count}")
    out["vehicle"] = vehicle
    if "duration" in spec:
        d = f.get("duration", None if kind == "clock_skew" else dt)
        if d is not None or kind != "clock_skew":
            if not _is_number(d) or d <= 0:
                raise ScenarioError(f"{key}.duration = {show(d)}: must be a number > 0 (seconds)")
            d = float(d)
        out["duration"] = d
    if kind == "drop":
        p = f.get("probability", 1.0)
        if not _is_number(p) or not 0 < p <= 1:
            raise ScenarioError(f"{key}.probability = {show(p)}: must be a number in (0, 1]")
        out["probability"] = float(p)
    if kind == "corrupt":
        value = f["value"]
        if not isinstance(value, str) or value not in CORRUPTIONS:
            raise ScenarioError(f"{key}.value = {show(value)}: must be one of {', '.join(CORRUPTIONS)}")
        out["value"] = value
        fld = f.get("field", "position")
        if fld not in CORRUPT_FIELDS or (fld != "position" and value not in ("nan", "inf")):
            allowed = ", ".join(CORRUPT_FIELDS) if value in ("nan", "inf") else "position"
            raise ScenarioError(f"{key}.field = {show(fld)}: must be {allowed} for value {value}")
        out["field"] = fld
        if value in _DEFAULT_MAGNITUDE:
            m = f.get("magnitude", _DEFAULT_MAGNITUDE[value])
            if not _is_number(m) or m <= 0:
                raise ScenarioError(
                    f"{key}.magnitude = {show(m)}: must be a number > 0 ({'metres' if value == 'jump' else 'seconds'})"
                )
            out["magnitude"] = float(m)
        elif f.get("magnitude") is not None:  # None: how a resolved scenario stores "unused"
            raise ScenarioError(f"{key}.magnitude: not used by value {value} (only jump, future_stamp, past_stamp)")
        else:
            out["magnitude"] = None
    if kind == "clock_skew":
        off = f["offset"]
        if not _is_number(off) or off == 0:
            raise ScenarioError(f"{key}.offset = {show(off)}: must be a non-zero number of seconds")
        out["offset"] = float(off)
    return out


def validate_safety(safety: dict[str, Any], network: dict[str, Any], dt: float) -> dict[str, Any]:
    """The ``safety:`` mapping checked (unknown keys are refused by the scenario merge)."""
    out = dict(safety)
    for k in ("stale_after", "max_speed", "brake_deceleration"):
        v = out[k]
        if not _is_number(v) or v <= 0:
            raise ScenarioError(f"safety.{k} = {show(v)}: must be a number > 0")
        out[k] = float(v)
    v = out["future_tolerance"]
    if not _is_number(v) or v < 0:
        raise ScenarioError(f"safety.future_tolerance = {show(v)}: must be a number >= 0 (seconds)")
    out["future_tolerance"] = float(v)
    if out["timeout_policy"] not in TIMEOUT_POLICIES:
        raise ScenarioError(
            f"safety.timeout_policy = {show(out['timeout_policy'])}: must be one of {', '.join(TIMEOUT_POLICIES)}"
        )
    if out["stale_after"] < dt:
        raise ScenarioError(
            f"safety.stale_after = {show(out['stale_after'])}: must be at least one step (dt = {show(dt)})"
        )
    return out


# --- receiver side: what a vehicle applies to every incoming broadcast ---------------------


@dataclass(frozen=True)
class ReceiverLimits:
    """What a receiver accepts from one sender. All times in seconds of the receiver's clock.

    ``max_age``: the sender's link delay + jitter + ``safety.stale_after``; ``period``: dt,
    the slack of one broadcast period in the jump check.
    """

    max_age: float
    max_speed: float
    future_tolerance: float
    period: float


class Held(NamedTuple):
    """The message a receiver holds from one sender (a tuple: built for every accepted copy)."""

    stamp: float
    position: float
    velocity: float = math.nan
    acceleration: float = 0.0
    command: float = 0.0


def stamp_rejection(now: float, stamp: float, held_stamp: float | None, limits: ReceiverLimits) -> str | None:
    """The stamp checks of :func:`validate_broadcast` alone: 'future', 'out_of_order', 'stale' or None.

    A stamp equal to the held one is valid (a republished copy of the held message).
    """
    if stamp > now + limits.future_tolerance + _EPS:
        return "future"
    if held_stamp is not None:
        if stamp < held_stamp - _EPS:
            return "out_of_order"
        if stamp <= held_stamp + _EPS:
            return None
    if now - stamp > limits.max_age + _EPS:
        return "stale"
    return None


def slot_limit(next_step: int, ego_step: int | None, last_step: int) -> int:
    """The newest slot a vehicle may take: the world publishes slot j only after it took step
    j - 1's commands (lockstep), so at most the step the vehicle answers next, or its newest ego
    state's step (a restarted vehicle; one behind in realtime); never past the run's last step."""
    newest = next_step if ego_step is None else max(next_step, ego_step)
    return min(newest, last_step)


def slot_rejection(slot: int, limit: int) -> str | None:
    """'ahead' when a copy's slot is past :func:`slot_limit` (a copy that cannot have been sent yet)."""
    return "ahead" if slot > limit else None


def validate_broadcast(
    now: float, stamp: float, position: float, velocity: float, held: Held | None, limits: ReceiverLimits
) -> str | None:
    """Why a receiver must reject this copy of a broadcast, or None if it may use it.

    Reasons, checked in this order: 'not_finite' (NaN or inf anywhere), 'future' (stamp ahead
    of ``now`` by more than the tolerance), 'out_of_order' (older than the held message),
    'stale' (older than ``limits.max_age``; a republished copy of the held message is not
    judged again), 'speed' (|velocity| > max_speed), 'jump' (the position moved farther
    than max_speed allows in the time between the stamps, plus one period).
    """
    if not (math.isfinite(stamp) and math.isfinite(position) and math.isfinite(velocity)):
        return "not_finite"
    reason = stamp_rejection(now, stamp, None if held is None else held.stamp, limits)
    if reason:
        return reason
    if abs(velocity) > limits.max_speed:
        return "speed"
    if held is not None:
        reach = limits.max_speed * (abs(stamp - held.stamp) + limits.period)
        if abs(position - held.position) > reach + 1e-6:  # 1 µm: float round-off of the stamps
            return "jump"
    return None


def fallback_law(model: str, has_predecessor: bool) -> str:
    """The law a follower runs while its leader's messages are stale: OVM where it has a predecessor."""
    return FALLBACK_LAW if model in LEADER_LAWS and has_predecessor else model


class Receiver:
    """What a vehicle keeps of one sender's broadcasts: the newest copy that passes
    :func:`validate_broadcast`, and the reason each rejected copy was refused.

    ``offer(now, stamp, position, velocity, acceleration, command)`` once per incoming copy; it returns the
    rejection reason (log it) or None. ``held`` is the message the controller uses.
    """

    def __init__(self, limits: ReceiverLimits):
        self.limits = limits
        self.held: Held | None = None
        self.rejected = 0

    def offer(
        self,
        now: float,
        stamp: float,
        position: float,
        velocity: float,
        acceleration: float = 0.0,
        command: float = 0.0,
    ) -> str | None:
        reason = validate_broadcast(now, stamp, position, velocity, self.held, self.limits)
        if reason is None:
            self.held = Held(stamp, position, velocity, acceleration, command)
        else:
            self.rejected += 1
        return reason


class LeaderWatch:
    """Normal or degraded, from the age of the held leader message.

    ``update(now, leader_stamp)`` once per step; it returns 'degraded' or 'recovered' when the
    state changes (for ``/world/events``), else None. Degraded while now - stamp > ``limit``;
    the follower returns to its own law at the first step with a fresh message.
    """

    def __init__(self, model: str, has_predecessor: bool, limit: float):
        self.model = model
        self.has_predecessor = has_predecessor
        self.limit = limit
        self.degraded = False

    def update(self, now: float, leader_stamp: float | None) -> str | None:
        if self.model not in LEADER_LAWS or not self.has_predecessor:
            return None
        stale = leader_stamp is None or now - leader_stamp > self.limit + _EPS
        if stale == self.degraded:
            return None
        self.degraded = stale
        return "degraded" if stale else "recovered"

    @property
    def law(self) -> str:
        return fallback_law(self.model, self.has_predecessor) if self.degraded else self.model


# --- world side: a vehicle that does not answer its step -----------------------------------


def timeout_acceleration(policy: str, previous_acceleration: Any, velocity: Any, deceleration: float, dt: float) -> Any:
    """The acceleration the world applies to a vehicle whose command did not come in time.

    'hold': the acceleration applied at the previous step (0 before the first step).
    'brake': -deceleration, but never past a stop: no less than -velocity / dt, and 0 at rest.
    Works elementwise on numpy arrays and on floats.
    """
    if policy == "hold":
        return np.zeros_like(velocity) + (0.0 if previous_acceleration is None else previous_acceleration)
    if policy == "brake":
        return np.minimum(0.0, np.maximum(-deceleration, -np.asarray(velocity, dtype=float) / dt))
    raise InputError(f"unknown timeout policy {policy!r}")


# --- the plan ------------------------------------------------------------------------------


@dataclass(frozen=True)
class Corruption:
    value: str  # nan | inf | jump | future_stamp | past_stamp
    field: str  # position | velocity
    magnitude: float | None  # metres (jump) or seconds (stamps)
    fault: int  # index in the faults list


@dataclass(frozen=True)
class Copy:
    """One copy of sender k's broadcast that the world publishes at a slot, in publishing order."""

    step: int  # the step it describes (negative: pre-start extrapolation)
    stamp: float  # s, as the receivers see it (clock skew included)
    corruption: Corruption | None
    extra: str | None = None  # None for the slot's regular copy, else 'duplicate' | 'reordered'


def corrupt(c: Corruption | None, stamp: float, position: float, velocity: float) -> tuple[float, float, float]:
    """(stamp, position, velocity) of a copy as the world sends it under corruption ``c``."""
    if c is None:
        return stamp, position, velocity
    bad = {"nan": math.nan, "inf": math.inf}
    if c.value in bad:
        return (stamp, bad[c.value], velocity) if c.field == "position" else (stamp, position, bad[c.value])
    m = c.magnitude
    assert m is not None  # a jump and the stamp corruptions carry one (validated)
    if c.value == "jump":
        return stamp, position + m, velocity
    if c.value == "future_stamp":
        return stamp + m, position, velocity
    return stamp - m, position, velocity


@dataclass(frozen=True)
class Rejection:
    slot: int
    sender: int
    step: int
    reason: str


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
