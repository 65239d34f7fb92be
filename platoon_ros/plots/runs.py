"""Figures of recorded runs: headway surfaces, velocity profiles, space-time diagrams, the OV function.

Every function takes :class:`platoon_ros.analysis.Series` (or a V), draws in the project
style (``platoon_ros.plots.figure``) and writes ``stem.png`` and ``stem.svg`` through
``platoon_ros.plots.save``, returning both paths. Panels are (series, label) pairs, laid
out two per row like the paper's subfigures.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from platoon_ros.analysis import Series
from platoon_ros.errors import InputError
from platoon_ros.plots import figure, save

SURFACE_POINTS = 150  # time samples drawn per surface: enough for the shape, small SVGs


def _grid(count: int) -> tuple[int, int]:
    cols = 1 if count == 1 else 2
    return math.ceil(count / cols), cols


def headway_surfaces(panels: list[tuple[Series, str]], stem: str | Path, title: str = "") -> list[Path]:
    """3-D headway h_i(t) over vehicle and time, one surface per panel (paper figs 11, 12, 21, add1, 31-34)."""
    rows, cols = _grid(len(panels))
    fig, axes = figure(
        nrows=rows,
        ncols=cols,
        figsize=(5.2 * cols, 4.2 * rows),
        subplot_kw={"projection": "3d"},
        squeeze=False,
        layout="constrained",  # no label of one panel over another's
    )
    for ax, (s, label) in zip(axes.flat, panels):
        k = s.considered
        stride = max(1, s.time.size // SURFACE_POINTS)
        t = s.time[::stride]
        vehicles = k + 1
        T, K = np.meshgrid(t, vehicles, indexing="ij")
        H = s.headway[::stride][:, k]
        ax.plot_surface(T, K, H, cmap="viridis", linewidth=0, antialiased=False, rasterized=True)
        ax.set_xlabel("time t [s]")
        ax.set_ylabel("vehicle i")
        ax.set_zlabel(r"headway $h_i$ [m]", labelpad=1)
        ax.set_title(label)
        ax.view_init(elev=28, azim=-125)
        ax.set_box_aspect(None, zoom=0.8)  # room for the z label
    for ax in list(axes.flat)[len(panels) :]:
        ax.set_visible(False)
    if title:
        fig.suptitle(title)
    return save(fig, stem)


def velocity_profiles(panels: list[tuple[Series, str]], vehicle: int, stem: str | Path, title: str = "") -> list[Path]:
    """Vehicle ``vehicle``'s velocity v(t), one panel per run (paper figs 13, 14, 22, add2)."""
    rows, cols = _grid(len(panels))
    fig, axes = figure(nrows=rows, ncols=cols, figsize=(5.0 * cols, 3.4 * rows), squeeze=False, layout="constrained")
    for ax, (s, label) in zip(axes.flat, panels):
        if not 1 <= vehicle <= s.count:
            raise InputError(f"vehicle {vehicle}: the run has vehicles 1..{s.count}")
        ax.plot(s.time, s.velocity[:, vehicle - 1], color="C0", lw=1.2, label=f"vehicle {vehicle}")
        ax.axhline(s.equilibrium_velocity, color="0.4", lw=0.8, ls="--", label="equilibrium")
        ax.set_xlabel("time t [s]")
        ax.set_ylabel(rf"velocity $v_{{{vehicle}}}$ [m/s]")
        ax.set_title(label)
    for ax in list(axes.flat)[len(panels) :]:
        ax.set_visible(False)
    axes.flat[0].legend(loc="best", fontsize=8)
    if title:
        fig.suptitle(title)
    return save(fig, stem)


def space_time(s: Series, stem: str | Path, title: str = "") -> list[Path]:
    """Every vehicle's position over time, coloured by velocity; on the ring, position modulo L."""
    fig, ax = figure(figsize=(7.0, 4.6))
    stride = max(1, s.time.size // 600)
    t = s.time[::stride]
    x = s.position[::stride]
    ring_length = s.ring_length
    if ring_length:
        x = np.mod(x, ring_length)
    v = s.velocity[::stride]
    tt = np.repeat(t[:, None], s.count, axis=1)
    points = ax.scatter(tt.ravel(), x.ravel(), c=v.ravel(), s=1.5, cmap="turbo_r", rasterized=True, linewidths=0)
    bar = fig.colorbar(points, ax=ax)
    bar.set_label("velocity [m/s]")
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("position on the ring x mod L [m]" if ring_length else "position x [m]")
    ax.set_title(title or f"space-time diagram: {s.name}")
    return save(fig, stem)


def ov_function(V, stem: str | Path, vehicle_length: float, h_max: float, title: str = "") -> list[Path]:
    """The optimal velocity function V(h) and its fundamental diagram q = k V(1/k) (paper f1, f2)."""
    fig, (left, right) = figure(ncols=2, figsize=(10.0, 3.8), layout="constrained")
    h = np.linspace(vehicle_length, h_max, 600)
    v = np.asarray(V(h), dtype=float)
    left.plot(h, v, color="C0")
    left.set_xlabel("headway h [m]")
    left.set_ylabel("optimal velocity V(h) [m/s]")
    left.set_title("optimal velocity function")
    density = np.linspace(1.0, 1000.0 / vehicle_length, 600)  # vehicles per km, from a nearly empty road
    flow = 3600.0 * density / 1000.0 * np.asarray(V(1000.0 / density), dtype=float)  # vehicles per hour
    right.plot(density, flow, color="C1")
    right.set_xlabel("density k [veh/km]")
    right.set_ylabel("flow q [veh/h]")
    right.set_title("fundamental diagram")
    if title:
        fig.suptitle(title)
    return save(fig, stem)


def headway_series(s: Series, stem: str | Path, title: str = "") -> list[Path]:
    """Every considered vehicle's headway over time on one axis (a quick look at one run)."""
    fig, ax = figure(figsize=(7.0, 4.0))
    for k in s.considered:
        ax.plot(s.time, s.headway[:, k], lw=0.9, label=rf"$h_{{{k + 1}}}$")
    ax.axhline(s.vehicle_length, color="C3", lw=0.8, ls=":", label="vehicle length")
    ax.set_xlabel("time t [s]")
    ax.set_ylabel(r"headway $h_i$ [m]")
    ax.set_title(title or f"headways: {s.name}")
    ax.legend(ncol=4, fontsize=7, loc="best")
    return save(fig, stem)


def run_figures(s: Series, out_dir: str | Path, vehicle: int | None = None) -> list[Path]:
    """The standard figures of one run under ``out_dir`` (what ``platoon analyze --plot`` writes)."""
    out = Path(out_dir)
    name = s.name or "run"
    vehicle = vehicle or max(1, s.count // 2)
    paths = headway_surfaces([(s, name)], out / f"{name}_headway_surface")
    paths += velocity_profiles([(s, name)], vehicle, out / f"{name}_velocity_v{vehicle}")
    paths += space_time(s, out / f"{name}_space_time")
    paths += headway_series(s, out / f"{name}_headways")
    return paths
