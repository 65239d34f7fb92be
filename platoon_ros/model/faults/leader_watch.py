"""The degradation watch: a leader-law follower falls back to OVM while its leader's messages are stale."""

from __future__ import annotations

from platoon_ros.model.faults.kinds import _EPS, FALLBACK_LAW, LEADER_LAWS


def state_change(degraded: bool, stale: bool) -> str | None:
    """A watch's event when its state goes from ``degraded`` to ``stale``: 'degraded', 'recovered' or None."""
    if stale == degraded:
        return None
    return "degraded" if stale else "recovered"


def fallback_law(model: str, has_predecessor: bool) -> str:
    """The law a follower runs while its leader's messages are stale: OVM where it has a predecessor."""
    return FALLBACK_LAW if model in LEADER_LAWS and has_predecessor else model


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
        change, self.degraded = state_change(self.degraded, stale), stale
        return change

    @property
    def law(self) -> str:
        return fallback_law(self.model, self.has_predecessor) if self.degraded else self.model
