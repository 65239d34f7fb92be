"""Where a process's time goes, from py-spy's raw output (``stack;stack;... count`` lines).

Each sample is charged to its innermost Python frame and line (``own``: py-spy without --native
shows time in a C call, such as an rclpy publish or wait, on the Python line that made it), and
to every project function on its stack (``inclusive``).
"""

from __future__ import annotations

import re
from collections import Counter
from pathlib import Path

_FRAME = re.compile(r"^(?P<func>.*?) \((?P<file>[^():]*?)(?::(?P<line>\d+))?\)$")


def _short(frame: str) -> tuple[str, str, str]:
    """(function, short file, line) of one py-spy frame."""
    m = _FRAME.match(frame.strip())
    if not m:
        return frame.strip(), "", ""
    f = m.group("file")
    for marker in ("platoon_ros/", "rclpy/", "site-packages/", "python3.11/"):
        if marker in f:
            f = f[f.index(marker) :].replace("site-packages/", "")
            break
    return m.group("func"), f, m.group("line") or ""


def summarize(path: Path, top: int = 12) -> dict:
    """{samples, own: [(share, function, file)], inclusive: [...]} of one raw py-spy file."""
    own, incl = Counter(), Counter()
    total = 0
    if not Path(path).is_file():
        return {"samples": 0, "own": [], "inclusive": [], "error": f"no profile at {path}"}
    for line in Path(path).read_text().splitlines():
        if not line.strip():
            continue
        stack, _, count = line.rpartition(" ")
        try:
            n = int(count)
        except ValueError:
            continue
        frames = [
            _short(f) for f in stack.split(";") if f and not f.startswith("process ") and not f.startswith("thread ")
        ]
        if not frames:
            continue
        total += n
        func, file, line = frames[-1]
        own[f"{func} ({file}:{line})"] += n  # the line tells which C call (publish, wait, take) it sat in
        seen = set()
        for func, file, _line in frames:
            if "platoon_ros/" in file and func not in (
                "main",
                "main_exit",
                "<module>",
                "_run_module_as_main",
                "_run_code",
            ):
                label = f"{func} ({file})"
                if label not in seen:
                    incl[label] += n
                    seen.add(label)
    share = (lambda c: [(round(100.0 * v / total, 1), k) for k, v in c.most_common(top)]) if total else (lambda c: [])
    return {"samples": total, "own": share(own), "inclusive": share(incl)}


def markdown(name: str, s: dict) -> list[str]:
    if not s.get("samples"):
        return [f"- {name}: no samples ({s.get('error', 'empty profile')})"]
    lines = [
        f"**{name}** ({s['samples']} samples): where the samples were (innermost frame) | "
        "and inclusive time of the project's functions",
        "",
        "| own % | innermost frame | incl. % | project function (inclusive) |",
        "|---|---|---|---|",
    ]
    rows = max(len(s["own"]), len(s["inclusive"]))
    for i in range(rows):
        o = s["own"][i] if i < len(s["own"]) else ("", "")
        c = s["inclusive"][i] if i < len(s["inclusive"]) else ("", "")
        lines.append(f"| {o[0]} | `{o[1]}` | {c[0]} | `{c[1]}` |" if o[1] or c[1] else "")
    return lines
