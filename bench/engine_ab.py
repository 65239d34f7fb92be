"""The in-process engine of two commits side by side: ``python bench/engine_ab.py BASE [NEW]``.

Each commit is exported (``git archive``) into a temporary directory; NEW may be ``WT`` (a copy of
the working tree's package and config, the default). Every measurement is a fresh process of the same Python with that
tree first on ``PYTHONPATH``, alternating base, new, base, new, ...; a process times ``repeats``
calls of ``engine.simulate`` after one untimed warm-up, in CPU seconds of the process
(``time.process_time``: less sensitive to other load than wall time) and in user time alone (the
system time is mostly the kernel zeroing the fresh pages of the histories, which swings with the
machine's memory pressure). The report gives the medians and the ratios new / base per case (also of
the best call of each side, the least disturbed on a shared machine), and the load average before and
after.

Cases: the sweep (1000 runs x 600 steps, N = 12, a swept) of each paper law, and single runs of
6000 steps (P-OVM, F-OVM, P-OVM on the open road, T-OVM with a delayed, jittered, lossy channel).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

CASES = {  # name -> (paper file, runs, steps, extra --set overrides)
    "sweep_povm": ("sim1_1_povm_a0p8.yaml", 1000, 600, []),
    "sweep_ovm": ("sim1_1_ovm_a0p8.yaml", 1000, 600, []),
    "sweep_tovm": ("sim1_2_tovm_a0p5_b0p1.yaml", 1000, 600, []),
    "sweep_fovm": ("sim1_3_fovm_a0p2_b0p4.yaml", 1000, 600, []),
    "single_povm": ("sim1_1_povm_a0p8.yaml", 1, 6000, []),
    "single_fovm": ("sim1_3_fovm_a0p2_b0p4.yaml", 1, 6000, []),
    "single_open_povm": ("open_povm_a1p2_p10.yaml", 1, 6000, []),
    "single_tovm_lossy": (
        "sim1_2_tovm_a0p5_b0p1.yaml",
        1,
        6000,
        ["network.leader.delay=0.3", "network.predecessor.loss=0.1", "network.leader.jitter=0.2"],
    ),
}

# Runs inside the measured tree's process: only APIs that both commits have.
CHILD = r"""
import json, resource, sys, time
import numpy as np
from platoon_ros.engine import simulate
from platoon_ros.scenario import load_scenario
runs, steps, repeats = int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[5])
sets = json.loads(sys.argv[4])
s = load_scenario(sys.argv[6], [f"simulation.duration={steps * 0.1:.1f}", *sets])
a = np.linspace(0.4, 2.4, runs) if runs > 1 else None
simulate(s, a=a)
cpu, user = [], []
for _ in range(repeats):
    c, u = time.process_time(), resource.getrusage(resource.RUSAGE_SELF).ru_utime
    r = simulate(s, a=a)
    cpu.append(time.process_time() - c)
    user.append(resource.getrusage(resource.RUSAGE_SELF).ru_utime - u)
    del r
print(json.dumps([cpu, user]))
"""


def export(commit: str, into: Path) -> Path:
    """The tree of ``commit`` (or the working tree for ``WT``) as a directory."""
    if commit == "WT":  # a snapshot, so that editing the tree while the bench runs changes nothing
        dest = into / "WT"
        for part in ("platoon_ros", "config"):
            shutil.copytree(ROOT / part, dest / part, ignore=shutil.ignore_patterns("__pycache__"))
        return dest
    dest = into / commit
    dest.mkdir()
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", commit], check=True, capture_output=True).stdout
    tar_path = into / f"{commit}.tar"
    tar_path.write_bytes(archive)
    with tarfile.open(tar_path) as tar:
        tar.extractall(dest, filter="data")
    return dest


def measure(tree: Path, case: str, repeats: int) -> list[list[float]]:
    """[process times, user times] of ``repeats`` calls, seconds."""
    paper, runs, steps, sets = CASES[case]
    env = {**os.environ, "PYTHONPATH": str(tree)}
    args = [case, str(runs), str(steps), json.dumps(sets), str(repeats), str(tree / "config" / "paper" / paper)]
    out = subprocess.run([sys.executable, "-c", CHILD, *args], env=env, cwd=tree, capture_output=True, text=True)
    if out.returncode:
        raise SystemExit(f"{tree} {case}: {out.stderr.strip().splitlines()[-1:]}")
    return json.loads(out.stdout)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("base")
    ap.add_argument("new", nargs="?", default="WT")
    ap.add_argument("--rounds", type=int, default=5, help="alternating process pairs per case")
    ap.add_argument("--repeats", type=int, default=3, help="timed calls per process")
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--json", type=Path, help="also write the figures here")
    args = ap.parse_args()
    load_before = os.getloadavg()
    report = {"base": args.base, "new": args.new, "load_before": load_before, "cases": {}}
    with tempfile.TemporaryDirectory(prefix="engine_ab_") as tmp:
        trees = {k: export(c, Path(tmp)) for k, c in (("base", args.base), ("new", args.new))}
        for case in args.cases.split(","):
            got: dict[str, list[float]] = {"base": [], "new": [], "base_user": [], "new_user": []}
            for _ in range(args.rounds):
                for side in ("base", "new"):
                    cpu, user = measure(trees[side], case, args.repeats)
                    got[side] += cpu
                    got[side + "_user"] += user
            med = {k: statistics.median(v) for k, v in got.items()}
            best = {k: min(v) for k, v in got.items()}  # the least disturbed call of each side
            ratio, user_ratio = med["new"] / med["base"], med["new_user"] / med["base_user"]
            best_ratio = best["new_user"] / best["base_user"]
            report["cases"][case] = {
                "base_s": med["base"],
                "new_s": med["new"],
                "ratio": ratio,
                "base_user_s": med["base_user"],
                "new_user_s": med["new_user"],
                "user_ratio": user_ratio,
                "best_user_ratio": best_ratio,
            }
            print(
                f"{case:20s} base {med['base'] * 1e3:8.1f} ms  new {med['new'] * 1e3:8.1f} ms  "
                f"new/base {ratio:.3f}  user time: median {user_ratio:.3f}, best {best_ratio:.3f}",
                flush=True,
            )
    report["load_after"] = os.getloadavg()
    print(f"load average before {load_before}, after {report['load_after']}")
    if args.json:
        args.json.write_text(json.dumps(report, indent=1) + "\n")


if __name__ == "__main__":
    main()
