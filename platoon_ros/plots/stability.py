"""Figures of the stability analysis: neutral lines (paper figure s1), heat maps, critical and
safe delays, frequency responses. Every function writes ``stem.png`` and ``stem.svg`` and
returns both paths (``platoon_ros.plots.save``)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from platoon_ros.model import stability as st
from platoon_ros.plots import figure, save

FRACTIONS = (0.0, 0.2, 0.4, 0.6, 0.8)


def neutral_lines_data(V_prime_max: float = 2.0, S_max: float = 4.0, N: int = 12, resolution: int = 121,
                       fractions=FRACTIONS):
    """Grid of the finite-N largest real part over (V'(h), a + b) for each leader fraction b/(a+b).

    Returns (V' axis, S axis, {fraction: array (len S, len V')}).
    """
    vp = np.linspace(V_prime_max / resolution, V_prime_max, resolution)
    S = np.linspace(S_max / resolution, S_max, resolution)
    VP, SS = np.meshgrid(vp, S)
    out = {}
    for f in fractions:
        out[f] = st.ring_max_real_part("tovm", (1.0 - f) * SS, f * SS, N, VP)
    return vp, S, out


def neutral_lines_figure(stem, V_prime=math.pi / 3, N: int = 12, V_prime_max: float = 2.0, S_max: float = 4.0,
                         resolution: int = 81) -> list[Path]:
    """Figure s1: T-OVM neutral stability lines for b/(a+b) = 0..80 %, closed form and finite N.

    Axes: V'(h) horizontally, total sensitivity a + b vertically; stable above each line.
    Closed form (Theorem 3.3): (a+b)^2/a = 2V'(h), i.e. a + b = 2 (1 - f) V'(h) for f = b/(a+b).
    Finite N: the zero contour of the largest real part of the N-vehicle ring (zero mode excluded).
    The paper's V'(22) = pi/3 is marked.
    """
    vp, S, grids = neutral_lines_data(V_prime_max, S_max, N, resolution)
    fig, ax = figure()
    colors = ["C0", "C1", "C2", "C3", "C4"]
    for f, color in zip(FRACTIONS, colors):
        ax.plot(vp, 2.0 * (1.0 - f) * vp, color=color, lw=1.6, label=f"b/(a+b) = {f:.0%}")
        if np.nanmin(grids[f]) < 0 < np.nanmax(grids[f]):
            ax.contour(vp, S, grids[f], levels=[0.0], colors=[color], linestyles="--", linewidths=1.2)
    ax.plot([], [], color="k", lw=1.6, label="solid: closed form (a+b)²/a = 2V'(h)")
    ax.plot([], [], color="k", ls="--", lw=1.2, label=f"dashed: finite N = {N} (eigenvalues)")
    ax.axvline(V_prime, color="0.5", lw=0.8, ls=":")
    ax.text(V_prime, S_max * 0.97, " V'(22) = π/3", color="0.4", va="top", fontsize=8)
    ax.set_xlim(0, V_prime_max)
    ax.set_ylim(0, S_max)
    ax.set_xlabel("V'(h)  (1/s)")
    ax.set_ylabel("total sensitivity a + b  (1/s)")
    ax.set_title("T-OVM neutral stability lines (stable above)")
    ax.legend(fontsize=7, loc="upper left")
    return save(fig, stem)
