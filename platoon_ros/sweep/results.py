"""Reading a sweep's ``results.parquet`` back (a file from disk: bad input gets one line) and
``platoon sweep plot``'s maps."""

from __future__ import annotations

import json
import os
from pathlib import Path

from platoon_ros.sweep.spec import SweepError
from platoon_ros.untrusted import show, show_path

MAX_TABLE_BYTES = 4 << 30  # results.parquet read back at most (100 000 runs take about 10 MB)


def read(directory: str | os.PathLike) -> tuple[dict[str, list], dict]:
    """(the table's columns as lists, the sweep's metadata: name, axes, repeats, runs)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from platoon_ros.sweep.store import RESULTS

    f = Path(directory) / RESULTS
    where = f"sweep output {show_path(directory)}"
    try:
        size = f.stat().st_size
    except OSError as err:
        raise SweepError(f"{where}: no {RESULTS} ({err.strerror}); run 'platoon sweep' into it first") from None
    if size > MAX_TABLE_BYTES:
        raise SweepError(f"{where}: {RESULTS} of {size} bytes: at most {MAX_TABLE_BYTES}")
    try:
        table = pq.read_table(f)
        meta = json.loads((table.schema.metadata or {}).get(b"platoon.sweep", b"{}"))
    except (OSError, pa.ArrowException, ValueError) as err:
        raise SweepError(f"{where}: {RESULTS} cannot be read ({' '.join(str(err).split())[:200]})") from None
    if not isinstance(meta, dict) or not isinstance(meta.get("axes", []), list):
        raise SweepError(f"{where}: {RESULTS} is not a 'platoon sweep' table (no sweep metadata)")
    return table.to_pydict(), meta


def plot(directory: str | os.PathLike, metric: str, x: str | None, y: str | None) -> list[Path]:
    """Write DIR/plots/METRIC__X__Y.png and .svg (dots in the names as dashes); returns their paths."""
    from platoon_ros import outdir
    from platoon_ros.plots.sweep import sweep_map_figure
    from platoon_ros.sweep.store import COMMAND

    columns, meta = read(directory)
    axes = [a for a in meta.get("axes", []) if isinstance(a, str)]
    x = x or (axes[0] if axes else None)
    y = y or (axes[1] if len(axes) > 1 else None)
    if x is None or y is None:
        raise SweepError(f"sweep plot: the sweep has {len(axes)} axis(es); a map needs two (give --x and --y)")
    numeric = [c for c, v in columns.items() if all(e is None or isinstance(e, (int, float)) for e in v)]
    for flag, name in (("--metric", metric), ("--x", x), ("--y", y)):
        if name not in columns:
            raise SweepError(f"sweep plot: {flag} {show(name)}: no such column (known: {', '.join(columns)})")
        if name not in numeric:
            raise SweepError(f"sweep plot: {flag} {show(name)}: not a numeric column")
    # dots become dashes: the figure's suffixes are appended to the stem
    stem = Path(directory) / "plots" / "__".join(n.replace(".", "-") for n in (metric, x, y))
    paths = sweep_map_figure(stem, columns, metric, x, y)
    if (Path(directory) / outdir.MANIFEST).is_file():
        outdir.write_manifest(Path(directory), COMMAND)  # --force may remove the plots too
    return paths
