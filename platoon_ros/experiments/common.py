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
    """Run and record every scenario to ``bag_dir/<name>``, read the bags back as Series. In process,
    the runs of one shape are integrated as one batch (``engine.simulate_batch``: each run's bits are
    ``engine.simulate``'s), then each is written to its bag."""
    if backend != "inprocess":
        return paper.load_series(paper.run_scenarios(scenarios, bag_dir, backend, progress))
    from platoon_ros import bag, engine

    names = list(scenarios)
    result = engine.simulate_batch([scenarios[n] for n in names])
    bags = {}
    for i, name in enumerate(names):
        bags[name] = bag_dir / name
        bag.write_run(result.run(i), bags[name])
        progress(f"  [{i + 1:2d}/{len(names)}] {name}: {bags[name]}")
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

    analysis: Any  # model.linear.PlatoonAnalysis
    note: str = ""

    @property
    def available(self) -> bool:
        return self.analysis is not None


def linear_analysis(scenario: Scenario, string: bool = True) -> LinearResult:
    """The one call into the linear analysis: ``model.linear.analyse_scenario`` (any law, mixed or
    not, with the links' delays and the actuator lag; jitter and loss are not linearised)."""
    from platoon_ros.model import linear

    try:
        with np.errstate(divide="ignore", invalid="ignore"):  # a law that filters a wave out entirely: 0 / 0
            return LinearResult(linear.analyse_scenario(scenario, string=string))
    except InputError as err:  # bad arguments, or no equilibrium (EquilibriumError)
        return LinearResult(None, str(err))


def head_to_tail_at(result: LinearResult, omega: float) -> float | None:
    """|h_1 / h_{N-1}| of the linearised open road at ``omega`` in the engine's discrete time."""
    if not result.available:
        return None
    with np.errstate(divide="ignore", invalid="ignore"):  # a law that filters the wave out entirely: 0 / 0
        return float(result.analysis.gamma([omega], True)["head_to_tail"][0])


def string_peak(result: LinearResult) -> float | None:
    """The peak over frequency of |h_1 / h_{N-1}| in discrete time (None on a ring or without analysis)."""
    if not result.available or not result.analysis.string:
        return None
    return float(result.analysis.string["discrete"].head_to_tail.value)


def predecessor_gamma(result: LinearResult) -> tuple[np.ndarray, np.ndarray]:
    """(omega, largest |Gamma(i omega)| predecessor to follower over the followers) in discrete time,
    omega up to 0.999 of the Nyquist frequency pi / dt."""
    grid = np.geomspace(1e-2, 0.999 * np.pi / result.analysis.platoon.dt, 400)
    with np.errstate(divide="ignore", invalid="ignore"):  # FollowerStopper: a zero response
        return grid, np.nanmax(result.analysis.gamma(grid, True)["predecessor"], axis=1)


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
