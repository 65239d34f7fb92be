"""Events and the run's summary: ``/world/events`` (published and recorded), collisions, progress,
and the bag's ``custom_data``."""

from __future__ import annotations

import json
import sys
import time

import numpy as np

from platoon_ros import cdr
from platoon_ros.model.platoon import headways
from platoon_ros.ros.interface import COLLISION, FAULT, REACTION
from platoon_ros.ros.world.recording import StepRecorder
from platoon_ros.ros.world.state import WorldState


class Reporting(WorldState):
    """Events, collisions, progress and the summary. (Part of ``WorldNode``.)"""

    def event(self, j: int, category: int, kind: str, vid: int, value: float, detail: str) -> None:
        t_ns = max(j, 0) * self.dt_ns
        data = cdr.world_event(t_ns, max(j, 0), category, kind, vid, value, detail)
        self.pub_events.publish(data)
        if self.bag is not None:
            self.bag.add(self.events_topic, t_ns, data)
        self.events.append((j, kind, vid, category))

    def _collisions(self, j: int) -> None:
        h = headways(self.pos[j], self.p.ring_length)
        below = h < self.p.vehicle_length
        for k in np.flatnonzero(below & ~self.below):
            self.event(
                j,
                COLLISION,
                "collision",
                int(k) + 1,
                float(h[k]),
                f"vehicle {k + 1} headway {h[k]:.3f} m < vehicle length",
            )
        self.below = below

    def report_progress(self, now: float) -> None:
        done = self.step_done + 1
        wall = max(now - self.t_start, 1e-9)
        sim = self.step_done * self.p.dt
        rate = done / wall
        print(
            f"[world] t = {sim:7.1f} / {self.steps * self.p.dt:g} s  step {self.step_done}/{self.steps}  "
            f"{rate:7.0f} steps/s  real-time factor {sim / wall:6.1f}x",
            file=sys.stderr,
            flush=True,
        )

    def close(self, status: str, reason: str) -> dict:
        """Finalize the bag (``custom_data`` status and reason) and return the run summary. A bag
        that cannot be written (a full disk) turns the status into ``failed`` with that reason."""
        start = getattr(self, "t_start", None)
        wall = None if start is None else getattr(self, "t_end", time.monotonic()) - start
        done = self.step_done + 1
        if self.bag is not None:
            failed = self._close_bag(self.bag, status, reason, done)
            if failed is not None and status != "failed":
                status, reason = "failed", self._bag_failure(failed)
        collisions = sum(1 for e in self.events if e[1] == "collision")
        return {
            "status": status,
            "reason": reason,
            "time_mode": self.time_mode,
            "steps": self.steps,
            "steps_done": done,
            "states_published": self.states_published,
            "wall_time_s": wall,
            "steps_per_s": done / wall if wall else None,
            "collisions": collisions,
            "events": len(self.events),
            "held_commands": self.held_commands,
            "late_commands": self.late_commands,
            "command_latency": self.latency.summary(),
            "faults": self._counts(FAULT),
            "reactions": self._counts(REACTION),
            "dead_vehicles": [i + 1 for i in range(self.n) if self.dead[i]],
            "ignored_commands": self.ignored_commands,
            "world_cpu_s": getattr(self, "cpu_s", None),
            "bag": self.bag_dir,
            "states_in_bag": self.bag.states_durable() if self.bag is not None else 0,
        }

    def _bag_failure(self, why: str) -> str:
        """The one-line reason of a failed recording: what failed, and what the bag still holds."""
        kept = self.bag.states_durable() if self.bag is not None else 0
        held = f"steps 0..{kept - 1}" if kept else "no state"
        return f"recording stopped after step {self.step_done}: {why}; the bag holds {held}"

    def _counts(self, category: int) -> dict[str, int]:
        out: dict[str, int] = {}
        for e in self.events:
            if e[3] == category:
                out[e[1]] = out.get(e[1], 0) + 1
        return out

    def _close_bag(self, bag: StepRecorder, status: str, reason: str, done: int) -> str | None:
        """The reason the bag could not be written, or None."""
        return bag.close(
            {
                "backend": "ros",
                "time_mode": self.time_mode,
                "status": status,
                "reason": reason,
                "states_published": str(self.states_published),
                "steps_done": str(done),
                "held_commands": str(self.held_commands),
                "late_commands": str(self.late_commands),
                **self.latency.custom_data(),
                "faults": json.dumps(self._counts(FAULT)),
            }
        )
