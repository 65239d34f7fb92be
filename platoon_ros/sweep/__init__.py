"""Parameter sweeps and Monte Carlo on Dask (``platoon sweep``): docs/guide/sweeps.md.

``sweep(SWEEP.yaml, DIR, workers=..., scheduler=..., keep_bags=..., force=...) -> SweepOutcome``
runs a sweep file into DIR (``DIR/results.parquet``, a row per run), as the command does.
Both are imported on first use: a Dask worker imports ``sweep.work`` alone (not the client's
pyarrow and distributed client code).
"""

from __future__ import annotations

from typing import Any

__all__ = ["SweepOutcome", "sweep"]


def __getattr__(name: str) -> Any:
    if name in __all__:
        from platoon_ros.sweep import driver

        return getattr(driver, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
