"""The ROS runtime of two commits side by side, in one run: ``platoon run --backend ros`` of each,
alternating A, B, A, B ... on the same machine, medians of the repeats, and B / A ratios.

    .venv/bin/python bench/ab_runtime.py [--a 4c2e78a] [--b HEAD] [--repeats 5] [--steps 1000]
        [--config 12x1 --config 12x12 --config 100x50] [--json out.json]

Each commit is exported with ``git archive`` into a temporary directory (no worktree, nothing in
the repository changes) and run with that directory first on ``PYTHONPATH``: the same venv, the
same CLI. A commit whose messages need a private ``platoon_msgs`` build (``build/prefix`` of this
checkout, see docs/design/testing.md) gets it when ``--b-build`` names it; the other side runs on
the venv's own build. The run's stepping time (the world's, step 0 to the last, from the steps
line both commits print) gives ms per step; the CPU seconds of the whole process tree (start-up
included: launcher, world, vehicles, from ``getrusage``) are kept beside it, since on a loaded
machine wall-clock figures measure the neighbours. Configurations are ``NxK``: N vehicles, K per
vehicle process. Every run records its bag (both commits always do), into a temporary directory.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import shlex
import shutil
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
PLATOON = Path(sys.executable).with_name("platoon")
PRIVATE_VARS = ("PYTHONPATH", "LD_LIBRARY_PATH", "AMENT_PREFIX_PATH", "_ROS_WHEELS_BOOTSTRAP_COMPLETE")
STEPS_LINE = re.compile(r"(\d+)/(\d+) steps in ([\d.]+) s")


def export(commit: str, into: Path) -> Path:
    """The tree of ``commit`` as files under ``into/<sha>``."""
    sha = subprocess.run(["git", "-C", str(REPO), "rev-parse", commit], capture_output=True, text=True, check=True)
    sha = sha.stdout.strip()
    out = into / sha[:10]
    out.mkdir()
    with tempfile.TemporaryFile() as f:
        subprocess.run(["git", "-C", str(REPO), "archive", "--format=tar", sha], stdout=f, check=True)
        f.seek(0)
        with tarfile.open(fileobj=f) as tar:
            tar.extractall(out, filter="data")
    # bytecode written once, as an installed package has it: with PYTHONDONTWRITEBYTECODE set, every
    # process of a run would compile the tree again (start-up CPU that grows with the module count)
    subprocess.run([sys.executable, "-m", "compileall", "-q", str(out / "platoon_ros")], check=True)
    return out


def side_env(tree: Path, build: Path | None) -> dict[str, str]:
    """The environment of one side: its tree first on PYTHONPATH. Without ``build``, the venv's
    own ``platoon_msgs`` (its bootstrap sets the library paths, so none of a private build leaks
    in); with it, the environment its ``env.sh`` (next to the prefix) sets, and the tree before
    its site-packages."""
    base = {k: v for k, v in os.environ.items() if k not in PRIVATE_VARS}
    if build is not None:
        script = build.parent / "env.sh"
        dump = subprocess.run(
            ["bash", "-c", f". {shlex.quote(str(script))} && env -0"], env=base, capture_output=True, check=True
        )
        base = dict(item.split("=", 1) for item in dump.stdout.decode().split("\0") if "=" in item)
    site = [p for p in base.get("PYTHONPATH", "").split(":") if build is not None and p.startswith(str(build))]
    base["PYTHONPATH"] = ":".join([str(tree), *site])
    base["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    base.pop("ROS_DOMAIN_ID", None)  # each run takes a free domain from the allocator and locks it
    return base


def ring_run_argv(tree: Path, count: int, per_process: int, steps: int, out: Path) -> list[str]:
    """``platoon run`` of the paper's OVM ring at N = ``count`` (L = 22 N), lockstep, recording
    into ``out``, ``per_process`` vehicles a process (also bench/large_graph.py)."""
    scenario = tree / "config" / "paper" / "sim1_1_ovm_a2p4.yaml"
    sets = [f"vehicles.count={count}", f"road.length={22.0 * count}", f"simulation.duration={steps * 0.1:.1f}"]
    return [
        str(PLATOON),
        "run",
        str(scenario),
        "--backend",
        "ros",
        *(x for item in [*sets, "simulation.time_mode=lockstep"] for x in ("--set", item)),
        "--vehicles-per-process",
        str(per_process),
        "--no-progress",
        "--out",
        str(out),
    ]


def one_run(tree: Path, env: dict, count: int, per_process: int, steps: int, out: Path) -> dict:
    """One ``platoon run --backend ros``: ms per step (the world's stepping time) and CPU seconds."""
    argv = ring_run_argv(tree, count, per_process, steps, out)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.monotonic()
    # cwd: the node processes start with ``python -m``, which puts the working directory first on sys.path
    proc = subprocess.run(argv, env=env, cwd=tree, capture_output=True, text=True, timeout=1800)
    wall = time.monotonic() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    m = STEPS_LINE.search(proc.stdout)
    if proc.returncode != 0 or m is None or int(m.group(1)) != int(m.group(2)):
        tail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        kept = keep_failed(out, proc)
        raise SystemExit(
            f"ab_runtime: {tree.name} N={count}x{per_process}: exit {proc.returncode}: {tail}"
            f" (bag and output kept in {kept})"
        )
    done, stepping = int(m.group(1)), float(m.group(3))
    cpu = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    return {"ms_per_step": stepping / done * 1e3, "cpu_s": cpu, "wall_s": wall}


def keep_failed(out: Path, proc: subprocess.CompletedProcess) -> Path:
    """A failed run's bag and output, moved out of the temporary directory (which is removed on
    exit): its events name the step and the vehicles, which is what finding a stall needs."""
    kept = Path(tempfile.mkdtemp(prefix="platoon_ab-failed-"))
    if out.exists():
        shutil.move(str(out), kept / out.name)
    (kept / "stdout.txt").write_text(proc.stdout)
    (kept / "stderr.txt").write_text(proc.stderr)
    return kept


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--a", default="4c2e78a", help="commit A (default: 4c2e78a, before the kernel rebuild)")
    ap.add_argument("--b", default="HEAD", help="commit B (default: HEAD)")
    ap.add_argument(
        "--b-build",
        type=Path,
        default=REPO / "build" / "prefix" if (REPO / "build" / "prefix").is_dir() else None,
        help="a private platoon_msgs prefix for B (default: build/prefix if present)",
    )
    ap.add_argument("--a-build", type=Path, default=None, help="a private platoon_msgs prefix for A (default: none)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--steps", type=int, default=1000, help="steps per run (dt 0.1)")
    ap.add_argument(
        "--short",
        type=int,
        default=0,
        help="also run this many steps after each long run: CPU per step = CPU difference / step difference "
        "(start-up cancels); 0: no short runs",
    )
    ap.add_argument("--config", action="append", default=None, metavar="NxK")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    configs = [tuple(int(x) for x in c.split("x")) for c in (args.config or ["12x1", "12x12", "100x50"])]
    results: dict[str, dict] = {}
    with tempfile.TemporaryDirectory(prefix="platoon_ab-") as tmp_name:
        tmp = Path(tmp_name)
        trees = {"A": export(args.a, tmp), "B": export(args.b, tmp)}
        envs = {"A": side_env(trees["A"], args.a_build), "B": side_env(trees["B"], args.b_build)}
        print(f"A = {args.a} ({trees['A'].name}), B = {args.b} ({trees['B'].name}); load {os.getloadavg()}")
        for count, per in configs:
            key = f"N={count}, {per} per process"
            runs: dict[str, list[dict]] = {"A": [], "B": []}
            for r in range(args.repeats):
                for side in ("A", "B") if r % 2 == 0 else ("B", "A"):  # alternate who goes first
                    out = tmp / f"bag-{side}-{count}-{per}-{r}"
                    got = one_run(trees[side], envs[side], count, per, args.steps, out)
                    subprocess.run(["rm", "-rf", str(out)], check=False)  # a bag this script wrote
                    if args.short:
                        short = one_run(trees[side], envs[side], count, per, args.short, out)
                        subprocess.run(["rm", "-rf", str(out)], check=False)
                        got["cpu_ms_per_step"] = (got["cpu_s"] - short["cpu_s"]) / (args.steps - args.short) * 1e3
                        got["startup_cpu_s"] = short["cpu_s"] - got["cpu_ms_per_step"] / 1e3 * (args.short + 1)
                    runs[side].append(got)
            row = {side: {k: statistics.median(x[k] for x in runs[side]) for k in runs[side][0]} for side in runs}
            row["ratio_ms_per_step"] = row["B"]["ms_per_step"] / row["A"]["ms_per_step"]
            row["ratio_cpu"] = row["B"]["cpu_s"] / row["A"]["cpu_s"]
            if args.short:
                row["ratio_cpu_per_step"] = row["B"]["cpu_ms_per_step"] / row["A"]["cpu_ms_per_step"]
                print(
                    f"{key}: CPU per step A {row['A']['cpu_ms_per_step']:.3f} ms,"
                    f" B {row['B']['cpu_ms_per_step']:.3f} ms,"
                    f" B/A {row['ratio_cpu_per_step']:.3f}; start-up CPU A {row['A']['startup_cpu_s']:.2f} s,"
                    f" B {row['B']['startup_cpu_s']:.2f} s",
                    flush=True,
                )
            row["samples"] = runs
            results[key] = row
            print(
                f"{key}: A {row['A']['ms_per_step']:.3f} ms/step, {row['A']['cpu_s']:.1f} s CPU; "
                f"B {row['B']['ms_per_step']:.3f} ms/step, {row['B']['cpu_s']:.1f} s CPU; "
                f"B/A {row['ratio_ms_per_step']:.3f} (step), {row['ratio_cpu']:.3f} (CPU); "
                f"load {os.getloadavg()[0]:.1f}",
                flush=True,
            )
    if args.json:
        args.json.write_text(json.dumps({"a": args.a, "b": args.b, "steps": args.steps, "results": results}, indent=1))


if __name__ == "__main__":
    main()
