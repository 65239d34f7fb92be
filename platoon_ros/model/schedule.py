"""The law active at step k: the one definition of a vehicle's controller schedule.

``vehicles.overrides`` entries with a ``from_time`` (``spec.Switch``) switch their vehicles to another
controller from ``from_step``, the first step at or after ``from_time``. At step k vehicle i runs
the entry of largest ``from_step <= k`` that names it (its ``vehicles.overrides`` configuration
from step 0, else the scenario's ``model``, before the first). The command of step k is the new
law's: its memory (a CACC's filter) starts at 0 there. Its dynamics do not change. Degradation
(``fallback_when``) applies to the active law.

The engine evaluates one :class:`~platoon_ros.model.fleet.Fleet` per segment between switch
steps (``model.fleet_schedule``); the vehicle node asks :func:`law_of`'s step form
(``model.vehicle.law_of(p, i, step=k)``); both get the configuration from :func:`platoon_at`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace

from platoon_ros.model.platoon import Platoon
from platoon_ros.model.spec import Dynamics, Override, Scenario, Vehicles

INFO = 4  # platoon_msgs/WorldEvent's INFO category (ros.interface.EventCategory)

Law = tuple[str, Mapping[str, float]]


def switch_steps(p: Platoon) -> tuple[int, ...]:
    """The distinct steps (> 0) at which some vehicle switches, in order."""
    return tuple(sorted({step for step, *_ in p.switches or ()}))


def overrides_at(p: Platoon, k: int) -> dict[int, Law]:
    """vehicle id -> (controller, parameters) of every vehicle not on the scenario's model at step k."""
    out = dict(p.overrides or {})
    for step, vid, name, params in p.switches or ():
        if step <= k:
            out[vid] = (name, params)
    return out


def platoon_at(p: Platoon, k: int) -> Platoon:
    """The platoon as it drives at step k: its overrides then, and no switches left."""
    if not p.switches:
        return p
    return replace(p, overrides=overrides_at(p, k) or None, switches=None)


def segments(p: Platoon) -> list[tuple[int, Platoon]]:
    """(first step, configuration) of each stretch of steps with one configuration, in order."""
    return [(k, platoon_at(p, k)) for k in (0, *switch_steps(p))]


def switching_at(p: Platoon, k: int) -> list[int]:
    """The vehicles that switch at step k (their new law's memory starts at 0 there)."""
    return sorted({vid for step, vid, *_ in p.switches or () if step == k})


def law_name(p: Platoon, vid: int, k: int) -> str:
    """The name of the controller vehicle ``vid`` is configured with at step k."""
    own = overrides_at(p, k).get(vid)
    return p.model if own is None else own[0]


def events(p: Platoon) -> list[tuple[int, int, str, int, float, str]]:
    """A ``controller_switched`` event per switching vehicle, as (step, INFO, kind, vehicle, time of
    the step (s), detail): what the world node and the engine's bag record on ``/world/events``."""
    out = []
    for k in switch_steps(p):
        for vid in switching_at(p, k):
            old, new = law_name(p, vid, k - 1), law_name(p, vid, k)
            t = k * p.dt
            detail = f"vehicle {vid} switches from {old} to {new} at step {k} (t = {t:g} s)"
            out.append((k, INFO, "controller_switched", vid, t, detail))
    return out


def after_last_switch(s: Scenario) -> Scenario:
    """``s`` as it drives after its last switch, without switches (what the linear analysis
    analyses): each switched vehicle an override of its own, with the dynamics it had."""
    if not s.vehicles.switches:
        return s
    dynamics: dict[int, Dynamics] = {}
    laws = {}
    for o in s.vehicles.overrides:
        for vid in o.ids:
            dynamics[vid], laws[vid] = o.dynamics, o.model
    for w in s.vehicles.switches:  # in order of from_step: the last one wins
        for vid in w.ids:
            laws[vid] = w.model
    overrides = tuple(Override((vid,), laws[vid], dynamics.get(vid, s.dynamics)) for vid in sorted(laws))
    return replace(s, vehicles=Vehicles(s.vehicles.count, s.vehicles.length, overrides))


def last_switch_note(s: Scenario) -> str | None:
    """One line saying which configuration a linear analysis of ``s`` describes, or None without switches."""
    if not s.vehicles.switches:
        return None
    last = s.vehicles.switches[-1]
    t = last.from_step * s.simulation.dt
    return f"the configuration after the last controller switch (step {last.from_step}, t = {t:g} s)"
