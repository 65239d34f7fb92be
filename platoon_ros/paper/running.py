"""The reproduction's runs: the paper's scenarios loaded, run on either backend and recorded, read
back from their bags; :func:`reproduce`, the whole of ``platoon paper``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from platoon_ros import analysis, jsonout
from platoon_ros.errors import InputError, PlatoonError
from platoon_ros.model.spec import Scenario
from platoon_ros.paper.catalogue import FIGURES, PERIODS
from platoon_ros.paper.claims import PaperResult, evaluate_claims, table1
from platoon_ros.paper.figures import make_figures
from platoon_ros.paper.report import _rel, write_report


class ExperimentFailed(PlatoonError):
    """A scenario's run on the ROS backend did not succeed (one line, exit status 1)."""


def config_dir(sub: str) -> Path:
    """``config/<sub>`` of this checkout, or of the installed package's share directory."""
    here = Path(__file__).resolve().parents[2] / "config" / sub
    if here.is_dir():
        return here
    from ament_index_python.packages import get_package_share_directory

    return Path(get_package_share_directory("platoon_ros")) / "config" / sub


def paper_config_dir() -> Path:
    """``config/paper`` of this checkout, or of the installed package's share directory."""
    return config_dir("paper")


def load_scenarios(config_dir: Path) -> dict[str, Scenario]:
    from platoon_ros.scenario import load_scenario

    files = sorted(Path(config_dir).glob("*.yaml"))
    return {s.name: s for s in (load_scenario(f) for f in files)}


def run_scenarios(scenarios: dict[str, Scenario], bag_dir: Path, backend: str, progress=print) -> dict[str, Path]:
    """Run every scenario on ``backend`` and record it to ``bag_dir/<name>``; the bag paths."""

    bags = {}
    for i, (name, s) in enumerate(scenarios.items(), 1):
        out = bag_dir / name
        from platoon_ros.runs import run_scenario

        ros: dict[str, Any] = {"progress": False} if backend == "ros" else {}
        code = run_scenario(s, out, backend, **ros).exit_status
        if code:
            raise ExperimentFailed(f"scenario {name}: the ROS runtime exited with status {code}")
        progress(f"  [{i:2d}/{len(scenarios)}] {name}: {out}")
        bags[name] = out
    return bags


def load_series(bags: dict[str, Path]) -> dict[str, analysis.Series]:
    from platoon_ros.bag import read_run

    out = {}
    for name, path in bags.items():
        run = read_run(path)
        out[name] = analysis.series(run.scenario, run.time, run.position, run.velocity, run.acceleration)
    return out


def reproduce(
    out: str | Path, backend: str = "inprocess", config_dir: Path | None = None, progress=print
) -> PaperResult:
    """Run, record, analyse and plot every experiment; write report.md, table1.csv and claims.json."""
    out = Path(out)
    scenarios = load_scenarios(config_dir or paper_config_dir())
    needed = {r for f in FIGURES for r in f.runs} | {
        f"open_{m}_a{a}_p{p}" for m in ("ovm", "povm") for a in ("1p2", "2p4") for p in PERIODS
    }
    absent = sorted(needed - scenarios.keys())
    if absent:
        raise InputError(f"paper scenarios missing: {', '.join(absent)}")
    progress(f"running {len(scenarios)} scenarios on the {backend} backend")
    bags = run_scenarios(scenarios, out / "bags", backend, progress)
    series = load_series(bags)
    metrics = {n: analysis.analyze(s) for n, s in series.items()}
    progress("drawing figures")
    figures, missing = make_figures(series, scenarios, out / "figures")
    result = PaperResult(out, evaluate_claims(metrics, scenarios), table1(metrics), figures, missing)
    write_report(result, backend)
    with open(out / "table1.csv", "w") as f:
        f.write("a,period_s,paper_m,ours_m,ratio,ovm_ours_m\n")
        for r in result.table1:
            f.write(
                f"{r['a']},{r['period_s']},{r['paper_m']},{r['ours_m']:.6f},{r['ratio']:.6f},{r['ovm_ours_m']:.6f}\n"
            )
    (out / "metrics.json").write_text(jsonout.dumps(metrics, indent=1))  # strict JSON: non-finite -> null
    (out / "claims.json").write_text(
        jsonout.dumps(
            {
                "backend": backend,
                "all_hold": result.all_hold,
                "missing_figures": missing,
                "claims": [
                    {"id": c.id, "text": c.text, "holds": c.holds, "gating": c.gating, "figures": list(c.figures)}
                    for c in result.claims
                ],
                "table1": result.table1,
                "figures": {k: [_rel(p, out) for p in v] for k, v in figures.items()},
            },
            indent=1,
        )
    )
    return result
