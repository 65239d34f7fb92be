#!/usr/bin/env python
"""platoon_ros benchmark: every issue-7 measurement in one run, on one machine, side by side.

    .venv/bin/python bench/run.py            # the full benchmark (about 15-20 min): RESULTS.md, results.json
    .venv/bin/python bench/run.py --quick --out /tmp/b   # tiny sizes, a few seconds per section (the smoke test)
    .venv/bin/python bench/run.py --only floor,peer      # some sections only

Sections: floor (rclpy round trip), engine (in-process engine), analysis (1-hour bag), codec
(each message's hand-written encoder/decoder against rosbags' and rclpy's serializers), peer
(SUMO + TraCI / libsumo), runtime (the ROS graph: step cost, start-up, recording), profile
(py-spy on a running graph). Every number is a median over repeats; ratios are taken between
numbers of this same run. Not a test: nothing here asserts a speed.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import sys
import time
import traceback
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import BENCH, BenchError, Measurement, measurement, median, unavailable  # noqa: E402

SECTIONS = ("floor", "engine", "analysis", "codec", "peer", "runtime", "profile")

SIZES = {
    "full": {
        "floor_trips": 1000,
        "floor_batches": 5,
        "floor_warmup": 300,
        "engine_single_steps": 6000,
        "engine_sweep_runs": 1000,
        "engine_sweep_steps": 600,
        "engine_repeats": 7,
        "engine_laws": ("povm", "ovm", "tovm", "fovm"),
        "bag_steps": 36000,
        "bag_repeats": 5,
        "codec_calls": 20000,
        "codec_repeats": 5,
        "codec_bag_states": 36000,
        "peer": [(12, 3000, 5), (100, 1500, 3)],  # (count, steps, repeats)
        # (count, vehicles per process, recording modes (interleaved), short steps, long steps, repeats)
        # (count, vehicles per process, recording modes (interleaved), short steps, long steps, repeats[,
        # environment]): the last row is the first one under the default scheduler, for comparison
        "runtime": [
            (12, 1, (False, True), 3000, 6000, 3),
            (12, 12, (False, True), 3000, 6000, 3),
            (50, 25, (True,), 1500, 3000, 2),
            (100, 50, (True,), 1000, 2000, 2),
            (100, 100, (True,), 1000, 2000, 2),
            (12, 1, (False,), 3000, 6000, 3, {"PLATOON_SCHED": "normal"}),
        ],
        "cli_steps": 3000,
        # (count, vehicles per process, steps): long enough to outlast start-up plus the attach delay
        "profile_runs": [(12, 1, 4000), (12, 12, 10000), (100, 50, 1500)],
        # (count, vehicles per process, steps, window start s, window length s): CPU time by thread
        "thread_cpu_runs": [(12, 1, 8000, 6.0, 6.0)],
    },
    "quick": {
        "floor_trips": 50,
        "floor_batches": 2,
        "floor_warmup": 20,
        "engine_single_steps": 50,
        "engine_sweep_runs": 20,
        "engine_sweep_steps": 50,
        "engine_repeats": 2,
        "engine_laws": ("povm",),
        "bag_steps": 300,
        "bag_repeats": 1,
        "codec_calls": 200,
        "codec_repeats": 1,
        "codec_bag_states": 300,
        "peer": [(12, 30, 1)],
        "runtime": [(12, 12, (False, True), 20, 40, 1), (3, 3, (False,), 20, 40, 1, {"PLATOON_SCHED": "normal"})],
        "cli_steps": 0,
        "profile_runs": [],
        "thread_cpu_runs": [(12, 12, 6000, 1.5, 0.5)],
    },
}


# ----- sections --------------------------------------------------------------------------------------------
def bench_floor(z: dict) -> list[Measurement]:
    import rclpy_floor

    rows = []
    ex = rclpy_floor.measure("executor", z["floor_trips"], z["floor_batches"], z["floor_warmup"])
    rows.append(
        measurement(
            "floor.rclpy_round_trip",
            "floor",
            "rclpy round trip, 2 processes, Float64, SingleThreadedExecutor + spin_once",
            [s * 1e3 for s in ex["round_trip_s"]],
            "ms",
            f"median of {ex['trips']} trips per batch; default Fast DDS transports",
        )
    )
    rows.append(
        measurement(
            "floor.idle_spin_once",
            "floor",
            "one SingleThreadedExecutor.spin_once, nothing ready",
            [ex["idle_spin_once_s"] * 1e6],
            "us",
        )
    )
    rows.append(
        measurement("floor.publish", "floor", "one publish of a Float64 (no subscriber)", [ex["publish_s"] * 1e6], "us")
    )
    ws = rclpy_floor.measure("waitset", z["floor_trips"], z["floor_batches"], z["floor_warmup"])
    rows.append(
        measurement(
            "floor.waitset_round_trip",
            "floor",
            "rclpy round trip, 2 processes, raw take over a WaitSet (the runtime's loop)",
            [s * 1e3 for s in ws["round_trip_s"]],
            "ms",
            "platoon_ros.ros.runtime.Waiter",
        )
    )
    return rows


def bench_engine(z: dict) -> list[Measurement]:
    import engine_bench

    rows = []
    s = engine_bench.load(engine_bench.SWEEP_FILES["povm"], z["engine_single_steps"])
    rates, steps, cpu = engine_bench.vehicle_steps_per_s(s, 1, z["engine_repeats"])
    rows.append(
        measurement(
            "engine.single",
            "engine",
            f"engine, one run, P-OVM ring N = 12, {steps} steps",
            rates,
            "vehicle-steps/s",
            f"per CPU second: {median(cpu):.3g}",
            per_cpu_second=cpu,
        )
    )
    for law in z["engine_laws"]:
        s = engine_bench.load(engine_bench.SWEEP_FILES[law], z["engine_sweep_steps"])
        rates, steps, cpu = engine_bench.vehicle_steps_per_s(s, z["engine_sweep_runs"], z["engine_repeats"])
        rows.append(
            measurement(
                f"engine.sweep_{law}",
                "engine",
                f"engine, sweep of {z['engine_sweep_runs']} runs vectorised, {law.upper()} ring N = 12, {steps} steps",
                rates,
                "vehicle-steps/s",
                f"a = linspace(0.4, 2.4); first call untimed; per CPU second: {median(cpu):.3g}",
                per_cpu_second=cpu,
            )
        )
    return rows


def bench_analysis(z: dict) -> list[Measurement]:
    import analysis_bench

    r = analysis_bench.time_analysis(z["bag_steps"], z["bag_repeats"])
    what = f"{r['states']} states x {r['vehicles']} vehicles, {r['bag_bytes'] / 1e6:.1f} MB bag"
    return [
        measurement(
            "analysis.total",
            "analysis",
            f"analyse a bag ({what}): read + metrics, in process",
            r["total_s"],
            "s",
            f"commands.analyze.analyze_bag, what 'platoon analyze' runs per bag; CPU time {median(r['cpu_s']):.3g} s",
            cpu_s=r["cpu_s"],
        ),
        measurement("analysis.read", "analysis", "  of which bag.read_run", r["read_s"], "s"),
        measurement(
            "analysis.metrics", "analysis", "  of which analysis.series + analysis.analyze", r["metrics_s"], "s"
        ),
        measurement(
            "analysis.cli",
            "analysis",
            "'platoon analyze BAG --json', the whole command",
            r["cli_s"],
            "s",
            "interpreter start-up and imports included",
        ),
    ]


def bench_codec(z: dict) -> list[Measurement]:
    import codec_bench

    rows = []
    for r in codec_bench.per_message(z["codec_calls"], z["codec_repeats"]):
        key = r["type"].split()[0].lower()
        for op in ("encode", "decode"):
            for impl in ("codec", "rosbags", "rclpy"):
                samples = r[f"{impl}_{op}"]
                label = f"{op} one {r['type']} ({r['bytes']} bytes): {impl}"
                if samples is None:
                    rows.append(unavailable(f"codec.{key}_{op}_{impl}", "codec", label, "us", "rclpy not importable"))
                else:
                    rows.append(
                        measurement(
                            f"codec.{key}_{op}_{impl}",
                            "codec",
                            label,
                            samples,
                            "us",
                            "platoon_ros.codec" if impl == "codec" else "public serializer",
                        )
                    )
    for impl, module in (("codec", "codec"), ("rosbags", "public")):
        rows.append(
            measurement(
                f"codec.first_event_{impl}",
                "codec",
                f"a fresh process's first WorldEvent, CPU: {impl} (rosbags builds its typestore then)",
                [codec_bench.first_event_cpu_s(module) for _ in range(z["codec_repeats"])],
                "s",
            )
        )
    h = codec_bench.hour_bag_decode(z["codec_bag_states"], z["codec_repeats"])
    for impl in ("codec", "rosbags"):
        rows.append(
            measurement(
                f"codec.bag_decode_{impl}",
                "codec",
                f"decode {h['states']} PlatoonStates of 12 vehicles (a 1-hour bag's states): {impl}",
                h[f"{impl}_s"],
                "s",
            )
        )
    return rows


def bench_peer(z: dict) -> list[Measurement]:
    import sumo_peer

    rows = []
    for n, steps, repeats in z["peer"]:
        s = sumo_peer.ring_scenario(n, steps)
        samples: dict[str, list[float]] = {st: [] for st in sumo_peer.STYLES}
        checks = {}
        for _ in range(repeats):
            for style in sumo_peer.STYLES:  # interleaved, so drift hits every style alike
                r = sumo_peer.run(style, s, steps)
                samples[style].append(r["step_s"] * 1e3)
                checks[style] = r.get("headways_ok")
        labels = {
            "traci": "plain per-vehicle TraCI calls",
            "traci_subscriptions": "TraCI with subscriptions",
            "libsumo": "libsumo in process, same calls",
            "libsumo_no_control": "libsumo, SUMO's own car-following, no Python control",
        }
        for style in sumo_peer.STYLES:
            rows.append(
                measurement(
                    f"peer.{style}_n{n}",
                    "peer",
                    f"SUMO ring N = {n}: {labels[style]}",
                    samples[style],
                    "ms/step",
                    f"{steps} steps; ring intact at the end: {checks[style]}",
                    count=n,
                )
            )
    return rows


def bench_runtime(z: dict) -> list[Measurement]:
    import runtime_bench

    rows = []
    for count, k, records, short, long, repeats, *env in z["runtime"]:
        procs = -(-count // k)
        env = env[0] if env else {}
        # a row under another environment says so in its key and label
        suffix = "".join(f"_{name.removeprefix('PLATOON_').lower()}_{value}" for name, value in env.items())
        told = "".join(f", {name}={value}" for name, value in env.items())
        try:
            got = runtime_bench.step_cost(count, k, records, short, long, repeats, env_extra=env)
        except Exception as err:  # one failing configuration must not hide the others
            for rec in records:
                key = f"runtime.n{count}_k{k}_{'rec' if rec else 'norec'}{suffix}"
                rows.append(
                    unavailable(
                        key,
                        "runtime",
                        f"ROS runtime lockstep N = {count}, {procs} vehicle process(es){told}",
                        "ms/step",
                        f"{type(err).__name__}: {err}",
                    )
                )
            continue
        for rec, r in got.items():
            key = f"runtime.n{count}_k{k}_{'rec' if rec else 'norec'}{suffix}"
            label = (
                f"ROS runtime lockstep N = {count}, {procs} vehicle process(es) of {k}, "
                f"{'recording' if rec else 'no recording'}{told}"
            )
            rows.append(
                measurement(
                    key,
                    "runtime",
                    label,
                    [c * 1e3 for c in r["world_step_s"]],
                    "ms/step",
                    f"world stepping time, {long} minus {short} steps; from launch-to-exit "
                    f"times {median(r['launch_step_s']) * 1e3:.3f} ms/step",
                    count=count,
                    per_process=k,
                    record=rec,
                    launch_to_exit_step_ms=[c * 1e3 for c in r["launch_step_s"]],
                    runs=r["runs"],
                )
            )
            rows.append(
                measurement(
                    key.replace("runtime.", "startup."),
                    "runtime",
                    f"start-up, launch to step 0 (N = {count}, {procs} vehicle process(es), "
                    f"{'recording' if rec else 'no recording'}{told})",
                    r["startup_s"],
                    "s",
                    "launch-to-exit minus the world's stepping time (upper bound)",
                    count=count,
                    per_process=k,
                    record=rec,
                )
            )
        if len(got) == 2:
            ratios = [100.0 * (a - b) / b for a, b in zip(got[True]["world_step_s"], got[False]["world_step_s"])]
            rows.append(
                measurement(
                    f"recording.n{count}_k{k}{suffix}",
                    "runtime",
                    f"recording cost, N = {count}, {procs} "
                    "vehicle process(es): step with / without - 1, per interleaved repeat",
                    ratios,
                    "%",
                    count=count,
                    per_process=k,
                )
            )
    if z["cli_steps"]:
        import subprocess
        import tempfile

        with tempfile.TemporaryDirectory(prefix="platoon_bench_cli-") as tmp:
            platoon = Path(sys.executable).parent / "platoon"
            cfg = Path(tmp) / "ring.yaml"
            from platoon_ros.scenario import dump

            cfg.write_text(dump(runtime_bench.scenario(12, z["cli_steps"])))
            t = time.monotonic()
            done = subprocess.run(
                [
                    str(platoon),
                    "run",
                    str(cfg),
                    "--backend",
                    "ros",
                    "--vehicles-per-process",
                    "1",
                    "--out",
                    str(Path(tmp) / "bag"),
                ],
                capture_output=True,
                text=True,
                timeout=600,
            )
            total = time.monotonic() - t
        if done.returncode == 0:
            rows.append(
                measurement(
                    "runtime.cli_n12_k1",
                    "runtime",
                    f"'platoon run --backend ros' N = 12, 12 vehicle processes, {z['cli_steps']} steps, launch to exit",
                    [total],
                    "s",
                    "the user's command, recording",
                )
            )
        else:
            rows.append(
                unavailable(
                    "runtime.cli_n12_k1",
                    "runtime",
                    "'platoon run --backend ros' N = 12",
                    "s",
                    (done.stderr.strip().splitlines() or ["?"])[-1],
                )
            )
    return rows


def bench_profile(z: dict, out_dir: Path) -> list[Measurement]:
    import profile_summary
    import runtime_bench

    rows = []
    for count, k, steps in z["profile_runs"]:
        d = out_dir / "profiles" / f"n{count}_k{k}"
        r = runtime_bench.run_graph(
            runtime_bench.scenario(count, steps), k, True, timeout=120 + steps * 0.1, profile_dir=d, profile_after=3.0
        )
        summary = {
            name: profile_summary.summarize(d / f"{name}.txt") for name in ("world", f"vehicles_{min(k, count)}")
        }
        rows.append(
            Measurement(
                f"profile.n{count}_k{k}",
                "profile",
                f"py-spy of N = {count}, {-(-count // k)} vehicle process(es), {steps} steps",
                r["world_wall_s"] / r["steps_done"] * 1e3,
                "ms/step",
                [r["world_wall_s"] / r["steps_done"] * 1e3],
                "sampled (--nonblocking, 250 Hz)",
                {"processes": summary},
            )
        )
    for count, k, steps, start, length in z["thread_cpu_runs"]:
        r = runtime_bench.run_graph(
            runtime_bench.scenario(count, steps), k, False, timeout=120 + steps * 0.1, cpu_window=(start, length)
        )
        step_ms = r["world_wall_s"] / r["steps_done"] * 1e3
        shares = r["thread_cpu"]
        rows.append(
            Measurement(
                f"threads.n{count}_k{k}",
                "profile",
                f"CPU by thread, N = {count}, {-(-count // k)} vehicle process(es), no recording: cores busy in all",
                sum(shares.values()),
                "cores",
                [sum(shares.values())],
                f"/proc CPU times over {length:g} s of the run; {step_ms:.2f} ms/step",
                {"step_ms": step_ms, "shares": shares, "vehicle_processes": -(-count // k)},
            )
        )
    return rows


# ----- targets ---------------------------------------------------------------------------------------------
def targets(rows: dict[str, Measurement]) -> list[dict]:
    def v(key):
        m = rows.get(key)
        return None if m is None else m.value

    out = []

    def add(name, value, limit, unit, better, ratio_of=None):
        met = None if value is None or limit is None else (value <= limit if better == "lower" else value >= limit)
        if met is None:
            margin = "not measured"
        elif better == "lower":
            margin = f"{value / limit:.2f}x the limit" if limit else ""
        else:
            margin = f"{value / limit:.2f}x the target" if limit else ""
        out.append(
            {
                "target": name,
                "measured": value,
                "limit": limit,
                "unit": unit,
                "met": met,
                "margin": margin,
                "ratio_of": ratio_of,
            }
        )

    floor = v("floor.rclpy_round_trip")
    n12 = v("runtime.n12_k1_rec")
    add(
        "N = 12, one process per vehicle: step <= 3 x rclpy round trip",
        n12,
        None if floor is None else 3 * floor,
        "ms/step",
        "lower",
    )
    n12g = v("runtime.n12_k12_rec")
    add(
        "N = 12, all vehicles in one process: step <= plain TraCI step (ratio <= 1)",
        n12g,
        v("peer.traci_n12"),
        "ms/step",
        "lower",
    )
    add("  next target: <= TraCI with subscriptions", n12g, v("peer.traci_subscriptions_n12"), "ms/step", "lower")
    best100 = [m for k, m in rows.items() if k.startswith("runtime.n100_") and m.value is not None]
    best = min(best100, key=lambda m: m.value) if best100 else None
    add(
        f"N = 100, grouped ({best.extra['per_process'] if best else '?'} per process): >= 125 steps/s",
        None if best is None else 1e3 / best.value,
        125.0,
        "steps/s",
        "higher",
    )
    add(
        "  against plain TraCI at N = 100 (steps/s)",
        None if best is None else 1e3 / best.value,
        None if v("peer.traci_n100") is None else 1e3 / v("peer.traci_n100"),
        "steps/s",
        "higher",
    )
    add("start-up, N = 12, one process per vehicle: < 5 s", v("startup.n12_k1_rec"), 5.0, "s", "lower")
    for k in (1, 12):
        add(
            f"recording cost, N = 12, {12 // k} vehicle process(es): < 10 % of the step",
            v(f"recording.n12_k{k}"),
            10.0,
            "%",
            "lower",
        )
    sweeps = [m for k, m in rows.items() if k.startswith("engine.sweep_") and m.value is not None]
    if sweeps:
        worst = min(sweeps, key=lambda m: m.value)
        add(
            f"engine, 1000-run sweep, slowest law ({worst.key.split('_')[-1]}): >= 3e7 vehicle-steps/s",
            worst.value,
            3e7,
            "vehicle-steps/s",
            "higher",
        )
    add("1-hour bag (36 000 x 12) analysed: < 2 s", v("analysis.total"), 2.0, "s", "lower")
    return out


def ratio_table(rows: dict[str, Measurement]) -> list[dict]:
    """Every step cost against the floor and the peer at the same N, all from this run."""
    floor = rows.get("floor.rclpy_round_trip")
    out = []
    for key, m in rows.items():
        if not key.startswith("runtime.n") or m.value is None or "count" not in m.extra:
            continue
        n = m.extra.get("count")
        peer = rows.get(f"peer.traci_n{n}")
        subs = rows.get(f"peer.traci_subscriptions_n{n}")
        lib = rows.get(f"peer.libsumo_n{n}")
        out.append(
            {
                "key": key,
                "label": m.label,
                "step_ms": m.value,
                "vs_floor": None if floor is None or floor.value is None else m.value / floor.value,
                "vs_traci": None if peer is None or peer.value is None else m.value / peer.value,
                "vs_traci_subscriptions": None if subs is None or subs.value is None else m.value / subs.value,
                "vs_libsumo": None if lib is None or lib.value is None else m.value / lib.value,
            }
        )
    return out


# ----- output ----------------------------------------------------------------------------------------------
def _fmt(x, unit: str = "") -> str:
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if unit == "vehicle-steps/s" or abs(x) >= 1e5:
        return f"{x:.3g}"
    if abs(x) >= 100:
        return f"{x:.0f}"
    if abs(x) >= 1:
        return f"{x:.2f}"
    return f"{x:.3g}"


HAND_RUN = "## Hand-run figures"  # sections written by hand into RESULTS.md: kept by every rewrite


def hand_run_sections(text: str) -> list[str]:
    """The lines of every ``## Hand-run figures ...`` section of a RESULTS.md, in their order."""
    out: list[str] = []
    keep = False
    for line in text.splitlines():
        if line.startswith("## "):
            keep = line.startswith(HAND_RUN)
        if keep:
            out.append(line)
    while out and not out[-1].strip():
        out.pop()
    return out


def write_results(path: Path, result: dict, findings: str) -> None:
    """RESULTS.md from ``result``, with the hand-run sections of the file it replaces."""
    kept = hand_run_sections(path.read_text()) if path.is_file() else []
    path.write_text(markdown(result, findings, kept))


def markdown(result: dict, findings: str, kept: list[str] | None = None) -> str:
    m = result["machine"]
    lines = [
        "# platoon_ros benchmark results",
        "",
        f"Generated by `bench/run.py{' --quick' if result['quick'] else ''}` on {result['date']} "
        f"in {result['duration_s']:.0f} s, at commit {result.get('commit', 'unknown')}. "
        "Raw numbers (every sample): `results.json`.",
        "",
        "## Machine",
        "",
        f"- CPU: {m['cpu']}, {m['cores']} cores; memory {m['memory_gib']} GiB",
        f"- OS: {m['os']}; Python {m['python']}",
        "- packages: " + ", ".join(f"{k} {v}" for k, v in m["packages"].items() if v),
        f"- load average at start: {', '.join(f'{x:.2f}' for x in m['load_average_at_start'])} "
        "(a shared machine: other engineers' tests ran concurrently; every value is a median of repeats, "
        "and comparisons are ratios between numbers of this one run)",
        "- 1-minute load average at the start and end of each section: "
        + ", ".join(f"{k} {a:.1f} -> {b:.1f}" for k, (a, b) in result.get("section_load", {}).items()),
        "",
    ]
    if kept:
        lines += [*kept, ""]
    lines += ["## Targets (issue 7)", "", "| target | measured | limit | met | margin |", "|---|---|---|---|---|"]
    for t in result["targets"]:
        met = "-" if t["met"] is None else ("**met**" if t["met"] else "**missed**")
        lines.append(
            f"| {t['target']} | {_fmt(t['measured'], t['unit'])} {t['unit']} | "
            f"{_fmt(t['limit'], t['unit'])} | {met} | {t['margin']} |"
        )
    lines += [
        "",
        "## Ratios (same run)",
        "",
        "| runtime configuration | ms/step | / rclpy floor | / TraCI plain | / TraCI subscriptions | / libsumo |",
        "|---|---|---|---|---|---|",
    ]
    for r in result["ratios"]:
        lines.append(
            f"| {r['label']} | {_fmt(r['step_ms'])} | {_fmt(r['vs_floor'])} | {_fmt(r['vs_traci'])} | "
            f"{_fmt(r['vs_traci_subscriptions'])} | {_fmt(r['vs_libsumo'])} |"
        )
    lines += [
        "",
        "## Every measurement",
        "",
        "| section | measurement | median | unit | n | range | note |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in result["measurements"]:
        s = row["samples"]
        rng = f"{_fmt(min(s), row['unit'])} - {_fmt(max(s), row['unit'])}" if len(s) > 1 else ""
        lines.append(
            f"| {row['section']} | {row['label']} | {_fmt(row['value'], row['unit'])} | {row['unit']} | "
            f"{len(s)} | {rng} | {row['note']} |"
        )
    if result["errors"]:
        lines += ["", "## Sections that failed", ""] + [f"- {e}" for e in result["errors"]]
    profiles = [r for r in result["measurements"] if r["key"].startswith("profile.")]
    if profiles:
        import profile_summary

        lines += ["", "## Profiles (py-spy, this run)", ""]
        for r in profiles:
            lines += [f"### {r['label']} ({_fmt(r['value'])} ms/step)", ""]
            for proc, summ in r["extra"]["processes"].items():
                lines += profile_summary.markdown(proc, summ) + [""]
    for r in result["measurements"]:
        if r["key"].startswith("threads.") and r["value"] is not None:
            x = r["extra"]
            lines += [
                "",
                f"### {r['label'].split(':')[0]} ({x['step_ms']:.2f} ms/step)",
                "",
                "| process, thread | share of one core | CPU per step, us | per vehicle process, us |",
                "|---|---|---|---|",
            ]
            for name, share in x["shares"].items():
                per_step = share * x["step_ms"] * 1e3
                per_proc = per_step / x["vehicle_processes"] if name.startswith("vehicle") else None
                lines.append(
                    f"| {name} | {share:.2f} | {per_step:.0f} | {'-' if per_proc is None else f'{per_proc:.0f}'} |"
                )
            lines.append(f"| all | {r['value']:.2f} (of 2 cores) | {r['value'] * x['step_ms'] * 1e3:.0f} | |")
    sweeps = BENCH / "sweep_results.json"  # bench/sweep_bench.py's last full run (issue 15)
    if sweeps.exists():
        import sweep_bench

        lines += ["", sweep_bench.BEGIN, *sweep_bench.markdown(json.loads(sweeps.read_text())), sweep_bench.END]
    if findings:
        lines += ["", findings.strip(), ""]
    return "\n".join(lines) + "\n"


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, not usage + error
        self.exit(2, f"{self.prog}: error: {message}\n")


def main(argv: list[str] | None = None) -> int:
    ap = _Parser(prog="bench/run.py", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="tiny sizes (a smoke run, numbers meaningless)")
    ap.add_argument("--only", metavar="SECTIONS", help=f"comma-separated subset of: {', '.join(SECTIONS)}")
    ap.add_argument(
        "--out",
        metavar="DIR",
        help="where RESULTS.md and results.json go (default: bench/; "
        "--quick needs it, so that a smoke run never overwrites the real results)",
    )
    ap.add_argument(
        "--render",
        action="store_true",
        help="measure nothing: rewrite RESULTS.md from the "
        "results.json already in --out (after editing bench/FINDINGS.md)",
    )
    args = ap.parse_args(argv)
    if args.render:
        out_dir = Path(args.out) if args.out else BENCH
        try:
            result = json.loads((out_dir / "results.json").read_text())
        except (OSError, ValueError) as err:
            print(f"bench/run.py: error: --render: no readable {out_dir / 'results.json'} ({err})", file=sys.stderr)
            return 2
        findings_file = BENCH / "FINDINGS.md"
        findings = findings_file.read_text() if findings_file.is_file() and not result["quick"] else ""
        write_results(out_dir / "RESULTS.md", result, findings)
        return 0
    sections = list(SECTIONS)
    if args.only:
        sections = [s.strip() for s in args.only.split(",") if s.strip()]
        bad = [s for s in sections if s not in SECTIONS]
        if bad or not sections:
            print(f"bench/run.py: error: --only {args.only!r}: sections are {', '.join(SECTIONS)}", file=sys.stderr)
            return 2
    if args.quick and not args.out:
        print("bench/run.py: error: --quick needs --out DIR (bench/RESULTS.md holds the real results)", file=sys.stderr)
        return 2
    out_dir = Path(args.out) if args.out else BENCH
    if out_dir.exists() and not out_dir.is_dir():
        print(f"bench/run.py: error: --out {str(out_dir)!r} is not a directory", file=sys.stderr)
        return 2
    out_dir.mkdir(parents=True, exist_ok=True)
    z = SIZES["quick" if args.quick else "full"]

    from machine import describe

    started = time.monotonic()
    result = {
        "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "quick": args.quick,
        "sections": sections,
        "machine": describe(),
        "sizes": _jsonable(z),
        "errors": [],
        "section_load": {},
        "commit": _commit(),
    }
    rows: list[Measurement] = []
    runners = {
        "floor": bench_floor,
        "engine": bench_engine,
        "analysis": bench_analysis,
        "codec": bench_codec,
        "peer": bench_peer,
        "runtime": bench_runtime,
        "profile": lambda zz: bench_profile(zz, out_dir),
    }
    for name in sections:
        t = time.monotonic()
        print(f"[bench] {name} ...", file=sys.stderr, flush=True)
        load_before = os.getloadavg()[0]
        try:
            got = runners[name](z)
        except (BenchError, Exception) as err:  # report and go on: one section must not lose the others
            result["errors"].append(f"{name}: {type(err).__name__}: {err}")
            print(f"[bench] {name} failed: {err}", file=sys.stderr)
            if not isinstance(err, BenchError):
                traceback.print_exc(file=sys.stderr)
            continue
        rows += got
        result["section_load"][name] = [load_before, os.getloadavg()[0]]
        for m in got:
            print(
                f"[bench]   {m.label}: {_fmt(m.value, m.unit)} {m.unit} {m.note if m.value is None else ''}",
                file=sys.stderr,
            )
        print(f"[bench] {name} done in {time.monotonic() - t:.0f} s", file=sys.stderr, flush=True)
    by_key = {m.key: m for m in rows}
    result["measurements"] = [m.as_dict() for m in rows]
    result["targets"] = targets(by_key)
    result["ratios"] = ratio_table(by_key)
    result["duration_s"] = time.monotonic() - started
    findings_file = BENCH / "FINDINGS.md"
    findings = findings_file.read_text() if findings_file.is_file() and not args.quick else ""
    (out_dir / "results.json").write_text(json.dumps(result, indent=1) + "\n")
    write_results(out_dir / "RESULTS.md", result, findings)
    print(f"[bench] wrote {out_dir / 'RESULTS.md'} and {out_dir / 'results.json'}", file=sys.stderr)
    return 1 if result["errors"] else 0


def _commit() -> str:
    """HEAD, and whether platoon_ros/ had uncommitted changes (profile line numbers refer to it)."""
    import subprocess

    try:
        head = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=BENCH.parent, capture_output=True, text=True, timeout=10
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no", "platoon_ros"],
            cwd=BENCH.parent,
            capture_output=True,
            text=True,
            timeout=10,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return head + (" (platoon_ros/ had uncommitted changes)" if dirty else "")


def _jsonable(z: dict) -> dict:
    return json.loads(json.dumps(z, default=list))


if __name__ == "__main__":
    sys.exit(main())
