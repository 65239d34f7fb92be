"""What a controller is: its parameters, the broadcasts it reads, and one acceleration function.

A controller is defined once and used as it is by the in-process engine (arrays over
(runs, vehicles)), by the vehicle node (a batch of one: plain Python floats) and by the
stability analysis. Its :meth:`Controller.acceleration` may use only arithmetic operators and
the functions of the :class:`Observation` it is given (``obs.V``, ``obs.ops``: maximum, minimum,
sqrt, exp, where, power), so the same code runs on numpy arrays and on floats, with the same bits.

Vehicle i's neighbours, as a controller names them (vehicles numbered 1..N from the back):

- ``predecessor``: vehicle i + 1 (the ring leader's is vehicle 1, at x_1 + L);
- ``leader``: vehicle N, the platoon leader;
- ``second_ahead``: vehicle i + 2 (on the ring wrapping to 1 + L and 2 + L; on the open road
  vehicle N - 1 has one vehicle ahead and sees x_N + (x_N - x_{N-1}) there, moving at v_N).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar, Protocol

SOURCES = ("predecessor", "leader", "second_ahead")


def sender_of(source: str, ring: bool, vehicle_id: int, count: int) -> int:
    """The vehicle whose broadcast is ``vehicle_id``'s ``source`` neighbour (as the module doc says):
    i + 1, N or i + 2, wrapping on the ring (the ring leader's leader is vehicle 1); on the open
    road vehicle N - 1's second ahead is N."""
    if source == "leader":
        return 1 if vehicle_id == count else count
    k = vehicle_id + (1 if source == "predecessor" else 2)
    if k > count:
        k = k - count if ring else count
    return k


# What a broadcast describing step s carries: x_s, v_s, the acceleration applied from s - 1 to s
# and the command the sender's controller gave at s - 1 (they differ under actuator lag).
FIELDS = ("position", "velocity", "acceleration", "command")


@dataclass(frozen=True)
class Param:
    """One parameter: its default, the closed range it may take, its unit and a one-line doc."""

    name: str
    default: float
    low: float = -math.inf
    high: float = math.inf
    unit: str = ""
    doc: str = ""
    low_open: bool = False  # the range excludes ``low`` (a time headway > 0, say)

    def check(self, value: Any) -> str | None:
        """Why ``value`` is not allowed, or None."""
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            return "must be a finite number"
        if value < self.low or (self.low_open and value == self.low) or value > self.high:
            lo = "(" if self.low_open else "["
            return f"must be in {lo}{self.low:g}, {self.high:g}]"
        return None


@dataclass(frozen=True)
class Input:
    """A broadcast the law reads: whose (one of ``SOURCES``) and which fields (of ``FIELDS``)."""

    source: str
    fields: tuple[str, ...] = ("position",)

    def __post_init__(self) -> None:
        if self.source not in SOURCES:
            raise ValueError(f"input source {self.source!r}: must be one of {', '.join(SOURCES)}")
        bad = [f for f in self.fields if f not in FIELDS]
        if bad or not self.fields:
            raise ValueError(f"input fields {self.fields!r}: must be some of {', '.join(FIELDS)}")


class Broadcast(Protocol):
    """The delivered state of one neighbour: what its last held message said."""

    position: Any
    velocity: Any
    acceleration: Any


@dataclass
class Neighbour:
    """One neighbour's delivered fields (arrays, or floats for a batch of one)."""

    position: Any = None
    velocity: Any = None
    acceleration: Any = None
    command: Any = None


class Ops(Protocol):
    def maximum(self, a: Any, b: Any) -> Any: ...
    def minimum(self, a: Any, b: Any) -> Any: ...
    def sqrt(self, a: Any) -> Any: ...
    def exp(self, a: Any) -> Any: ...

    # where(c, a, b): numpy's where is overloaded (its one-argument form returns indices), so the
    # protocol asks for a callable attribute rather than a method signature no overload matches alone
    @property
    def where(self) -> Callable[..., Any]: ...

    def power(self, a: Any, b: Any) -> Any: ...


@dataclass
class Observation:
    """What one batch of vehicles knows at one step.

    ``position``, ``velocity``: the vehicles' own (true) state; ``acceleration``, ``command``:
    their own applied acceleration and command of the step before (0 at step 0);
    ``predecessor``, ``leader``, ``second_ahead``: the neighbours' broadcasts as delivered
    (only the declared fields are filled); ``vehicles_to_leader``: N - i; ``V``: the optimal
    velocity function; ``memory``: the controller's own state from the step before (its
    ``memory`` names, 0.0 at step 0). ``V(h)`` may reuse ``h``'s memory (pass it a fresh
    expression, never an input array).
    """

    position: Any
    velocity: Any
    vehicles_to_leader: Any
    V: Any
    ops: Ops
    dt: float
    vehicle_length: float
    predecessor: Neighbour = field(default_factory=Neighbour)
    leader: Neighbour = field(default_factory=Neighbour)
    second_ahead: Neighbour = field(default_factory=Neighbour)
    acceleration: Any = 0.0
    command: Any = 0.0
    memory: dict[str, Any] = field(default_factory=dict)

    # The gaps a law most often needs, head to head (the engine computes them without copies).
    def headway(self) -> Any:
        """x_{i+1} - x_i, a fresh value (``V`` may consume it)."""
        return self.predecessor.position - self.position

    def leader_gap(self) -> Any:
        """x_N - x_i, a fresh value."""
        return self.leader.position - self.position

    def second_gap(self) -> Any:
        """x_{i+2} - x_i, a fresh value."""
        return self.second_ahead.position - self.position


Params = Mapping[str, Any]


class Controller:
    """A control law. Subclasses set the class attributes and define :meth:`acceleration`.

    ``name``: what ``model.type`` names; ``summary``: its formula in one line; ``source``: where
    it comes from; ``params``: its parameters; ``inputs``: the broadcasts it reads; ``memory``:
    the names of the state it carries from step to step (a filter, say): then
    :meth:`acceleration` returns ``(command, {name: new value})`` instead of the command alone;
    ``fallback_when``: the links (of ``SOURCES``) whose stale broadcast switches a follower to
    :meth:`fallback` (``model/degradation.py``).
    """

    name: ClassVar[str]
    summary: ClassVar[str] = ""
    source: ClassVar[str] = ""
    params: ClassVar[tuple[Param, ...]] = ()
    inputs: ClassVar[tuple[Input, ...]] = ()
    memory: ClassVar[tuple[str, ...]] = ()
    fallback_when: ClassVar[tuple[str, ...]] = ("leader",)

    def acceleration(self, k: Params, obs: Observation) -> Any:
        """The commanded acceleration (m/s^2) of every vehicle of ``obs``; ``k`` maps each
        parameter name to a float or an array broadcasting against the observation."""
        raise NotImplementedError

    @classmethod
    def check(cls, k: Params) -> str | None:
        """Why this combination of parameters is not allowed (each already in its range), or None."""
        return None

    def ring_closure(self, k: Params) -> tuple[Controller, dict[str, Any]]:
        """The law (and its parameters) by which the ring leader follows vehicle 1.

        The ring leader sees vehicle 1 (at x_1 + L) as its predecessor and as its leader, vehicle 2
        (at x_2 + L) as its second vehicle ahead, and N - i = 1. Default: the controller itself
        with the same parameters (P-OVM then is OVM with a). Return the controller itself with
        other parameters (T-OVM: a + b, 0), or another controller."""
        return self, dict(k)

    def fallback(self, k: Params) -> tuple[Controller, dict[str, Any]] | None:
        """The law a follower runs while a broadcast of ``fallback_when`` is stale (None: none; it
        then keeps using the held messages, however old)."""
        return None

    # --- derived facts --------------------------------------------------------------------
    @classmethod
    def defaults(cls) -> dict[str, float]:
        return {p.name: p.default for p in cls.params}

    @classmethod
    def reads(cls, source: str) -> tuple[str, ...]:
        """The fields read from ``source`` (empty if none)."""
        return next((i.fields for i in cls.inputs if i.source == source), ())

    @classmethod
    def describe(cls) -> dict[str, Any]:
        """Everything ``platoon controllers --json`` prints about this controller."""
        return {
            "name": cls.name,
            "summary": cls.summary,
            "source": cls.source,
            "params": [
                {
                    "name": p.name,
                    "default": p.default,
                    "low": _finite(p.low),
                    "high": _finite(p.high),
                    "low_open": p.low_open,
                    "unit": p.unit,
                    "doc": p.doc,
                }
                for p in cls.params
            ],
            "inputs": [{"source": i.source, "fields": list(i.fields)} for i in cls.inputs],
            "memory": list(cls.memory),
            "fallback_when": list(cls.fallback_when),
        }


def _finite(x: float) -> float | None:
    return x if math.isfinite(x) else None
