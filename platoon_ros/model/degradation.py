"""Degradation: which follower runs its controller's ``fallback``, at which slot, and why.

A controller declares the law it falls back to (:meth:`Controller.fallback`) and the links whose
staleness switches it there (:attr:`Controller.fallback_when`: ``predecessor``, ``leader``,
``second_ahead``). Follower i runs the fallback at slot j while the message it holds from any of
those senders is stale: older than that sender's link delay + jitter + ``safety.stale_after``
(``ReceiverLimits.max_age``), the rule the receivers apply. It returns to its own law at the first
slot with every such message fresh. The ring leader runs its ring closure and the open-road
leader its profile: neither degrades. A law without a fallback keeps using the held (stale) message.

:class:`Degradation` works this out in advance for the engine (from the fault plan's held stamps);
:class:`FallbackWatch` decides the same thing step by step in a vehicle node, from the stamps its
receivers hold. Both compare ``now - stamp > max_age + 1e-9`` on the same floats.
"""

from __future__ import annotations

import math

import numpy as np

from platoon_ros.model import controllers
from platoon_ros.model.controllers.base import Controller, sender_of
from platoon_ros.model.faults import _EPS, LEADER_LAWS, REACTION, FaultPlan, ReceiverLimits, state_change
from platoon_ros.model.spec import Scenario


def triggers(law: Controller, ring: bool, vehicle_id: int, count: int) -> tuple[int, ...]:
    """The senders whose stale broadcast switches ``vehicle_id`` (running ``law``) to its fallback;
    empty for a law without one, the ring leader and the open-road leader."""
    if vehicle_id == count or law.fallback(law.defaults()) is None:
        return ()
    out: list[int] = []
    for source in law.fallback_when:
        k = sender_of(source, ring, vehicle_id, count)
        if k not in out:
            out.append(k)
    return tuple(out)


class Degradation:
    """``mask``: (steps + 1, N) bool, the followers that run their fallback at each slot;
    ``laws``: vehicle id -> its controller; ``senders``: vehicle id -> its trigger senders."""

    def __init__(self, scenario: Scenario, plan: FaultPlan):
        from platoon_ros.model.platoon import laws_of

        n, steps, dt = plan.count, plan.steps, plan.dt
        ring = scenario.road.ring
        self.plan = plan
        self.laws = {vid: controllers.get(name) for vid, (name, _k) in laws_of(scenario).items()}
        self.senders = {vid: triggers(law, ring, vid, n) for vid, law in self.laws.items()}
        now = np.arange(steps + 1) * dt
        self.age = {k: now - plan.held_stamps(k) for k in sorted({k for ks in self.senders.values() for k in ks})}
        stale = {k: age > plan.limits[k].max_age + _EPS for k, age in self.age.items()}
        self.mask: np.ndarray | None = None  # (nothing allocated when no follower ever degrades)
        if any(s.any() for s in stale.values()):
            self.mask = np.zeros((steps + 1, n), dtype=bool)
            for vid, ks in self.senders.items():
                for k in ks:
                    self.mask[:, vid - 1] |= stale[k]
            self.any = np.asarray(self.mask.any(axis=1))

    def at(self, j: int) -> np.ndarray | None:
        """(N,) the vehicles degraded at slot j, or None when none is."""
        return None if self.mask is None or not self.any[j] else self.mask[j]

    def events(self) -> list[tuple[int, int, str, int, float, str]]:
        """'degraded' / 'recovered' of each vehicle whose law is not a leader law (those are
        reported once for all followers, as vehicle 0, by ``FaultPlan.timeline``), as
        (step, REACTION, kind, vehicle, age of the stalest trigger message, detail)."""
        out: list[tuple[int, int, str, int, float, str]] = []
        if self.mask is None:
            return out
        for vid, ks in self.senders.items():
            law = self.laws[vid]
            if not ks or law.name in LEADER_LAWS:
                continue
            col = self.mask[:, vid - 1]
            runs = law.fallback(law.defaults())
            assert runs is not None  # a follower with trigger senders has a fallback (triggers())
            fallback = runs[0].name
            for j in np.flatnonzero(np.diff(np.concatenate(([False], col)))):
                j = int(j)
                k = max(ks, key=lambda s: self.age[s][j])
                age = float(self.age[k][j])
                if col[j]:
                    what = f"vehicle {vid}: vehicle {k}'s message {age:.3g} s old"
                    detail = f"{what}, falls back from {law.name} to {fallback}"
                    out.append((j, REACTION, "degraded", vid, age, detail))
                else:
                    out.append(
                        (j, REACTION, "recovered", vid, age, f"vehicle {vid}: fresh messages, back to {law.name}")
                    )
        return out


class FallbackWatch:
    """One vehicle node's degradation, step by step: ``update(now, stamps)`` with the stamp of the
    message held from each trigger sender (None: nothing held) returns 'degraded' or 'recovered'
    when the state changes, else None; ``law`` is the name of the law to run now."""

    def __init__(self, law: Controller, fallback: str, limits: dict[int, ReceiverLimits]):
        self.own, self.fallback, self.limits = law.name, fallback, limits
        self.degraded = False
        self.stalest: tuple[int, float] = (0, 0.0)  # (sender, age) of the stalest message at the last update

    def update(self, now: float, stamps: dict[int, float | None]) -> str | None:
        ages = {k: math.inf if s is None else now - s for k, s in stamps.items()}
        stale = any(age > self.limits[k].max_age + _EPS for k, age in ages.items())
        self.stalest = max(ages.items(), key=lambda kv: kv[1])
        change, self.degraded = state_change(self.degraded, stale), stale
        return change

    @property
    def law(self) -> str:
        return self.fallback if self.degraded else self.own
