"""What the experiments share: running and reading back scenarios, pooled velocity statistics, and
the one call into the linear analysis (:func:`linear_analysis`).

Every number of an experiment comes from the bags a run wrote (``paper.run_scenarios`` then
``paper.load_series``, as ``platoon paper`` does), on either backend.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from platoon_ros import analysis, paper
from platoon_ros.errors import InputError
from platoon_ros.model.spec import Scenario


def config_dir() -> Path:
    """``config/experiments`` of this checkout or of the installed package."""
    return paper.config_dir("experiments")


def load(name: str, overrides: list[str] | None = None, rename: str | None = None) -> Scenario:
    """``config/experiments/<name>.yaml`` resolved with ``--set``-style ``overrides``, optionally renamed."""
    from platoon_ros.scenario import load_scenario

    path = config_dir() / f"{name}.yaml"
    if not path.is_file():
        raise InputError(f"experiment scenario {path}: not found")
    return load_scenario(path, list(overrides or []) + ([f"name={rename}"] if rename else []))


def run_and_read(
    scenarios: dict[str, Scenario], bag_dir: Path, backend: str, progress: Any = print
) -> dict[str, analysis.Series]:
    """Run and record every scenario to ``bag_dir/<name>``, read the bags back as Series."""
    bags = paper.run_scenarios(scenarios, bag_dir, backend, progress)
    return paper.load_series(bags)


def velocity_std(s: analysis.Series, start: float, end: float | None = None) -> float:
    """Standard deviation of every vehicle's velocity pooled over start <= t <= end (the field
    experiment's statistic: all vehicles' speeds over an interval)."""
    t = s.time
    m = (t >= start - 1e-9) & (t <= (t[-1] if end is None else end) + 1e-9)
    return float(np.std(s.velocity[m]))


def velocity_mean(s: analysis.Series, start: float) -> float:
    return float(np.mean(s.velocity[s.time >= start - 1e-9]))


@dataclass(frozen=True)
class LinearResult:
    """The linear analysis of a scenario, or why there is none (``analysis`` None, ``note`` says why)."""

    analysis: Any  # model.linear.Analysis
    note: str = ""

    @property
    def available(self) -> bool:
        return self.analysis is not None


def linear_analysis(scenario: Scenario) -> LinearResult:
    """The one call into the linear analysis (switch to ``model.linear.analyse_scenario`` here).

    Today's ``model.linear.analyse`` covers homogeneous platoons of memoryless laws (delay and,
    in continuous time only, a lag); a mixed platoon or a law with memory gets a note instead.
    """
    from platoon_ros.model import linear
    from platoon_ros.model.controllers import get
    from platoon_ros.model.optimal_velocity import make_optimal_velocity

    sc = scenario
    if sc.vehicles.overrides:
        return LinearResult(None, "mixed platoon: model.linear covers homogeneous platoons only")
    ring = sc.road.type == "ring"
    V = make_optimal_velocity(sc.optimal_velocity, sc.vehicles.length)
    delay = {"leader": sc.network.leader.delay, "predecessor": sc.network.predecessor.delay}
    try:
        with np.errstate(divide="ignore", invalid="ignore"):  # a law that filters a wave out entirely: 0 / 0
            an = linear.analyse(
                get(sc.model.type),
                sc.model.params,
                V,
                sc.vehicles.count,
                sc.road.length if ring else None,
                sc.simulation.dt,
                delay,
                sc.dynamics.tau,
                leader_velocity=None if ring else sc.leader.v0,
                vehicle_length=sc.vehicles.length,
            )
    except InputError as err:
        return LinearResult(None, str(err))
    return LinearResult(an)


def head_to_tail_at(result: LinearResult, omega: float) -> float | None:
    """|h_1 / h_{N-1}| of the linearised open road at ``omega`` (discrete time when defined)."""
    if not result.available:
        return None
    from platoon_ros.model import linear_string as ls

    lm = result.analysis.model
    discrete = lm.lag_tau == 0
    with np.errstate(divide="ignore", invalid="ignore"):  # a law that filters the wave out entirely: 0 / 0
        return float(ls.ratios(ls.position_response(lm, [omega], discrete))["head_to_tail"][0])


@dataclass(frozen=True)
class Check:
    """One statement an experiment tests, and whether this run supports it."""

    text: str
    holds: bool


@dataclass
class Outcome:
    """What one experiment found: its numbers (JSON-ready), figures, report section and checks.

    ``disagreements`` says, one sentence each, where the result differs from its source."""

    name: str
    title: str
    numbers: dict
    figures: dict[str, list[Path]]
    markdown: list[str]
    checks: list[Check]
    disagreements: list[str]

    @property
    def all_hold(self) -> bool:
        return all(c.holds for c in self.checks)


def fmt(x: Any, digits: int = 3) -> str:
    """A number for a report table: '-' for None/NaN."""
    if x is None or (isinstance(x, float) and x != x):
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    return f"{x:.{digits}f}" if isinstance(x, float) else str(x)
