"""Shared fixtures: the repository paths and a runner for the ``platoon`` CLI as a user calls it."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

# One BLAS thread for the suite and every process it starts: an eigenvalue computed with 2 OpenBLAS
# threads differs in its last bits from one computed with 1 (seen: the CLI's CACC analysis against the
# library's, after a Dask test had set OMP_NUM_THREADS=1 for what the suite started next). Set before
# numpy is imported, or it has no effect.
assert "numpy" not in sys.modules, "test/conftest.py must run before numpy is imported"
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import pytest  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
CONFIG = REPO / "config"
PAPER = CONFIG / "paper"
VENV_BIN = Path(sys.executable).parent


def platoon_cli(*args: str, timeout: float = 120, env: dict | None = None) -> subprocess.CompletedProcess:
    """Run ``.venv/bin/platoon ARGS`` in a subprocess, capturing its output."""
    full_env = dict(os.environ)
    full_env.update(env or {})
    return subprocess.run(
        [str(VENV_BIN / "platoon"), *args], capture_output=True, text=True, timeout=timeout, env=full_env
    )


@pytest.fixture
def paper_dir() -> Path:
    return PAPER


def pytest_runtest_logreport(report):
    """CI's one rerun (`.ci/run`): each failed test's node id, appended to $PLATOON_FAILED_FILE."""
    path = os.environ.get("PLATOON_FAILED_FILE")
    if path and report.failed:
        with open(path, "a", encoding="utf-8") as f:
            f.write(report.nodeid + "\n")
