"""The paper's figures drawn from the runs read back (:data:`catalogue.FIGURES`)."""

from __future__ import annotations

import math
from pathlib import Path

from platoon_ros import analysis
from platoon_ros.model.spec import Scenario
from platoon_ros.paper.catalogue import FIGURES, VELOCITY_VEHICLE


def make_figures(
    series: dict[str, analysis.Series], scenarios: dict[str, Scenario], fig_dir: Path
) -> tuple[dict[str, list[Path]], list[str]]:
    """Every figure of :data:`FIGURES` under ``fig_dir``; (paths by figure id, ids that could not be drawn)."""
    from platoon_ros.model.optimal_velocity import make_optimal_velocity
    from platoon_ros.plots import research, runs

    paths: dict[str, list[Path]] = {}
    missing: list[str] = []
    for spec in FIGURES:
        stem = fig_dir / f"fig_{spec.id}"
        if spec.kind == "headway":
            panels = [(series[r], lbl) for r, lbl in zip(spec.runs, spec.labels)]
            paths[spec.id] = runs.headway_surfaces(panels, stem, f"Figure {spec.id}: {spec.caption}")
            # the same headways as a heat map (not in the paper; easier to read than the surfaces)
            paths[spec.id] += research.headway_heatmaps(
                panels, fig_dir / f"fig_{spec.id}_heatmap", f"Figure {spec.id} as a heat map: {spec.caption}"
            )
        elif spec.kind == "velocity":
            panels = [(series[r], lbl) for r, lbl in zip(spec.runs, spec.labels)]
            paths[spec.id] = runs.velocity_profiles(panels, VELOCITY_VEHICLE, stem, f"Figure {spec.id}: {spec.caption}")
        elif spec.kind == "ov":
            s = scenarios[spec.runs[0]]
            length = s.vehicles.length
            V = make_optimal_velocity(s.optimal_velocity, length)
            paths[spec.id] = runs.ov_function(V, stem, length, 60.0, f"Figure {spec.id}: {spec.caption}")
        elif spec.kind == "space_time":
            paths[spec.id] = runs.space_time(series[spec.runs[0]], stem, spec.caption)
        elif spec.kind == "stability":
            try:
                from platoon_ros.plots.stability import neutral_lines_figure
            except ImportError:
                missing.append(spec.id)
                continue
            paths[spec.id] = list(neutral_lines_figure(str(stem), V_prime=math.pi / 3, N=12))
    return paths, missing
