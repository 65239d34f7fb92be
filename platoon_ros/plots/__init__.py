"""Figures, headless (matplotlib Agg), one consistent style, written as PNG and SVG.

``runs`` draws what a recorded run shows (headway surfaces, velocity profiles, space-time
diagrams, the OV function); ``stability`` draws the analysis (neutral stability lines,
heat maps, critical delays, frequency responses).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402

STYLE = {
    "figure.figsize": (6.4, 4.4),
    "figure.dpi": 110,
    "savefig.dpi": 130,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "font.size": 10,
    "axes.titlesize": 11,
    "legend.frameon": False,
    "svg.hashsalt": "platoon_ros",  # stable SVG ids
}


def figure(**kwargs):
    """A new figure in the project style: ``fig, ax = figure()``; kwargs go to ``plt.subplots``."""
    with plt.rc_context(STYLE):
        return plt.subplots(**kwargs)


def save(fig, stem: str | Path, dpi: float | None = None) -> list[Path]:
    """Write ``stem.png`` (at ``dpi``, default ``STYLE``'s) and ``stem.svg`` (parents created), close
    the figure, return both paths."""
    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    paths = [stem.with_suffix(".png"), stem.with_suffix(".svg")]
    with plt.rc_context(STYLE):
        for p in paths:
            svg = p.suffix == ".svg"
            extra = {} if svg or dpi is None else {"dpi": dpi}
            fig.savefig(p, bbox_inches="tight", metadata={"Date": None} if svg else None, **extra)
    plt.close(fig)
    return paths
