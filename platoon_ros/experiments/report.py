"""``report.md`` and ``results.json`` of ``platoon experiments``: each experiment's section, its
figures, its checks, and, stated plainly, where its result disagrees with its source."""

from __future__ import annotations

from pathlib import Path

from platoon_ros import jsonout
from platoon_ros.experiments.common import Outcome


def _rel(path: Path, root: Path) -> str:
    try:
        return str(Path(path).resolve().relative_to(Path(root).resolve()))
    except ValueError:
        return str(path)


def write(out: Path, outcomes: list[Outcome], backend: str, quick: bool) -> tuple[Path, Path]:
    """Write ``out/report.md`` and ``out/results.json``; both paths."""
    holds = all(o.all_hold for o in outcomes)
    lines = [
        "# Experiments beyond the paper",
        "",
        f"`platoon experiments` on the **{backend}** backend{' (quick mode: shorter, fewer runs)' if quick else ''}. "
        "Every run is a scenario of `config/experiments` (with the overrides named below), recorded to a bag "
        "under `bags/`, and every number is read back from those bags.",
        "",
        f"**Verdict: {'every check holds' if holds else 'SOME CHECKS FAIL'}** "
        f"({sum(c.holds for o in outcomes for c in o.checks)} of {sum(len(o.checks) for o in outcomes)}).",
        "",
    ]
    for o in outcomes:
        lines += [f"## {o.title}", ""] + o.markdown
        lines += ["Checks:", ""]
        lines += [f"- {'HOLDS' if c.holds else 'FAILS'}: {c.text}" for c in o.checks]
        lines += ["", "**Where this disagrees with its source:**", ""]
        lines += [f"- {d}" for d in o.disagreements] or ["- nowhere found."]
        lines.append("")
        for key, paths in o.figures.items():
            png = next((p for p in paths if Path(p).suffix == ".png"), None)
            if png is not None:
                lines += [f"![{o.name} {key}]({_rel(png, out)})", ""]
    report = out / "report.md"
    report.write_text("\n".join(lines) + "\n")
    results = out / "results.json"
    results.write_text(
        jsonout.dumps(
            {
                "backend": backend,
                "quick": quick,
                "all_hold": holds,
                "experiments": {
                    o.name: {
                        "title": o.title,
                        "numbers": o.numbers,
                        "checks": [{"text": c.text, "holds": c.holds} for c in o.checks],
                        "disagreements": o.disagreements,
                        "figures": {k: [_rel(p, out) for p in v] for k, v in o.figures.items()},
                    }
                    for o in outcomes
                },
            },
            indent=1,
        )
    )
    return report, results
