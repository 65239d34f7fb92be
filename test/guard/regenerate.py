"""Write ``engine_bits.json``: run once, at the commit whose behaviour the guard pins.

    .venv/bin/python test/guard/regenerate.py     # from the repository root

It records the commit, the machine signature (``cases.machine()``) and one digest per case.
Never regenerate to make a red guard green: a changed digest is a changed result.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import cases  # noqa: E402


def main() -> None:
    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=HERE).stdout.strip()
    out = {"commit": commit, "machine": cases.machine(), "digests": {n: cases.run_case(n) for n in cases.CASES}}
    (HERE / "engine_bits.json").write_text(json.dumps(out, indent=1, sort_keys=True) + "\n")
    print(f"{len(out['digests'])} cases at {commit[:12]}")


if __name__ == "__main__":
    main()
