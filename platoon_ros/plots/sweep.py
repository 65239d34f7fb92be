"""Maps of a sweep (``platoon sweep plot``): a metric over two axes, with the simulated stability
boundary (growth rate = 0, from the runs) and the linear one (largest real part = 0, from
``platoon stability``) drawn over it. Writes ``stem.png`` and ``stem.svg``."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from platoon_ros.plots import figure, save

SIMULATED = "growth_rate_per_s"
LINEAR = "linear_max_real_part_per_s"


def _floats(values: list) -> np.ndarray:
    return np.array([math.nan if v is None else float(v) for v in values], dtype=float)


def grid_mean(x: list, y: list, values: list) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    """(distinct x, distinct y, mean of the finite values at each (y, x), whether every pair has a value):
    repeats and any other axis are averaged."""
    xs, ys = np.unique(_floats(x)), np.unique(_floats(y))
    v = _floats(values)
    total = np.zeros((ys.size, xs.size))
    count = np.zeros((ys.size, xs.size))
    seen = np.zeros((ys.size, xs.size), dtype=bool)
    xi, yi = np.searchsorted(xs, _floats(x)), np.searchsorted(ys, _floats(y))
    finite = np.isfinite(v)
    np.add.at(seen, (yi, xi), True)
    np.add.at(total, (yi[finite], xi[finite]), v[finite])
    np.add.at(count, (yi[finite], xi[finite]), 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(count > 0, total / count, np.nan)
    return xs, ys, mean, bool(seen.all())


def _boundary(ax, xs, ys, z, color: str, style: str, label: str) -> bool:
    finite = z[np.isfinite(z)]
    if xs.size < 2 or ys.size < 2 or finite.size == 0 or not (finite.min() < 0 < finite.max()):
        return False
    ax.contour(xs, ys, z, levels=[0.0], colors=[color], linewidths=[1.5], linestyles=[style])
    ax.plot([], [], color=color, linewidth=1.5, linestyle=style, label=label)  # the legend's entry
    return True


def sweep_map_figure(stem: str | Path, columns: dict[str, list], metric: str, x: str, y: str) -> list[Path]:
    """Heat map of ``metric`` over axes ``x`` and ``y`` (``columns``: the table's columns as lists)."""
    xs, ys, z, full = grid_mean(columns[x], columns[y], columns[metric])
    fig, ax = figure()
    if full and xs.size >= 2 and ys.size >= 2:
        mesh = ax.pcolormesh(xs, ys, np.ma.masked_invalid(z), shading="nearest", cmap="viridis")
        lines = []
        for col, style, label in (
            (SIMULATED, ("white", "-"), "simulated boundary (growth rate = 0)"),
            (LINEAR, ("red", "--"), "linear boundary (max Re = 0)"),
        ):
            if col in columns:
                _, _, zb, _ = grid_mean(columns[x], columns[y], columns[col])
                lines.append(_boundary(ax, xs, ys, zb, *style, label))
        if any(lines):
            ax.legend(loc="upper right", fontsize=8, facecolor="0.85", frameon=True)
    else:  # scattered points (random axes): one marker per point
        px, py, pz = _floats(columns[x]), _floats(columns[y]), _floats(columns[metric])
        mesh = ax.scatter(px, py, c=pz, cmap="viridis", s=14)
    fig.colorbar(mesh, ax=ax, label=metric)
    ax.set_xlabel(x)
    ax.set_ylabel(y)
    ax.set_title(f"{metric} over {x} x {y}")
    ax.grid(False)
    return save(fig, stem)
