"""A small study with the Python API: does looking to the leader (P-OVM) damp the ring's
stop-and-go waves that plain OVM grows, across driver sensitivities?

For each model and sensitivity a, the ring scenario is run in process, its headway deviation's
growth rate measured (``api.analyze``, what ``platoon analyze --json`` prints) and set beside the
linear prediction, the largest real part of the linearised ring (``api.stability``, what
``platoon stability --json`` prints). Numbers are printed with repr() so they can be compared
exactly::

    python examples/experiment.py                 # a = 0.6, 1.0, 1.4 for ovm and povm
    python examples/experiment.py --a 0.8,1.6 --out runs/study   # keep each run's bag
    python examples/experiment.py --sweep runs/study_sweep       # the same study as one api.sweep

With ``--sweep DIR`` the runs are one sweep (``api.sweep``: axes model.type x model.a on a local
Dask cluster of ``--workers`` processes, the table in DIR/results.parquet) instead of a loop of
``api.run``; the rows printed are the same.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from platoon_ros import api
from platoon_ros.errors import PlatoonError

SCENARIO = Path(__file__).resolve().parents[1] / "config" / "ring_povm.yaml"
COLUMNS = ("model", "a", "b", "growth_rate_per_s", "measured", "max_real_part", "predicted")


def study(scenario: str | Path, models: list[str], sensitivities: list[float], out: Path | None) -> list[dict]:
    rows = []
    for model in models:
        for a in sensitivities:
            s = api.load_scenario(scenario, {"model.type": model, "model.a": a})
            run = api.run(s, out=None if out is None else out / f"{model}_a{a:g}")
            m = api.analyze(run)
            c = api.stability(s)["continuous"]
            rows.append(row(s, m["growth_rate_per_s"], m["stable"], c["max_real_part"], c["verdict"]))
    return rows


def sweep_study(
    scenario: str | Path, models: list[str], sensitivities: list[float], out: Path, workers: int
) -> list[dict]:
    """The same rows from one sweep: every run's metrics and linear verdict are columns of its table."""
    done = api.sweep(
        {"scenario": str(scenario), "axes": {"model.type": models, "model.a": sensitivities}},
        out,
        workers=workers,
        force=True,
    )
    rows = []
    for r in done.rows():  # run order: model.type outer, model.a inner (the last axis varies fastest)
        s = api.load_scenario(scenario, {"model.type": r["model.type"], "model.a": r["model.a"]})
        rows.append(row(s, r["growth_rate_per_s"], r["stable"], r["linear_max_real_part_per_s"], r["linear_verdict"]))
    return rows


def row(s: api.Scenario, growth: float, stable: bool | None, max_real_part: float, predicted: str) -> dict:
    """One printed row: the run's scenario, its measured growth and verdict, the linear prediction."""
    return {
        "model": s.model.type,
        "a": s.model.params["a"],
        "b": s.model.params.get("b", 0.0),
        "growth_rate_per_s": growth,
        "measured": {True: "stable", False: "unstable", None: "neutral"}[stable],
        "max_real_part": max_real_part,
        "predicted": predicted,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default=str(SCENARIO), help="a ring scenario (default: %(default)s)")
    parser.add_argument("--a", default="0.6,1.0,1.4", help="comma-separated sensitivities (default: %(default)s)")
    parser.add_argument("--models", default="ovm,povm", help="comma-separated models (default: %(default)s)")
    parser.add_argument("--out", type=Path, help="keep each run's bag under this directory")
    parser.add_argument("--sweep", type=Path, metavar="DIR", help="run the study as one api.sweep into DIR")
    parser.add_argument("--workers", type=int, default=1, help="--sweep: local Dask workers (default: %(default)s)")
    args = parser.parse_args(argv)
    try:
        sensitivities = [float(x) for x in args.a.split(",")]
    except ValueError:
        print(f"experiment: error: --a {args.a!r}: must be comma-separated numbers", file=sys.stderr)
        return 2
    try:
        models = args.models.split(",")
        if args.sweep is not None:
            rows = sweep_study(args.scenario, models, sensitivities, args.sweep, args.workers)
        else:
            rows = study(args.scenario, models, sensitivities, args.out)
    except PlatoonError as err:  # bad input: exit 2, anything else the project raises: 1
        from platoon_ros.errors import InputError

        print(f"experiment: error: {err}", file=sys.stderr)
        return 2 if isinstance(err, InputError) else 1
    print("\t".join(COLUMNS))
    for r in rows:
        print("\t".join(repr(r[c]) if isinstance(r[c], float) else str(r[c]) for c in COLUMNS))
    return 0


if __name__ == "__main__":
    sys.exit(main())
