"""The metrics of several runs side by side as fixed-width text (``platoon analyze`` of several
bags, ``platoon demo``); re-exported by ``analysis``."""

from __future__ import annotations

SUMMARY_COLUMNS = [
    ("headway_std_m", "headway std [m]"),
    ("headway_peak_to_peak_m", "peak-to-peak [m]"),
    ("min_headway_m", "min headway [m]"),
    ("collision_count", "collisions"),
    ("converge_time_s", "converge [s]"),
    ("max_abs_acceleration_mps2", "max |acc| [m/s^2]"),
    ("max_abs_jerk_mps3", "max |jerk| [m/s^3]"),
    ("growth_rate_per_s", "growth rate [1/s]"),
    ("amplification", "amplification"),
]


def comparison_table(results: list[dict], labels: list[str] | None = None) -> str:
    """Metrics of several runs side by side, one column per run, as fixed-width text."""
    labels = labels or [r["name"] for r in results]
    head = ["metric"] + list(labels)
    rows = [
        ["model"]
        + [f"{r['model']} a={r['a']:g}" + (f" b={r['b']:g}" if r["model"] in ("tovm", "fovm") else "") for r in results]
    ]
    for key, title in SUMMARY_COLUMNS:
        rows.append([title] + [_fmt(r.get(key)) for r in results])
    widths = [max(len(str(row[i])) for row in [head] + rows) for i in range(len(head))]
    lines = [
        "  ".join(str(c).ljust(w) if i == 0 else str(c).rjust(w) for i, (c, w) in enumerate(zip(row, widths)))
        for row in [head] + rows
    ]
    return "\n".join(lines)


def _fmt(value) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    return f"{value:.4g}"
