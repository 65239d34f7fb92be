"""Experiments beyond the paper, each shipped as scenario files (``config/experiments``) and reproduced
by ``platoon experiments``: the ring-road wave, the penetration rate, Table 1 extended to every
controller, and ``platoon stability`` against the runs on every law.
:func:`reproduce` runs them and writes ``report.md``, ``results.json`` and the figures."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from platoon_ros.errors import InputError
from platoon_ros.experiments import agreement, penetration, report, ring_wave, table1x
from platoon_ros.experiments.common import Outcome

EXPERIMENTS: dict[str, Callable[..., Outcome]] = {
    ring_wave.NAME: ring_wave.run,
    penetration.NAME: penetration.run,
    table1x.NAME: table1x.run,
    agreement.NAME: agreement.run,
}


def reproduce(
    out: str | Path,
    only: list[str] | None = None,
    backend: str = "inprocess",
    quick: bool = False,
    progress: Any = print,
) -> list[Outcome]:
    """Run the chosen experiments (all by default) into ``out``; their outcomes (report written)."""
    names = list(only or EXPERIMENTS)
    unknown = [n for n in names if n not in EXPERIMENTS]
    if unknown:
        raise InputError(f"--only {', '.join(unknown)}: unknown experiment (known: {', '.join(EXPERIMENTS)})")
    out = Path(out)
    outcomes = []
    for name in dict.fromkeys(names):
        progress(f"experiment {name} on the {backend} backend{' (quick)' if quick else ''}")
        outcomes.append(EXPERIMENTS[name](out, backend, quick, progress))
    report.write(out, outcomes, backend, quick)
    return outcomes
