"""One way to run a scenario: ``run_scenario(scenario, out, backend, ...) -> RunOutcome``.

``platoon run``, ``platoon demo``, ``platoon paper`` and the live view all run scenarios through it,
and so can an experiment script. The in-process engine returns its arrays (``RunOutcome.result``);
the ROS backend starts the world and vehicle processes (``ros.launcher.run``) and returns its exit
status. Either writes a rosbag2 bag to ``out`` when one is given.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from platoon_ros.errors import InputError
from platoon_ros.model.spec import Scenario

BACKENDS = ("inprocess", "ros")


@dataclass(frozen=True)
class RunOutcome:
    """How a run ended: ``exit_status`` (0 ok, 1 failed, 2 bad input, 3 faults seen, 130 interrupted,
    as ``platoon run``), the bag written (or None), and the engine's ``RunResult`` (in process only)."""

    exit_status: int
    backend: str
    bag: Path | None
    result: Any = None
    wall_time_s: float = 0.0

    @property
    def ok(self) -> bool:
        return self.exit_status == 0


def run_scenario(
    scenario: Scenario,
    out: str | Path | None = None,
    backend: str = "inprocess",
    *,
    compression: str | None = None,
    **ros_options: Any,
) -> RunOutcome:
    """Run a resolved scenario on ``backend``; ``ros_options`` are ``ros.launcher.run``'s (domain_id,
    vehicles_per_process, time_mode, step_timeout, start_hold, supervise, observers, progress)."""
    if backend not in BACKENDS:
        raise InputError(f"backend {backend!r}: must be one of {', '.join(BACKENDS)}")
    path = None if out is None else Path(out)
    t0 = time.perf_counter()
    if backend == "inprocess":
        if ros_options:
            raise InputError(f"backend inprocess: no ROS options ({', '.join(sorted(ros_options))})")
        from platoon_ros import bag, engine

        result = engine.simulate(scenario)
        if path is not None:
            bag.write_run(result, path, compression)
        return RunOutcome(0, backend, path, result, time.perf_counter() - t0)
    if path is None:
        raise InputError("backend ros: a bag directory (out) is needed: the world records the run there")
    from platoon_ros.ros import launcher

    code = launcher.run(scenario, path, compression=compression, **ros_options)
    return RunOutcome(code, backend, path, None, time.perf_counter() - t0)
