"""The communication channel between vehicles, as a deterministic plan.

Impairments are set per sender, because a broadcast is one transmission: one link
carries the leader's broadcasts (``network.leader``), another every other vehicle's
(``network.predecessor``). Each link has a constant delay, a jitter (extra delay drawn
uniformly from [0, jitter] per message) and a loss probability (Bernoulli per message),
drawn from the scenario's seed, so that the same seed gives the same run.

In lockstep the channel works in whole steps. Sender k's message of step s arrives at
slot s + round((delay + u_s jitter) / dt). At slot j a receiver holds the newest stamp
that has arrived by then. Before any real message has arrived the channel carries the
state the platoon had while cruising before t = 0: sender k's step-0 state extrapolated
back at constant velocity, as if virtual messages of steps s < 0 had arrived at s + d.
``source[k-1, j]`` is the step whose state the channel delivers from sender k at slot j
(negative for those virtual pre-start states). The in-process engine and the world node
both deliver from the same plan, which is what makes them equal.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

# Salts that keep the leader link's and the other links' random streams apart.
_JITTER_SALT = 101
_LOSS_SALT = 202


@dataclass(frozen=True)
class LinkImpairment:
    """Delay and jitter in seconds; loss is a probability in [0, 1)."""

    delay: float = 0.0
    jitter: float = 0.0
    loss: float = 0.0

    def delay_steps(self, dt: float) -> int:
        return int(round(self.delay / dt))

    @property
    def ideal(self) -> bool:
        return self.delay == 0.0 and self.jitter == 0.0 and self.loss == 0.0


class ChannelPlan:
    """Which described step of each sender the channel delivers at every slot 0..steps."""

    def __init__(
        self,
        count: int,
        steps: int,
        dt: float,
        leader: LinkImpairment,
        predecessor: LinkImpairment,
        seed: int,
        leader_id: int | None = None,
    ):
        self.count = count
        self.steps = steps
        self.dt = dt
        self.leader_id = count if leader_id is None else leader_id
        self.links = {k: (leader if k == self.leader_id else predecessor) for k in range(1, count + 1)}
        self.source = np.empty((count, steps + 1), dtype=np.int64)
        self.lost = np.zeros((count, steps + 1), dtype=bool)
        self.arrival = np.empty((count, steps + 1), dtype=np.int64)
        slots = np.arange(steps + 1)
        for k in range(1, count + 1):
            link = self.links[k]
            d = link.delay_steps(dt)
            if link.jitter == 0.0 and link.loss == 0.0:
                # every message arrives d slots later (u * 0 jitter adds 0.0; u < 0 loses none): the
                # newest held is s - d, before which the virtual pre-start messages are s - d too
                self.arrival[k - 1] = slots + int(np.rint(link.delay / dt))
                self.source[k - 1] = slots - d
                continue
            if link.jitter == 0.0:
                arrival = slots + int(np.rint(link.delay / dt))
            else:
                jitter_u = np.random.default_rng([seed, _JITTER_SALT, k]).random(steps + 1)
                arrival = slots + np.rint((link.delay + jitter_u * link.jitter) / dt).astype(np.int64)
            if link.loss == 0.0:
                lost = np.zeros(steps + 1, dtype=bool)
            else:
                lost = np.random.default_rng([seed, _LOSS_SALT, k]).random(steps + 1) < link.loss
            newest = np.full(steps + 1, np.iinfo(np.int64).min, dtype=np.int64)
            ok = ~lost & (arrival <= steps)
            np.maximum.at(newest, arrival[ok], slots[ok])
            newest = np.maximum.accumulate(newest)
            virtual = np.minimum(-1, slots - d)
            self.source[k - 1] = np.maximum(newest, virtual)
            self.lost[k - 1] = lost
            self.arrival[k - 1] = arrival

    @property
    def ideal(self) -> bool:
        return all(link.ideal for link in self.links.values())

    def delivered(
        self, k: int, j: int, position_history: Any, velocity_history: Any, acceleration_history: Any
    ) -> tuple[int, Any, Any, Any]:
        """(described step, position, velocity, acceleration) of sender k at slot j.

        Histories are indexable by step and by vehicle (``history[step][k-1]``).
        """
        s = int(self.source[k - 1, j])
        if s >= 0:
            return s, position_history[s][k - 1], velocity_history[s][k - 1], acceleration_history[s][k - 1]
        x0 = position_history[0][k - 1]
        v0 = velocity_history[0][k - 1]
        return s, x0 + v0 * s * self.dt, v0, 0.0

    def delivered_positions(self, j: int, position_history: np.ndarray, velocity_history: np.ndarray) -> np.ndarray:
        """Positions of every sender as delivered at slot j, shape (runs, count).

        Histories have shape (steps + 1, runs, count); only steps <= j are read.
        """
        s = self.source[:, j]
        idx = np.arange(self.count)
        real = position_history[np.maximum(s, 0), :, idx].T
        extrapolated = position_history[0][:, idx] + velocity_history[0][:, idx] * (s * self.dt)
        return np.where(s >= 0, real, extrapolated)


def stamp_step(source_step: int) -> int:
    """The stamp a delivered message carries, in steps: its described moment, clamped to 0."""
    return max(int(source_step), 0)
