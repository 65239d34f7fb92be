"""Total, bounded reading of what the world takes from the network (docs/design/world-intake.md).

Anything on the run's domain may publish on the world's inputs (``/vehicle_<i>/cmd``,
``/vehicles/events``, ``/world/disturb``). Every decoder here either returns plain values
of bounded size or raises :class:`Malformed` with one short line; none raises anything
else on any bytes. :class:`Budget` rate-limits each sender of each input.

The decoders are :mod:`platoon_ros.codec`'s total decoders, with the intake's limits.
"""

from __future__ import annotations

import math
import re
from typing import Any

from platoon_ros import codec
from platoon_ros.errors import InputError
from platoon_ros.model.spec import Disturbance, Scenario
from platoon_ros.untrusted import load_yaml, show

MAX_COMMAND_BYTES = codec.MAX_COMMAND_BYTES  # a command is 48 bytes plus its mode name
MAX_EVENT_BYTES = 4096
MAX_DISTURB_BYTES = 4096  # the YAML text of one /world/disturb request
MAX_FRAME_ID = codec.MAX_FRAME_ID
MAX_MODE = codec.MAX_MODE
MAX_KIND = 64
MAX_DETAIL = 1024  # a vehicle's event detail (its own are one line of < 200 characters)
DISTURB_DEPTH, DISTURB_NODES = 4, 64  # a disturbance is one flat mapping of at most 5 keys
DETAIL_CHARS = 80  # what of a refused input goes into the refusal's detail
CATEGORIES = range(5)  # COLLISION .. INFO

_KIND = re.compile(r"[a-z][a-z0-9_]*\Z")
Malformed = codec.Malformed


def cut(text: str, limit: int = DETAIL_CHARS) -> str:
    """``text`` on one line, at most ``limit`` characters."""
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def command(data: bytes) -> tuple[int, int, float]:
    """(vehicle_id, step, acceleration) of an AccelerationCommand, or :class:`Malformed`.
    The acceleration may be any double (NaN included): the caller judges it."""
    return codec.decode_command(data)[1:4]


def _command(data: bytes) -> tuple[int, int, float]:
    """:func:`command` without its one-unpack fast path."""
    return codec.decode_command_general(data)[1:4]


def event(data: bytes) -> tuple[int, int, str, int, float, str]:
    """(step, category, kind, vehicle_id, value, detail) of a vehicle's WorldEvent, or :class:`Malformed`
    (the codec's decoder with the intake's tighter limits, a known category and a lower-case kind)."""
    _stamp, step, category, kind, vid, value, detail = codec.decode_event(data, MAX_KIND, MAX_DETAIL, MAX_EVENT_BYTES)
    if category not in CATEGORIES:
        raise Malformed(f"event: category {category} (known: 0..4)")
    if not _KIND.match(kind):
        raise Malformed(f"event: kind {show(kind, 40)} is not a lower-case name")
    return step, category, kind, vid, value, detail


def string(data: bytes, max_len: int = MAX_DISTURB_BYTES, what: str = "message") -> str:
    """The text of a std_msgs/String, at most ``max_len`` bytes, or :class:`Malformed`."""
    return codec.decode_string(data, max_len, what)


def disturbance(text: str, scenario: Scenario, j: int) -> Disturbance:
    """One ``/world/disturb`` request: a disturbance as the scenario's (``scenario.disturbance``),
    not in the past of step j, and physically bounded: ``|set_velocity| <= safety.max_speed``,
    ``|acceleration| * duration <= safety.max_speed``, ``duration <= simulation.duration``.
    Raises :class:`InputError` with one line (not cut: the caller cuts it)."""
    from platoon_ros.scenario import ScenarioError, disturbance

    raw = load_yaml(text, "disturbance", max_bytes=MAX_DISTURB_BYTES, max_depth=DISTURB_DEPTH, max_nodes=DISTURB_NODES)
    try:
        ev = disturbance(raw, scenario)
    except ScenarioError as err:
        raise InputError(str(err)) from None
    except (OverflowError, TypeError) as err:  # an integer too large for a float, say
        raise InputError(f"disturbance: {cut(str(err), 60)}") from None
    dt, max_speed = scenario.simulation.dt, scenario.safety.max_speed
    # (set_velocity within safety.max_speed: the scenario's own rule, checked above)
    if ev.acceleration is not None and ev.duration is not None:
        if not ev.duration <= scenario.simulation.duration:
            raise InputError(f"duration = {show(ev.duration)}: must be <= simulation.duration")
        if not abs(ev.acceleration) * ev.duration <= max_speed:
            raise InputError(
                f"acceleration = {show(ev.acceleration)} for {show(ev.duration)} s: "
                f"|a| * duration must be <= safety.max_speed = {max_speed:g} m/s"
            )
    start = round(ev.time / dt)
    if start < j:
        raise InputError(f"time = {show(ev.time)}: already past (the world is at t = {j * dt:g} s)")
    return ev


def max_acceleration(scenario: Scenario) -> float:
    """The largest |acceleration| a command may ask for: one that changes the speed by
    ``safety.max_speed`` within one step. Beyond it (or NaN, inf) a command is refused."""
    return scenario.safety.max_speed / scenario.simulation.dt


class Budget:
    """Per-sender token buckets of one input: each sender may send ``burst`` messages at once,
    refilled by ``per_step`` per world step begun and ``per_second`` per wall-clock second.
    At most ``max_senders`` are tracked apart; later ones share one bucket (so many writers
    cannot grow memory). :meth:`spend` says OK, REFUSED, or REPORT (refused, and the first
    refusal of that sender for ``window_s`` seconds: the caller reports a ``flood``).
    A sender the world knows (a bound vehicle's publisher, :meth:`reserve`) has its own bucket
    whatever the count of others: at N = 1000 the 745th vehicle used to share the one bucket of
    every unknown sender, and its honest commands were dropped as a flood."""

    OK, REFUSED, REPORT = 0, 1, 2
    OTHERS = b"*"

    def __init__(self, per_step: float, per_second: float, burst: float, window_s: float = 1.0, max_senders: int = 256):
        self.per_step, self.per_second, self.burst, self.window_s = per_step, per_second, burst, window_s
        self.max_senders = max_senders
        self._state: dict[bytes, list] = {}  # sender -> [tokens, steps, time, refused, last report]
        self._reserved: set[bytes] = set()  # known senders: not counted against max_senders

    def reserve(self, sender: bytes) -> None:
        """A known sender: a bucket of its own from now on (full, if it had none)."""
        if sender not in self._reserved:
            self._reserved.add(sender)
            self._state.setdefault(sender, [self.burst, 0, -math.inf, 0, -math.inf])

    def spend(self, sender: bytes, steps: int, now: float) -> int:
        st = self._state.get(sender)
        if st is None:
            if len(self._state) - len(self._reserved) >= self.max_senders:
                sender = self.OTHERS
                st = self._state.get(sender)
            if st is None:
                st = self._state[sender] = [self.burst, steps, now, 0, -math.inf]
        tokens = min(self.burst, st[0] + self.per_step * (steps - st[1]) + self.per_second * (now - st[2]))
        st[1], st[2] = steps, now
        if tokens >= 1.0:
            st[0] = tokens - 1.0
            return self.OK
        st[0] = tokens
        st[3] += 1
        if now - st[4] >= self.window_s:
            st[4] = now
            return self.REPORT
        return self.REFUSED

    def refused(self, sender: bytes) -> int:
        """Messages of ``sender`` refused so far (all late senders together under OTHERS)."""
        st = self._state.get(sender) or self._state.get(self.OTHERS)
        return 0 if st is None else st[3]

    def limits(self) -> str:
        return f"{self.burst:g} at once, then {self.per_step:g} per step + {self.per_second:g} per second"


def reported_once(seen: set, key: Any, cap: int = 1024) -> bool:
    """True the first time ``key`` is seen (at most ``cap`` keys are remembered; past that,
    nothing new is reported, so a sender with many identities cannot grow memory)."""
    if key in seen or len(seen) >= cap:
        return False
    seen.add(key)
    return True
