"""Command collection: the commands of step j, waited for in lockstep or taken until the
wall-clock deadline in realtime, into the kernel's command row."""

from __future__ import annotations

import time

from platoon_ros.ros.interface import INFO, REACTION
from platoon_ros.ros.runtime import POLL_NS
from platoon_ros.ros.world.outcome import Interrupted
from platoon_ros.ros.world.state import WorldState


class Collection(WorldState):
    """The commands of a step, in lockstep or by the realtime deadline. (Part of ``WorldNode``.)"""

    def _collect_lockstep(self, j: int) -> None:
        dead = self.dead
        have = list(dead)  # the dead are not waited for
        self._got = sum(have)
        t0 = time.monotonic()
        deadline = t0 + (self.graph_timeout if j == self.rejoin_step else self.step_timeout)
        waiter, take = self.waiter, self._take
        while self._got < self.n:
            ready = waiter.wait(POLL_NS)
            for sub in ready:
                take(sub, j, have)
            if self._got >= self.n:
                break
            if self.stop.stopped:
                raise Interrupted()
            if not ready and self.pidfds:  # a quiet wait: has a process we wait for died?
                gone = [i for i in self.exited() if not have[i]]
                if gone:
                    deadline += self.await_verdict()  # the others' commands wait meanwhile: not late
                for i in gone:
                    self.mark_dead(
                        j,
                        i,
                        "vehicle_dead",
                        f"vehicle {i + 1}'s process (pid {self.pids.get(i + 1)}) exited before answering step {j}",
                    )
                    if self.supervised and self.time_mode == "lockstep":
                        self.restart_due.add(i)
                    have[i] = True
                    self._got += 1
            if time.monotonic() > deadline:
                self.on_step_timeout(j, [i + 1 for i in range(self.n) if not have[i]])
                break
        if j == self.rejoin_step:
            self.event(
                j,
                INFO,
                "rejoin_wait",
                0,
                time.monotonic() - t0,
                f"step {j}: {time.monotonic() - t0:.3f} s until a rejoining vehicle answered",
            )

    def _collect_realtime(self, j: int) -> None:
        """Wait until the wall-clock end of step j; a vehicle whose step-j command has not come
        by then keeps its last command (hold policy)."""
        have = [False] * self.n
        self._got = 0
        deadline = self.t_start + (j + 1) * self.p.dt
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                break
            for sub in self.waiter.wait(min(POLL_NS, int(left * 1e9) + 1)):
                self._take(sub, j, have)
            if self.stop.stopped:
                raise Interrupted()
        for i in range(self.n):
            if self.dead[i]:
                continue
            if not have[i]:
                self.cmd[j, i] = self.last_cmd[i]
                self.held_commands += 1
                self.event(
                    j,
                    REACTION,
                    "command_held",
                    i + 1,
                    float(self.last_cmd[i]),
                    f"vehicle {i + 1}: no command for step {j} by its deadline, last one held",
                )
