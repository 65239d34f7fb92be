"""Figures for a paper: headway heat maps (vehicle by time), amplification against vehicle index,
eigenvalue spectra and |Gamma(i omega)| curves per controller.

Labels are mathtext (``$h_i$``, never a literal ``h_{N-1}``); multi-panel figures use constrained
layout so no label overlaps another. Every function writes ``stem.png`` and ``stem.svg``
(``platoon_ros.plots.save``) and returns both paths.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from platoon_ros.analysis import Series
from platoon_ros.plots import figure, save

DPI = 100  # the research figures go into reports and the docs: kept small
HEATMAP_COLUMNS = 600  # time samples drawn per heat map


def _grid(count: int) -> tuple[int, int]:
    cols = 1 if count == 1 else 2
    return math.ceil(count / cols), cols


def headway_heatmaps(
    panels: Sequence[tuple[Series, str]], stem: str | Path, title: str = "", shared_scale: bool = True
) -> list[Path]:
    """Headway h_i(t) as colour over time (x) and vehicle (y), one panel per run, one colour bar."""
    rows, cols = _grid(len(panels))
    fig, axes = figure(
        nrows=rows, ncols=cols, figsize=(5.0 * cols, 2.9 * rows + 0.5), squeeze=False, layout="constrained"
    )
    heads = [s.headway[:, s.considered] for s, _ in panels]
    lo = min(float(np.nanmin(h)) for h in heads)
    hi = max(float(np.nanmax(h)) for h in heads)
    mesh = None
    for ax, (s, label), h in zip(axes.flat, panels, heads):
        stride = max(1, s.time.size // HEATMAP_COLUMNS)
        t = s.time[::stride]
        vehicles = s.considered + 1
        kw = {"vmin": lo, "vmax": hi} if shared_scale else {}
        mesh = ax.pcolormesh(t, vehicles, h[::stride].T, cmap="viridis", shading="nearest", rasterized=True, **kw)
        ax.set_xlabel(r"time $t$ [s]")
        ax.set_ylabel(r"vehicle $i$")
        ax.set_title(label)
        ax.grid(False)
        if not shared_scale:
            fig.colorbar(mesh, ax=ax, label=r"headway $h_i$ [m]")
    for ax in list(axes.flat)[len(panels) :]:
        ax.set_visible(False)
    if shared_scale and mesh is not None:
        fig.colorbar(mesh, ax=axes[:, -1].tolist(), label=r"headway $h_i$ [m]")
    if title:
        fig.suptitle(title)
    return save(fig, stem, DPI)


def amplification_by_vehicle(curves: Mapping[str, Sequence[float]], stem: str | Path, title: str = "") -> list[Path]:
    """Each follower's headway std over the first follower's (vehicle N-1), against the vehicle index.

    ``curves`` maps a label to the per-follower std, vehicles 1..N-1 in order (vehicle N-1 last)."""
    fig, ax = figure(figsize=(6.4, 4.2), layout="constrained")
    for n, (label, values) in enumerate(curves.items()):
        std = np.asarray(values, dtype=float)
        first = std[-1]
        ratio = std / first if first > 0 else np.full_like(std, np.nan)
        ax.plot(np.arange(1, std.size + 1), ratio, marker="o", ms=3, color=f"C{n % 10}", label=label)
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_yscale("symlog", linthresh=0.01)
    ax.set_ylim(bottom=0.0)  # a ratio of deviations is never negative
    ax.set_xlabel(r"vehicle $i$ (the leader is $N$)")
    ax.set_ylabel(r"$\sigma(h_i)\, /\, \sigma(h_{N-1})$")
    ax.set_title(title or "amplification of the headway oscillation along the platoon")
    ax.legend(fontsize=7, ncol=2)
    return save(fig, stem, DPI)


def eigenvalue_spectra(
    cases: Mapping[str, tuple[np.ndarray, np.ndarray | None]], stem: str | Path, dt: float, title: str = ""
) -> list[Path]:
    """Left: continuous-time eigenvalues (the imaginary axis marked); right: the one-step map's
    eigenvalues in the unit disc. ``cases`` maps a label to (continuous, discrete or None)."""
    fig, (left, right) = figure(ncols=2, figsize=(10.0, 4.4), layout="constrained")
    markers = "os^vDP*Xh<>"
    for n, (label, (cont, disc)) in enumerate(cases.items()):
        style = {"color": f"C{n % 10}", "marker": markers[n % len(markers)], "s": 14, "label": label}
        left.scatter(np.real(cont), np.imag(cont), **style)
        if disc is not None:
            right.scatter(np.real(disc), np.imag(disc), **style)
    left.axvline(0.0, color="k", lw=0.8)
    left.set_xlabel(r"$\mathrm{Re}\,\lambda$ [1/s]")
    left.set_ylabel(r"$\mathrm{Im}\,\lambda$ [1/s]")
    left.set_title("continuous time (stable: left of the axis)")
    phi = np.linspace(0.0, 2.0 * np.pi, 400)
    right.plot(np.cos(phi), np.sin(phi), color="k", lw=0.8)
    right.set_aspect("equal", adjustable="datalim")
    right.set_xlabel(r"$\mathrm{Re}\,\mu$")
    right.set_ylabel(r"$\mathrm{Im}\,\mu$")
    right.set_title(rf"one-step map, $\Delta t = {dt:g}$ s (stable: inside the circle)")
    left.legend(fontsize=7, loc="best")
    if title:
        fig.suptitle(title)
    return save(fig, stem, DPI)


def gamma_curves(
    curves: Mapping[str, tuple[np.ndarray, np.ndarray]], stem: str | Path, title: str = "", marker: float | None = None
) -> list[Path]:
    """|Gamma(i omega)| against omega per controller (log-log), the string-stability bound 1 marked.

    ``curves`` maps a label to (omega, |Gamma|); ``marker`` draws a vertical line (a forcing frequency)."""
    fig, ax = figure(figsize=(6.8, 4.4), layout="constrained")
    for n, (label, (omega, g)) in enumerate(curves.items()):
        ax.loglog(omega, g, color=f"C{n % 10}", lw=1.3, label=label)
    ax.axhline(1.0, color="k", lw=0.8)
    low, high = ax.get_ylim()
    ax.set_ylim(max(low, 1e-3), high)  # below 1e-3 nothing is left to see
    if marker is not None:
        ax.axvline(marker, color="0.5", lw=0.8, ls=":")
    ax.set_xlabel(r"$\omega$ [rad/s]")
    ax.set_ylabel(r"$|\Gamma(i\omega)|$")
    ax.set_title(title or r"predecessor to follower, $|\Gamma(i\omega)|$")
    ax.legend(fontsize=7, ncol=2)
    return save(fig, stem, DPI)


def series_against(
    x: Sequence[float],
    panels: Sequence[tuple[str, Mapping[str, Sequence[float | None]]]],
    stem: str | Path,
    xlabel: str,
    title: str = "",
) -> list[Path]:
    """Stacked panels sharing x: each panel (y label, {curve label: values}); None values are gaps."""
    fig, axes = figure(nrows=len(panels), figsize=(6.4, 2.6 * len(panels) + 0.4), sharex=True, layout="constrained")
    axes = np.atleast_1d(axes)
    for ax, (ylabel, curves) in zip(axes, panels):
        for n, (label, values) in enumerate(curves.items()):
            y = np.array([np.nan if v is None else v for v in values], dtype=float)
            ax.plot(x, y, marker="o", ms=4, color=f"C{n % 10}", label=label)
        ax.axhline(0.0, color="k", lw=0.8)
        ax.set_ylabel(ylabel)
        ax.legend(fontsize=7)
    axes[-1].set_xlabel(xlabel)
    if title:
        fig.suptitle(title)
    return save(fig, stem, DPI)
