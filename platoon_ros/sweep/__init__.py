"""Parameter sweeps and Monte Carlo on Dask (``platoon sweep``): docs/guide/sweeps.md.

``sweep(SWEEP.yaml, DIR, workers=..., scheduler=..., keep_bags=..., force=...) -> SweepOutcome``
runs a sweep file into DIR (``DIR/results.parquet``, a row per run), as the command does.
"""

from platoon_ros.sweep.driver import SweepOutcome, sweep

__all__ = ["SweepOutcome", "sweep"]
