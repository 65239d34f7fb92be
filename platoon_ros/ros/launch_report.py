"""What the launcher prints at the end of a run, from the world's ``summary.json``."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any, Protocol

from platoon_ros.errors import show_ids
from platoon_ros.model.spec import Scenario


class Launch(Protocol):
    """What the report reads of the launcher's ``Run``."""

    children: dict[int, subprocess.Popen]
    world: subprocess.Popen | None
    restarts: list[tuple[list[int], int, int, int]]
    remote: Any


def remote_count(launch: Launch) -> int:
    return len(launch.remote.procs) if launch.remote is not None else 0


def _read_summary(path: Path) -> dict | None:
    """The world's summary.json, or None if it left none (killed) or an unreadable one."""
    try:
        summary = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return summary if isinstance(summary, dict) and "status" in summary else None


def _report(
    scenario: Scenario, out: Path, summary: dict | None, code: int, launch: Launch, wall: float, domain_id: int
) -> None:
    name = scenario.name
    if summary is None:
        how = f"was killed by signal {-code}" if code < 0 else f"ended with status {code}"
        print(
            f"run {name}: failed: the world process {how} before its summary; the bag {out} has no footer "
            f"(TRUNCATED: its complete chunks stay readable)",
            file=sys.stderr,
        )
        return
    status = summary["status"]
    if status == "error":
        print(f"platoon run: error: {summary['reason']}", file=sys.stderr)
        return
    dead = [
        (pid, p.returncode)
        for pid, p in launch.children.items()
        if p is not launch.world and p.poll() is not None and p.returncode not in (0, None)
    ]
    if status == "faults":
        print(f"run {name}: {summary['reason']} (exit status 3)", file=sys.stderr)
    head = (
        f"run {name}: {scenario.model.type} on the {scenario.road.type} road, "
        f"N={scenario.vehicles.count}, backend ros ({summary.get('time_mode')}, "
        f"{len(launch.children) - 1 + remote_count(launch)} vehicle process(es), ROS_DOMAIN_ID={domain_id})"
    )
    print(head)
    print("  " + _steps_line(summary, wall))
    if summary.get("faults"):
        print(
            "  faults: "
            + ", ".join(f"{k} x{c}" for k, c in summary["faults"].items())
            + "; reactions: "
            + (", ".join(f"{k} x{c}" for k, c in summary.get("reactions", {}).items()) or "none")
            + (f"; dead vehicle(s) {show_ids(summary['dead_vehicles'])}" if summary.get("dead_vehicles") else "")
            + (f"; {summary['ignored_commands']} command(s) ignored" if summary.get("ignored_commands") else "")
        )
    for ids, old, sig, new in launch.restarts:
        print(f"  restarted: vehicle(s) {show_ids(ids)}, pid {old} (signal {sig}) -> pid {new}")
    if summary.get("bag"):
        print(f"  bag: {summary['bag']} (status {status})")
    if status not in ("ok", "faults"):
        print(f"run {name}: {status}: {summary['reason']}", file=sys.stderr)
    if dead:
        print(
            "  vehicle process(es) that died or failed: " + ", ".join(f"pid {p} status {c}" for p, c in dead),
            file=sys.stderr,
        )


def _steps_line(summary: dict, wall: float) -> str:
    """Steps, times and counts; a run that never reached step 0 says so instead of printing times."""
    done, total = summary.get("steps_done", 0), summary.get("steps", -1) + 1
    run_s, rate = summary.get("wall_time_s"), summary.get("steps_per_s")
    if not done:
        return f"no step run (0/{total} steps; {wall:.2f} s with start-up)"
    timed = f" in {run_s:.2f} s ({rate or 0:.0f} steps/s; " if run_s is not None and run_s > 0 else " ("
    return (
        f"{done}/{total} steps{timed}{wall:.2f} s with start-up); "
        f"{summary['states_published']} states published; "
        f"{summary['collisions']} collision event(s), {summary['events']} event(s)"
        + (f"; {summary['held_commands']} command(s) held" if summary.get("held_commands") else "")
        + _latency_text(summary.get("command_latency"))
        + (
            f"; {summary['states_in_bag']} states in the bag"
            if summary.get("bag") and summary.get("states_in_bag", done) != done
            else ""
        )
    )


def _latency_text(latency: dict | None) -> str:
    """``; command latency p50 0.412 / p99 1.031 / max 2.807 ms`` from the summary, or ""."""
    if not isinstance(latency, dict) or latency.get("max_ms") is None:
        return ""
    return "; command latency p50 {p50_ms:.3f} / p99 {p99_ms:.3f} / max {max_ms:.3f} ms".format(**latency)
