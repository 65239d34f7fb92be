"""One vehicle's command from its own state and the broadcasts it holds: a batch of one.

This is what a vehicle node runs each step. It evaluates the very controller the in-process
engine evaluates over arrays (``model.fleet``), on Python floats with V's ``scalar`` form (pure
float arithmetic, the same operations in the same order, so the same bits as numpy's path;
about 1 us a command instead of about 5 us).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from platoon_ros.model import controllers, integrator, schedule
from platoon_ros.model.controllers.base import Controller, Neighbour, Observation, sender_of
from platoon_ros.model.platoon import Platoon


class _FloatOps:
    maximum = staticmethod(max)
    minimum = staticmethod(min)
    sqrt = staticmethod(math.sqrt)  # correctly rounded in both

    @staticmethod
    def exp(a: Any) -> Any:
        # numpy's (SIMD) exp, not math.exp: they differ in the last bit for about one value in twenty
        return float(np.exp(a))

    @staticmethod
    def where(c: Any, a: Any, b: Any) -> Any:
        return a if c else b

    @staticmethod
    def power(a: Any, b: Any) -> Any:
        # numpy's (SIMD) pow, not math.pow: they differ in the last bit for about one value in twenty
        return float(np.power(a, b))


FLOAT_OPS = _FloatOps()


def params_of(p: Platoon, law: Controller) -> dict[str, float]:
    """The scenario's parameters that ``law`` declares."""
    given = p.params if p.params is not None else {"a": p.a, "b": p.b}
    return {prm.name: given.get(prm.name, prm.default) for prm in law.params}


def law_of(
    p: Platoon, vehicle_id: int, model: str | None = None, step: int | None = None
) -> tuple[Controller, dict[str, float]]:
    """The controller (and parameters) vehicle ``vehicle_id`` runs: the scenario's, its fallback when
    ``model`` names another law (a degraded follower), or the ring closure for the ring leader;
    at ``step`` as ``model.schedule`` says (None: the configuration at step 0)."""
    if p.switches:
        p = schedule.platoon_at(p, 0 if step is None else step)
    own = (p.overrides or {}).get(vehicle_id)
    if own is not None:  # vehicles.overrides: a controller of its own
        law = controllers.get(own[0])
        k: dict[str, Any] = dict(own[1])
    else:
        law = controllers.get(p.model)
        k = params_of(p, law)
    if vehicle_id == p.count and p.ring:
        return law.ring_closure(k)
    if model is not None and model != law.name:
        fallback = law.fallback(k)
        if fallback is not None and fallback[0].name == model:
            return fallback
        other = controllers.get(model)
        return other, params_of(p, other)
    return law, k


def senders_of(law: Controller, road: str, vehicle_id: int, count: int) -> tuple[int, ...]:
    """The vehicles whose broadcasts ``vehicle_id`` needs to run ``law``, in the order it reads them.

    Followers: predecessor i + 1, leader N, second ahead i + 2 (wrapping on the ring; on the open
    road vehicle N - 1 extrapolates from N). The ring leader reads vehicle 1 as its predecessor and
    leader, vehicle 2 as its second ahead; the open-road leader is prescribed and reads nobody.
    """
    ring = road == "ring"
    if vehicle_id == count and not ring:
        return ()
    out: list[int] = []
    for inp in law.inputs:
        k = sender_of(inp.source, ring, vehicle_id, count)
        if k not in out:
            out.append(k)
    return tuple(out)


def inputs_of(p: Platoon, road: str, vehicle_id: int) -> tuple[int, ...]:
    """:func:`senders_of` for the law ``vehicle_id`` runs in the scenario ``p``: of every law its
    schedule gives it (``model.schedule``), so it holds each from the start."""
    out: list[int] = []
    for k, _ in schedule.segments(p):
        for sender in senders_of(law_of(p, vehicle_id, step=k)[0], road, vehicle_id, p.count):
            if sender not in out:
                out.append(sender)
    return tuple(out)


def command(
    p: Platoon,
    vehicle_id: int,
    step: int,
    position: float,
    velocity: float,
    inputs: Mapping[int, Any],
    model: str | None = None,
    acceleration: float = 0.0,
    last_command: float = 0.0,
    memory: dict[str, float] | None = None,
) -> float:
    """Acceleration of ``vehicle_id`` at ``step``; ``inputs`` maps sender id -> the held broadcast
    (with ``position``, ``velocity``, ``acceleration``) or just its position.

    ``model`` names the law to run when it is not the scenario's (a follower degraded to its
    controller's fallback, "ovm" for P-OVM and T-OVM). ``acceleration``, ``last_command``: the
    vehicle's own of the step before; ``memory``: the law's state, updated in place.
    """
    plan = CommandPlan(p, vehicle_id, model, step)
    return plan(step, position, velocity, inputs, acceleration, last_command, memory)


class CommandPlan:
    """:func:`command` for one vehicle and one law, with everything that does not change from step
    to step looked up once (the law, its parameters, which sender fills which neighbour and how its
    position shifts): a vehicle node keeps one per law it may run and calls it every step.

    The observation is built with the same values in the same order as :func:`command` always
    did, so the bits are the same (the controller is the engine's, on floats)."""

    def __init__(self, p: Platoon, vehicle_id: int, model: str | None = None, step: int | None = None):
        n = p.count
        self.p = p
        self.leader_track = vehicle_id == n and not p.ring  # the open-road leader: the prescribed sinusoid
        if self.leader_track:
            return
        law, k = law_of(p, vehicle_id, model, step)  # at `step` of its schedule (model.schedule)
        self.law, self.k = law, k
        self.to_leader = 1 if vehicle_id == n else n - vehicle_id  # the ring leader's leader is vehicle 1
        self.memory = tuple(law.memory)
        # One observation, refilled every call: a law reads it and returns fresh values (never keeps it).
        obs = self.obs = Observation(
            position=0.0,
            velocity=0.0,
            vehicles_to_leader=self.to_leader,
            V=p.V.scalar,
            ops=FLOAT_OPS,
            dt=p.dt,
            vehicle_length=p.vehicle_length,
        )
        links = []
        for inp in law.inputs:
            sender, shift = _link(p, vehicle_id, inp.source)
            others = tuple(f for f in inp.fields if f != "position")
            links.append((getattr(obs, inp.source), sender, shift, "position" in inp.fields, others))
        # (the observation's neighbour, sender, shift, whether it reads the position, its other fields)
        self.links = tuple(links)

    def __call__(
        self,
        step: int,
        position: float,
        velocity: float,
        inputs: Mapping[int, Any],
        acceleration: float = 0.0,
        last_command: float = 0.0,
        memory: dict[str, float] | None = None,
    ) -> float:
        p = self.p
        if self.leader_track:
            ld = p.leader
            assert ld.v0 is not None and ld.amplitude is not None and ld.period is not None  # validated: a sinusoid
            v_next = integrator.sinusoid_leader_velocity(step + 1, p.dt, ld.v0, ld.amplitude, ld.period)
            return float((v_next - velocity) / p.dt)
        obs = self.obs
        obs.position, obs.velocity, obs.acceleration, obs.command = position, velocity, acceleration, last_command
        for nb, k, shift, reads_position, others in self.links:
            held = inputs[k]  # a held broadcast, or a bare position
            if reads_position:
                value = getattr(held, "position", held)
                nb.position = value if shift is None else _shifted(value, shift, position)
            for f in others:
                setattr(nb, f, getattr(held, f, held))
        law = self.law
        if not self.memory:
            return float(law.acceleration(self.k, obs))
        state = memory if memory is not None else {}
        obs.memory = {m: state.get(m, 0.0) for m in self.memory}
        u, new = law.acceleration(self.k, obs)
        state.update((m, float(new[m])) for m in self.memory)
        return float(u)


def _link(p: Platoon, i: int, source: str) -> tuple[int, float | str | None]:
    """(sender, shift) of vehicle i's ``source`` neighbour as the engine's Fleet builds it: the shift
    is a ring's length to add, "extrapolate" (open road: vehicle N-1 sees x_N + (x_N - x_{N-1}))
    or None."""
    n = p.count
    if source == "leader":
        return (1, p.ring_length) if i == n else (n, None)  # (the ring leader's is vehicle 1)
    k = i + 1 if source == "predecessor" else i + 2
    if k > n:
        return (k - n, p.ring_length) if p.ring else (n, "extrapolate")
    return k, None


def _shifted(value: float, shift: float | str | None, position: float) -> float:
    """A delivered position as vehicle i sees it (``_link``'s shift; ``position``: its own)."""
    if shift == "extrapolate":  # open road: vehicle N-1 sees x_N + (x_N - x_{N-1})
        return 2.0 * value - position
    if isinstance(shift, float):
        return value + shift
    return value


def _neighbour(
    p: Platoon, i: int, source: str, fields: tuple[str, ...], position: float, inputs: Mapping[int, Any]
) -> Neighbour:
    """The ``source`` neighbour of vehicle i as the engine's Fleet builds it, from the held broadcasts
    (``sumo/sensed.py`` builds an observation of its own with it)."""
    k, shift = _link(p, i, source)
    held = inputs[k]
    bare = not hasattr(held, "position")  # (a bare position)
    got: dict[str, float] = {}
    for f in fields:
        value = held if bare else getattr(held, f)
        got[f] = _shifted(value, shift, position) if f == "position" else value
    return Neighbour(**got)
