"""Figures of the stability analysis: neutral lines (paper figure s1), heat maps, critical and
safe delays, frequency responses. Every function writes ``stem.png`` and ``stem.svg`` and
returns both paths (``platoon_ros.plots.save``)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from platoon_ros.model import stability as st
from platoon_ros.model.spec import Scenario
from platoon_ros.plots import figure, save

FRACTIONS = (0.0, 0.2, 0.4, 0.6, 0.8)


def neutral_lines_data(
    V_prime_max: float = 2.0, S_max: float = 4.0, N: int = 12, resolution: int = 121, fractions=FRACTIONS
):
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


def neutral_lines_figure(
    stem, V_prime=math.pi / 3, N: int = 12, V_prime_max: float = 2.0, S_max: float = 4.0, resolution: int = 81
) -> list[Path]:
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


def _real_part_map(x, y, grid):
    """A largest-real-part grid over (x, y): diverging colours centred on 0, the zero contour in black."""
    fig, ax = figure()
    lim = float(np.max(np.abs(grid)))
    mesh = ax.pcolormesh(x, y, grid, cmap="RdBu_r", vmin=-lim, vmax=lim, shading="auto")
    fig.colorbar(mesh, ax=ax, label="max Re(λ)  (1/s)")
    if grid.min() < 0 < grid.max():
        ax.contour(x, y, grid, levels=[0.0], colors="k", linewidths=1.2)
    return fig, ax


def heatmap_ab_figure(
    stem,
    model: str = "tovm",
    N: int = 12,
    V_prime=math.pi / 3,
    a_max: float = 3.0,
    b_max: float = 1.5,
    resolution: int = 61,
) -> list[Path]:
    """Largest real part (zero mode excluded) of the ring over (a, b); the zero contour is the neutral line."""
    a = np.linspace(a_max / resolution, a_max, resolution)
    b = np.linspace(0.0, b_max, resolution)
    A, B = np.meshgrid(a, b)
    fig, ax = _real_part_map(a, b, st.ring_max_real_part(model, A, B, N, V_prime))
    if model == "tovm":
        aa = np.linspace(1e-3, a_max, 400)
        ax.plot(aa, np.sqrt(2 * V_prime * aa) - aa, "k--", lw=1, label="(a+b)²/a = 2V' (Theorem 3.3)")
        ax.legend(fontsize=8, loc="upper right")
    ax.set_ylim(0, b_max)
    ax.set_xlabel("a  (1/s)")
    ax.set_ylabel("b  (1/s)")
    ax.set_title(f"{model.upper()} ring, N = {N}, V' = {V_prime:.3f}: largest real part (solid: zero)")
    return save(fig, stem)


def heatmap_ha_figure(
    stem,
    V,
    model: str = "ovm",
    b: float = 0.0,
    N: int = 12,
    h_range=(7.5, 36.5),
    a_max: float = 3.0,
    resolution: int = 61,
) -> list[Path]:
    """Largest real part over (equilibrium headway h, a) for the OV function V at V'(h)."""
    h = np.linspace(h_range[0], h_range[1], resolution)
    a = np.linspace(a_max / resolution, a_max, resolution)
    H, A = np.meshgrid(h, a)
    fig, ax = _real_part_map(h, a, st.ring_max_real_part(model, A, b, N, V.derivative(H)))
    ax.set_xlabel("equilibrium headway h = L/N  (m)")
    ax.set_ylabel("a  (1/s)")
    ax.set_title(f"{model.upper()} ring, N = {N}, b = {b:g}: largest real part (solid: zero)")
    return save(fig, stem)


def critical_delay_figure(
    stem, V, cases, a_values, tau_max: float = 5.0, dt: float = 0.1, stride: int = 1
) -> list[Path]:
    """tau*(a) (continuous: Chebyshev + Newton) and the discrete d* dt, one colour per case.

    ``cases``: dicts with label, model, b, N, ring_length and link ("leader", "predecessor" or a
    tuple for several). Points with no instability up to ``tau_max`` are open triangles at the top.
    """
    from platoon_ros.model import delay as dl

    a_values = np.asarray(a_values, dtype=float)
    fig, ax = figure()
    for idx, case in enumerate(cases):
        cont_list: list[float] = []
        disc_list: list[float] = []
        for a in a_values:
            terms = st.platoon_terms(case["model"], a, case["b"], case["N"], True, case["ring_length"])
            kw = {"ring_length": case["ring_length"]}
            cont_list.append(dl.critical_delay(terms, V, case["link"], kw, tau_max=tau_max).value)
            disc_list.append(
                dl.discrete_critical_delay(terms, V, case["link"], kw, dt, int(round(tau_max / dt)), stride).value
            )
        cont, disc = np.array(cont_list), np.array(disc_list)
        color = f"C{idx}"
        ok, okd = np.isfinite(cont), np.isfinite(disc)
        ax.plot(a_values[ok], cont[ok], "-o", color=color, ms=3, label=f"{case['label']}: τ* (continuous)")
        ax.plot(a_values[okd], disc[okd], "s", color=color, mfc="none", ms=5, label=f"{case['label']}: d*Δt")
        ax.plot(a_values[~ok], np.full((~ok).sum(), tau_max * (1.0 - 0.015 * idx)), "^", color=color, mfc="none", ms=6)
    ax.plot([], [], "^", color="k", mfc="none", label=f"no instability up to {tau_max:g} s")
    ax.set_ylim(0, tau_max * 1.05)
    ax.set_xlabel("a  (1/s)")
    ax.set_ylabel("critical delay  (s)")
    ax.set_title(f"critical delay: continuous τ* and discrete d*Δt (Δt = {dt:g} s)")
    ax.legend(fontsize=6)
    return save(fig, stem)


def safe_delay_figure(stem, results) -> list[Path]:
    """Safe delay against a; ``results`` maps a label to a ``safe_delay.SafeDelay``.

    Unbounded points (no collision up to the search bound) are drawn as open triangles at the bound.
    """
    fig, ax = figure()
    top = 0.0
    for idx, (label, r) in enumerate(results.items()):
        color = f"C{idx}"
        sec = r.seconds
        bounded = r.bounded & (r.steps >= 0)
        ax.plot(r.a[bounded], sec[bounded], "-o", color=color, ms=3, label=label)
        bound = r.max_steps * r.dt
        top = max(top, bound)
        ax.plot(
            r.a[~r.bounded], np.full((~r.bounded).sum(), bound * (1.0 - 0.02 * idx)), "^", color=color, mfc="none", ms=6
        )
        neg = r.steps < 0
        ax.plot(r.a[neg], np.zeros(neg.sum()), "x", color=color, ms=6)
    ax.plot([], [], "^", color="k", mfc="none", label="no collision up to the bound")
    ax.plot([], [], "x", color="k", label="collides without delay")
    ax.set_ylim(-0.5, top * 1.08)
    ax.set_xlabel("a  (1/s)")
    ax.set_ylabel("safe leader delay  (s)")
    ax.set_title("largest leader delay without collision (engine, bisection)")
    ax.legend(fontsize=7)
    return save(fig, stem)


def frequency_response_figure(stem, cases, omega_max: float = 4.0, dt: float | None = 0.1) -> list[Path]:
    """Head-to-tail |h_1 / h_N-1| against omega; ``cases`` maps a label to an open-road Linearisation."""
    from platoon_ros.model import string_stability as ss

    omega = np.linspace(omega_max / 500, omega_max, 500)
    fig, ax = figure()
    models = []
    for label, lin in cases.items():
        key = label.split(" (")[0]
        if key not in models:
            models.append(key)
        ax.semilogy(
            omega,
            ss.head_to_tail(lin, omega, dt),
            color=f"C{models.index(key) % 10}",
            ls="-" if not lin.delay else "--",
            label=label,
        )
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xlabel("ω  (rad/s)")
    ax.set_ylabel(r"head-to-tail $|G(i\omega)| = |h_1 / h_{N-1}|$")
    ax.set_title(
        "open road: spacing amplification, last over first follower" + (f" (discrete time, Δt = {dt:g})" if dt else "")
    )
    ax.legend(fontsize=7)
    return save(fig, stem)


def scenario_figures(s: Scenario, directory) -> list[Path]:
    """The figures that fit a scenario: ring -> neutral lines, heat maps, critical delays;
    open road -> frequency responses of ovm/povm/tovm with and without the scenario's delays."""
    from platoon_ros.model.platoon import Platoon
    from platoon_ros.stability_report import link_delays

    p = Platoon.from_scenario(s)
    out_dir = Path(directory)
    paths: list[Path] = []
    if p.ring_length is not None:
        h = p.ring_length / p.count
        vp = float(p.V.derivative(h))
        paths += neutral_lines_figure(out_dir / "neutral_lines", V_prime=vp, N=p.count)
        paths += heatmap_ab_figure(out_dir / "heatmap_ab", "tovm", p.count, vp)
        paths += heatmap_ha_figure(out_dir / "heatmap_ha", p.V, p.model, p.b, p.count)
        cases: list[dict[str, Any]] = [
            dict(
                label=f"{p.model} N={p.count} {lk} link",
                model=p.model,
                b=p.b,
                N=p.count,
                ring_length=p.ring_length,
                link=lk,
            )
            for lk in ("leader", "predecessor")
        ]
        # small rings, where a finite tau* exists (string unstable but finite-N stable)
        cases.append(
            dict(label="tovm b=0.2 N=3 leader link", model="tovm", b=0.2, N=3, ring_length=3 * h, link="leader")
        )
        cases.append(
            dict(label="ovm N=3 every link", model="ovm", b=0.0, N=3, ring_length=3 * h, link=("leader", "predecessor"))
        )
        paths += critical_delay_figure(
            out_dir / "critical_delay", p.V, cases, np.linspace(0.3, 2.4, 8), dt=p.dt, stride=5
        )
        from platoon_ros.safe_delay import safe_delay

        a_values = np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.8, 1.2, 1.6, 2.4])
        results = {
            "P-OVM": safe_delay(s, a_values, 0.0, "leader", model="povm"),
            "T-OVM b = 0.1": safe_delay(s, a_values, 0.1, "leader", model="tovm"),
            "T-OVM b = 0.4": safe_delay(s, a_values, 0.4, "leader", model="tovm"),
        }
        paths += safe_delay_figure(out_dir / "safe_delay", results)
    else:
        delays = link_delays(s) or {"leader": 0.5}
        responses = {}
        for model, b in (("ovm", 0.0), ("povm", 0.0), ("tovm", p.b if p.b > 0 else 0.4)):
            terms = st.platoon_terms(model, p.a, b, p.count, False)
            for dly in ({}, delays):
                lin = st.linearise_about(terms, p.V, dly, leader_velocity=p.leader.v0)
                tag = ", ".join(f"{k} {v:g} s" for k, v in dly.items()) or "no delay"
                responses[f"{model} a={p.a:g}" + (f" b={b:g}" if model == "tovm" else "") + f" ({tag})"] = lin
        paths += frequency_response_figure(out_dir / "frequency_response", responses, dt=p.dt)
    return paths
