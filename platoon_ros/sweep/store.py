"""The sweep's output directory: ``sweep.json`` (what the batches are computed from),
``batches/bNNNNNN.parquet`` (one per completed batch: a resumed sweep skips them),
``results.parquet`` (one row per run), ``bags/run-NNNNNN/`` (``--keep-bags``) and the
manifest of everything written (``outdir``: ``--force`` removes only that).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from platoon_ros import outdir
from platoon_ros.sweep.plan import Plan, yaml_text
from platoon_ros.sweep.spec import SweepError
from platoon_ros.sweep.work import COMPUTED, METRICS

COMMAND = "sweep"
STATE = "sweep.json"
RESULTS = "results.parquet"
BATCHES = "batches"
_TYPES = {"run": pa.int64(), "repeat": pa.int64(), "seed": pa.int64(), "scenario_hash": pa.string()}
_TYPES.update((m, pa.float64()) for m in METRICS)
_TYPES.update(collision_count=pa.int64(), stable=pa.bool_())
_TYPES.update((c, pa.string()) for c in ("linear_verdict", "linear_discrete_verdict"))
_TYPES.update((c, pa.float64()) for c in ("linear_max_real_part_per_s", "linear_discrete_growth_rate_per_s"))
_TYPES["linear_string_stable"] = pa.bool_()
BATCH_SCHEMA = pa.schema([(c, _TYPES[c]) for c in COMPUTED])


def batch_path(root: Path, index: int) -> Path:
    return root / BATCHES / f"b{index:06d}.parquet"


def prepare(out: str | os.PathLike, plan: Plan, force: bool) -> tuple[Path, set[int]]:
    """DIR ready for the plan, and the batches already stored there (a resumed sweep)."""
    fingerprint = plan.fingerprint()
    path = outdir.check_target(out)
    state = path / STATE
    if path.is_dir() and any(path.iterdir()) and not force:
        if not state.is_file():
            raise outdir.OutDirError(
                f"--out {out}: directory is not empty and holds no sweep (use --force to replace an earlier "
                "'platoon sweep' output)"
            )
        try:
            held = json.loads(state.read_text())["fingerprint"]
        except (OSError, ValueError, KeyError, TypeError):
            held = None
        if held != fingerprint:
            raise outdir.OutDirError(
                f"--out {out}: holds a different sweep (use --force to replace it, or another --out)"
            )
        return path, _stored(path, plan)
    path = outdir.prepare_tree(out, force, COMMAND)
    (path / BATCHES).mkdir()
    _write_atomic(
        state,
        (
            json.dumps({"fingerprint": fingerprint, "runs": plan.runs, "batches": len(plan.batches)}, indent=1) + "\n"
        ).encode(),
    )
    outdir.write_manifest(path, COMMAND)
    return path, set()


def _stored(path: Path, plan: Plan) -> set[int]:
    """Batches whose file is complete: it reads back with the batch's runs."""
    done = set()
    for i, runs in enumerate(plan.batches):
        f = batch_path(path, i)
        if not f.is_file():
            continue
        try:
            got = pq.read_table(f, columns=["run"]).column("run").to_pylist()
        except (OSError, pa.ArrowException):
            continue  # cut short: computed again, and replaced
        if got == list(runs):
            done.add(i)
    return done


def write_batch(path: Path, index: int, columns: dict[str, list]) -> None:
    try:
        table = pa.Table.from_pydict({c: columns[c] for c in COMPUTED}, schema=BATCH_SCHEMA)
    except (pa.ArrowException, TypeError, ValueError, OverflowError) as err:  # values of the wrong types
        raise SweepError(f"batch {index}: the cluster's answer does not fit the table ({err})") from None
    f = batch_path(path, index)
    tmp = f.with_name(f.name + ".tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, f)
    outdir.write_manifest(path, COMMAND)


def axis_array(values: list) -> pa.Array:
    """An axis column: numbers as float64 (int64 if all whole), booleans as bool, anything else as
    its ``--set`` text."""
    if all(isinstance(v, bool) for v in values):
        return pa.array(values, pa.bool_())
    if all(isinstance(v, int) and not isinstance(v, bool) for v in values):
        return pa.array(values, pa.int64())
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        return pa.array([float(v) for v in values], pa.float64())
    return pa.array([v if isinstance(v, str) else yaml_text(v) for v in values], pa.string())


def write_results(path: Path, plan: Plan) -> Path:
    """``results.parquet``: every batch's rows in run order, the axis columns after ``run``."""
    parts = [pq.read_table(batch_path(path, i), schema=BATCH_SCHEMA) for i in range(len(plan.batches))]
    table = pa.concat_tables(parts) if parts else BATCH_SCHEMA.empty_table()
    table = table.sort_by("run")
    runs = table.column("run").to_pylist()
    if runs != list(range(plan.runs)):
        raise SweepError(f"--out {path}: the stored batches do not hold every run; run again with --force")
    for j, key in reversed(list(enumerate(plan.columns))):
        table = table.add_column(1, key, axis_array([plan.point_of(r)[0][j] for r in runs]))
    meta = {
        b"platoon.sweep": json.dumps(
            {"name": plan.spec.name, "axes": list(plan.columns), "repeats": plan.spec.repeats, "runs": plan.runs}
        ).encode()
    }
    table = table.replace_schema_metadata(meta)
    f = path / RESULTS
    tmp = f.with_name(f.name + ".tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, f)
    return f


def _write_atomic(f: Path, data: bytes) -> None:
    tmp = f.with_name(f.name + ".tmp")
    tmp.write_bytes(data)
    os.replace(tmp, f)
