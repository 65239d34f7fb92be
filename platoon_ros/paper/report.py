"""``report.md``: every claim beside its figures, Table 1 beside the paper's, the other figures."""

from __future__ import annotations

from pathlib import Path

from platoon_ros import analysis
from platoon_ros.paper.catalogue import FIGURES
from platoon_ros.paper.claims import Claim, PaperResult


def write_report(result: PaperResult, backend: str) -> Path:
    out = result.out
    spec = {f.id: f for f in FIGURES}
    lines = [
        "# The paper reproduced",
        "",
        f"Hui & Zhang, *A new platooning model for connected and autonomous vehicles to improve string "
        f"stability*: every experiment of `config/paper` run on the **{backend}** backend, recorded to the "
        f'bags under `bags/`, and analysed from those bags (`platoon analyze` metrics, README "Analysis '
        f'metrics"; transient cut {analysis.DEFAULT_TRANSIENT:g} s, epsilon {analysis.DEFAULT_EPSILON:g} m).',
        "",
        f"**Verdict: {'every claim holds' if result.all_hold else 'SOME CLAIMS FAIL'}** "
        f"({sum(c.holds for c in result.claims if c.gating)} of {sum(c.gating for c in result.claims)} "
        f"claims hold).",
        "",
    ]
    if result.missing:
        lines += [
            f"Figures not produced: {', '.join(result.missing)} (the stability plots module "
            f"`platoon_ros.plots.stability` is not available in this checkout).",
            "",
        ]
    lines += ["## Claims", ""]
    for c in result.claims:
        if not c.gating:
            continue
        lines += _claim_section(c, result, spec)
    lines += [
        "## Table 1: average oscillation, P-OVM on the open road",
        "",
        'The paper does not define "average oscillation". Ours is the documented `headway_std_m`: the '
        "standard deviation of each follower's headway over t >= 10 s, averaged over the followers "
        "1..N-1. It was fixed before comparing and is not tuned to the printed values.",
        "",
        "| a | p [s] | paper [m] | ours [m] | ours / paper | OVM, ours [m] |",
        "|---|---|---|---|---|---|",
    ]
    for r in result.table1:
        lines.append(
            f"| {r['a']:g} | {r['period_s']} | {r['paper_m']:.4f} | {r['ours_m']:.4f} | {r['ratio']:.3f} | "
            f"{r['ovm_ours_m']:.4f} |"
        )
    ratios = [r["ratio"] for r in result.table1]
    larger = sum(r > 1 for r in ratios)
    lines += [
        "",
        f"**Where they differ:** our values are {min(ratios):.3f} to {max(ratios):.3f} times the paper's "
        f"(mean {sum(ratios) / len(ratios):.3f}); {larger} of {len(ratios)} cells are larger than printed. "
        f"The largest relative gap is at a = {result.table1[ratios.index(max(ratios))]['a']:g}, "
        f"p = {result.table1[ratios.index(max(ratios))]['period_s']} s. The paper gives no definition (nor "
        f"window, nor whether the leader's own oscillation is counted), so we report the difference and do "
        f"not guess a definition to match. The orderings are claim `open_road_ordering`.",
        "",
    ]
    lines += ["## Other statements of the paper (reported, not deciding the verdict)", ""]
    for c in result.claims:
        if c.gating:
            continue
        lines += [f"### {c.text}", "", f"Supported by this run: **{'yes' if c.holds else 'no'}**. {c.evidence}", ""]
    lines += ["## The other figures", ""]
    claimed = {f for c in result.claims if c.gating for f in c.figures}
    for fid, paths in result.figures.items():
        if fid not in claimed:
            lines += [f"### Figure {fid}: {spec[fid].caption}", "", f"![{fid}]({_rel(paths[0], out)})", ""]
    report = out / "report.md"
    report.write_text("\n".join(lines) + "\n")
    return report


def _claim_section(c: Claim, result: PaperResult, spec) -> list[str]:
    lines = [f"### {c.text}", "", f"Supported by this run: **{'yes' if c.holds else 'NO'}**", "", c.evidence, ""]
    for fid in c.figures:
        if fid in result.figures:
            lines += [
                f"Figure {fid}: {spec[fid].caption}",
                "",
                f"![{fid}]({_rel(result.figures[fid][0], result.out)})",
                "",
            ]
    return lines


def _rel(path: Path, root: Path) -> str:
    try:
        return str(Path(path).resolve().relative_to(Path(root).resolve()))
    except ValueError:
        return str(path)
