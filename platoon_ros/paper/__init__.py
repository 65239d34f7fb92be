"""The paper reproduced: every experiment run and recorded, every figure, Table 1, and the claims checked.

:func:`reproduce` runs the 32 scenarios of ``config/paper`` (in process or on the ROS
runtime), writes each run as a bag under ``OUT/bags``, reads the bags back (so every
number comes from what a user would have recorded), draws the paper's figures, and
writes ``report.md`` (each figure beside the paper's claim and whether this run supports
it), ``table1.csv`` and ``claims.json``. A claim is decided by the metrics of
:mod:`platoon_ros.analysis` with their documented defaults; nothing is tuned to the
paper's numbers.

The package by job: ``catalogue`` (the paper's figures, runs and printed Table 1), ``running``
(the reproduction's runs, read back; :func:`reproduce`), ``figures``, ``claims`` (claims and
Table 1), ``report`` (``report.md``). Every public name is here.
"""

from __future__ import annotations

from platoon_ros.paper.catalogue import (
    ADD_LABELS,
    ADD_RUNS,
    EQUILIBRIUM_HEADWAY,
    FIGURES,
    OPEN_A,
    OPEN_LABELS,
    PAPER_TABLE1,
    PERIODS,
    RING_A,
    TOVM_LABELS,
    TOVM_PAIRS,
    VELOCITY_VEHICLE,
    FigureSpec,
)
from platoon_ros.paper.claims import Claim, PaperResult, evaluate_claims, table1
from platoon_ros.paper.figures import make_figures
from platoon_ros.paper.report import write_report
from platoon_ros.paper.running import (
    ExperimentFailed,
    config_dir,
    load_scenarios,
    load_series,
    paper_config_dir,
    reproduce,
    run_scenarios,
)

__all__ = [
    "ADD_LABELS",
    "ADD_RUNS",
    "EQUILIBRIUM_HEADWAY",
    "FIGURES",
    "OPEN_A",
    "OPEN_LABELS",
    "PAPER_TABLE1",
    "PERIODS",
    "RING_A",
    "TOVM_LABELS",
    "TOVM_PAIRS",
    "VELOCITY_VEHICLE",
    "Claim",
    "ExperimentFailed",
    "FigureSpec",
    "PaperResult",
    "config_dir",
    "evaluate_claims",
    "load_scenarios",
    "load_series",
    "make_figures",
    "paper_config_dir",
    "reproduce",
    "run_scenarios",
    "table1",
    "write_report",
]
