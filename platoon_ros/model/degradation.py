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
from platoon_ros.model.faults import _EPS, LEADER_LAWS, REACTION, FaultPlan, ReceiverLimits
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
        from platoon_ros.model import schedule
        from platoon_ros.model.platoon import Platoon

        n, steps, dt = plan.count, plan.steps, plan.dt
        ring = scenario.road.ring
        self.plan = plan
        p = Platoon.from_scenario(scenario)
        # (first step, end, switching vehicles, vehicle id -> its law, vehicle id -> its trigger senders)
        # per segment of the controller schedule: degradation applies to the law active then
        starts = [k for k, _ in schedule.segments(p)]
        self.segments: list[tuple[int, int, set[int], dict[int, Controller], dict[int, tuple[int, ...]]]] = []
        for k, end in zip(starts, [*starts[1:], steps + 1]):
            laws = {vid: controllers.get(schedule.law_name(p, vid, k)) for vid in range(1, n + 1)}
            senders = {vid: triggers(law, ring, vid, n) for vid, law in laws.items()}
            self.segments.append((k, end, set(schedule.switching_at(p, k)), laws, senders))
        self.laws, self.senders = self.segments[0][3], self.segments[0][4]  # at step 0
        now = np.arange(steps + 1) * dt
        every = {k for seg in self.segments for ks in seg[4].values() for k in ks}
        self.age = {k: now - plan.held_stamps(k) for k in sorted(every)}
        stale = {k: age > plan.limits[k].max_age + _EPS for k, age in self.age.items()}
        self.mask: np.ndarray | None = None  # (nothing allocated when no follower ever degrades)
        if any(s.any() for s in stale.values()):
            self.mask = np.zeros((steps + 1, n), dtype=bool)
            for first, end, _, _, senders in self.segments:
                for vid, ks in senders.items():
                    for k in ks:
                        self.mask[first:end, vid - 1] |= stale[k][first:end]
            self.any = np.asarray(self.mask.any(axis=1))

    def at(self, j: int) -> np.ndarray | None:
        """(N,) the vehicles degraded at slot j, or None when none is."""
        return None if self.mask is None or not self.any[j] else self.mask[j]

    def events(self) -> list[tuple[int, int, str, int, float, str]]:
        """'degraded' / 'recovered' of each vehicle whose law is not a leader law of the fault plan
        (those are reported once for all followers, as vehicle 0, by ``FaultPlan.timeline``; a
        leader law a vehicle switches to later is reported per vehicle here), as
        (step, REACTION, kind, vehicle, age of the stalest trigger message, detail)."""
        out: list[tuple[int, int, str, int, float, str]] = []
        if self.mask is None:
            return out
        for first, end, switching, laws, senders in self.segments:
            for vid, ks in senders.items():
                law = laws[vid]
                if not ks or (law.name in LEADER_LAWS and self.plan.model in LEADER_LAWS):
                    continue  # (a leader law from step 0: the fault plan reports it, as vehicle 0)
                col = self.mask[first:end, vid - 1]
                # a vehicle that switches law here watches afresh, as a vehicle node's new FallbackWatch
                before = bool(self.mask[first - 1, vid - 1]) if first and vid not in switching else False
                out += self._changes(vid, law, ks, first, col, before)
        return out

    def _changes(
        self, vid: int, law: Controller, ks: tuple[int, ...], first: int, col: np.ndarray, before: bool
    ) -> list[tuple[int, int, str, int, float, str]]:
        out: list[tuple[int, int, str, int, float, str]] = []
        runs = law.fallback(law.defaults())
        assert runs is not None  # a follower with trigger senders has a fallback (triggers())
        fallback = runs[0].name
        for i in np.flatnonzero(np.diff(np.concatenate(([before], col)))):
            j = first + int(i)
            k = max(ks, key=lambda s: self.age[s][j])
            age = float(self.age[k][j])
            if col[i]:
                what = f"vehicle {vid}: vehicle {k}'s message {age:.3g} s old"
                out.append((j, REACTION, "degraded", vid, age, f"{what}, falls back from {law.name} to {fallback}"))
            else:
                out.append((j, REACTION, "recovered", vid, age, f"vehicle {vid}: fresh messages, back to {law.name}"))
        return out


def state_change(degraded: bool, stale: bool) -> str | None:
    """A watch's event when its state goes from ``degraded`` to ``stale``: 'degraded', 'recovered' or None."""
    if stale == degraded:
        return None
    return "degraded" if stale else "recovered"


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
