"""The cut-ins of a SUMO run and what the degradation policy made of them (``platoon analyze``)."""

from __future__ import annotations

from typing import Any

import numpy as np

from platoon_ros.model.platoon import Platoon
from platoon_ros.model.spec import Scenario
from platoon_ros.sumo.sensed import law_for


def cut_ins(scenario: Scenario, time: np.ndarray, acceleration: np.ndarray, events: list[dict]) -> list[dict[str, Any]]:
    """One entry per cut-in: when, which vehicle, by whom, the head-to-head gap, how long the other
    vehicle stayed ahead (to its cut-out or the run's end), the closest gap then (from the cut-out;
    absent while it lasts at the end), the law the vehicle ran meanwhile (``world.cut_in_policy``)
    and its hardest braking then. ``acceleration``: (steps + 1, N)."""
    p = Platoon.from_scenario(scenario)
    policy = scenario.world.cut_in_policy
    acc = acceleration.reshape(acceleration.shape[0], -1)
    last = acc.shape[0] - 1
    out: list[dict[str, Any]] = []
    open_: dict[int, dict[str, Any]] = {}
    for e in sorted(events, key=lambda e: e["step"]):
        vid, step = int(e["vehicle_id"]), int(e["step"])
        if e["kind"] in ("cut_in", "cut_out") and vid in open_:
            done = open_.pop(vid)
            _close(done, step, time, acc)
            if e["kind"] == "cut_out":
                done["closest_gap_m"] = float(e["value"])
        if e["kind"] == "cut_in" and 1 <= vid <= p.count and step <= last:
            entry = {
                "vehicle": vid,
                "step": step,
                "time_s": float(time[min(step, last)]),
                "gap_m": float(e["value"]),
                "by": e["detail"].split(" ", 1)[0],
                "law": law_for(p, vid, False, policy)[0].name,
            }
            open_[vid] = entry
            out.append(entry)
    for entry in open_.values():
        _close(entry, last + 1, time, acc)
    return out


def _close(entry: dict[str, Any], end: int, time: np.ndarray, acc: np.ndarray) -> None:
    start = entry["step"]
    end = max(min(end, acc.shape[0]), start + 1)
    entry["duration_s"] = float((end - start) * (time[1] - time[0])) if len(time) > 1 else 0.0
    entry["min_acceleration"] = float(acc[start:end, entry["vehicle"] - 1].min())


def lines(metrics: dict, name: str) -> list[str]:
    """What ``platoon analyze`` prints about a run's cut-ins."""
    cuts = metrics.get("cut_ins")
    if cuts is None:
        return []
    out = [f"cut-ins in {name}: {len(cuts)} (world.cut_in_policy {metrics['cut_in_policy']})"]
    for c in cuts[:10]:
        out.append(
            f"  vehicle {c['vehicle']} at t = {c['time_s']:.1f} s by {c['by']} (gap {c['gap_m']:.1f} m), "
            f"{c['duration_s']:.1f} s ahead"
            + (f", closest {c['closest_gap_m']:.1f} m" if "closest_gap_m" in c else " (still at the end)")
            + f"; ran {c['law']}, hardest braking {c['min_acceleration']:.2f} m/s^2"
        )
    if len(cuts) > 10:
        out.append(f"  ... {len(cuts) - 10} more")
    return out
