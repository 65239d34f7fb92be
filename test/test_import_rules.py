"""What may import what (ARCHITECTURE.md "What may import what"), checked on the source.

Every ``import`` counts, function-local and ``TYPE_CHECKING`` ones too: a lazy import that
closes a ring is still a cycle (it only moves the failure from import time to call time).
The walk is the one of ``/work/shared/tools/import_cycles.py``, written out here so the
suite carries it; ``test_the_walk_finds_*`` show on a small package that it can fail.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent / "platoon_ros"


def module_files(root: Path) -> dict[str, Path]:
    """Dotted module name -> file, for every module of the package at ``root``."""
    mods = {}
    for f in sorted(root.rglob("*.py")):
        parts = list(f.relative_to(root.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        mods[".".join(parts)] = f
    return mods


def imported_names(mod: str, f: Path) -> set[str]:
    """Every dotted name ``mod`` imports, anywhere in the file, relative imports resolved."""
    out = set()
    for node in ast.walk(ast.parse(f.read_text(), str(f))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = mod.split(".") if f.name == "__init__.py" else mod.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)]
                prefix = ".".join(base + ([node.module] if node.module else []))
            else:
                prefix = node.module or ""
            out.add(prefix)
            out.update(f"{prefix}.{a.name}" for a in node.names)  # `from pkg import module`
    return out


def import_graph(root: Path) -> tuple[dict[str, set[str]], dict[str, set[str]]]:
    """(module -> the package's modules it imports, module -> every dotted name it imports)."""
    mods = module_files(root)
    graph, names = {}, {}
    for m, f in mods.items():
        names[m] = imported_names(m, f)
        graph[m] = set()
        for name in names[m]:
            while name and name not in mods:  # `pkg.mod.func` -> `pkg.mod`
                name = name.rpartition(".")[0]
            # a package's own __init__ (and the root package) runs before any of its modules anyway
            if name and name != m and name != root.name and not m.startswith(name + "."):
                graph[m].add(name)
    return graph, names


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    found: list[list[str]] = []

    def strong(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    limit = sys.getrecursionlimit()
    sys.setrecursionlimit(max(limit, 10_000))
    try:
        for v in sorted(graph):
            if v not in index:
                strong(v)
    finally:
        sys.setrecursionlimit(limit)
    return found


def upward_from_model(graph: dict[str, set[str]], pkg: str) -> list[tuple[str, str]]:
    """(model module, what it imports) for every import of the package outside model/ and errors."""
    model = f"{pkg}.model"
    allowed = {f"{pkg}.errors"}
    return sorted(
        (m, t)
        for m, targets in graph.items()
        if m == model or m.startswith(model + ".")
        for t in targets
        if t not in allowed and t != model and not t.startswith(model + ".")
    )


# --- the package ---------------------------------------------------------------------------------


def test_the_package_has_no_import_cycle():
    graph, _ = import_graph(PACKAGE)
    assert len(graph) > 60 and "platoon_ros.ros.world.node" in graph  # the walk saw the package
    assert cycles(graph) == []


def test_model_imports_nothing_above_it():
    """model/ is pure: of platoon_ros only model.* and the leaf errors; of the rest only numpy,
    scipy and the standard library (no ROS, no YAML)."""
    graph, names = import_graph(PACKAGE)
    assert upward_from_model(graph, "platoon_ros") == []
    outside = {n.split(".")[0] for m, ns in names.items() if m.startswith("platoon_ros.model") for n in ns}
    assert outside - set(sys.stdlib_module_names) - {"numpy", "scipy", "platoon_ros"} == set()


def test_the_leaves_import_nothing_of_the_package():
    """errors.py (the root, and ``show``) and ros/entry.py (the early signal guard, imported by the
    node modules and runtime) are leaves: they import no module of platoon_ros (entry's console
    scripts run a node module with runpy, as ``python -m`` does)."""
    graph, _ = import_graph(PACKAGE)
    assert graph["platoon_ros.errors"] == set()
    assert graph["platoon_ros.ros.entry"] == set()
    assert graph["platoon_ros.untrusted"] == {"platoon_ros.errors"}


def test_only_ros_imports_rclpy_and_the_generated_messages():
    _, names = import_graph(PACKAGE)
    ros = {
        m
        for m, ns in names.items()
        if {n.split(".")[0] for n in ns}
        & {
            "rclpy",
            "platoon_msgs",
            "std_msgs",
            "rosgraph_msgs",
            "rcl_interfaces",
            "geometry_msgs",
            "nav_msgs",
            "std_srvs",
        }
    }
    assert ros and all(m.startswith("platoon_ros.ros.") for m in ros), sorted(ros)


def test_nothing_below_commands_imports_commands_or_cli():
    """commands/ and cli.py are the top: only they import each other."""
    graph, _ = import_graph(PACKAGE)
    top = {m for m in graph if m.startswith("platoon_ros.commands") or m == "platoon_ros.cli"}
    offenders = sorted((m, t) for m, ts in graph.items() if m not in top for t in ts if t in top)
    # KNOWN VIOLATION (live.py is being rebuilt by another engineer): live._open_view raises cli.UsageError;
    # it should raise an InputError of its own (or errors.InputError)
    assert offenders == [("platoon_ros.live", "platoon_ros.cli")]


def test_the_world_side_and_the_vehicle_side_share_only_leaves():
    """A node module does not import the other side's node modules; shared names are in ros/interface.py."""
    graph, _ = import_graph(PACKAGE)
    world = {m for m in graph if m == "platoon_ros.ros.world_node" or m.startswith("platoon_ros.ros.world.")}
    vehicle = {"platoon_ros.ros.vehicle_node", "platoon_ros.ros.vehicle_controller", "platoon_ros.ros.vehicle_intake"}
    assert len(world) >= 8
    crossing = sorted((m, t) for a, b in ((world, vehicle), (vehicle, world)) for m in a for t in graph[m] if t in b)
    assert crossing == []
    assert graph["platoon_ros.ros.interface"] == set()


# --- the walk itself can fail ----------------------------------------------------------------------


def _package(root: Path, files: dict[str, str]) -> Path:
    pkg = root / "pkg"
    for rel, text in files.items():
        path = pkg / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return pkg


def test_the_walk_finds_a_cycle_closed_by_function_local_and_relative_imports(tmp_path):
    pkg = _package(
        tmp_path,
        {
            "__init__.py": "",
            "a.py": "def f():\n    from pkg.sub import b\n",  # lazy, absolute
            "sub/__init__.py": "from .. import c\n",  # relative, from a package
            "sub/b.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from ..c import thing\n",
            "c.py": "import pkg.a\n",
            "d.py": "from pkg import a\n",  # imports into the ring, not part of it
        },
    )
    graph, _ = import_graph(pkg)
    assert graph["pkg.a"] == {"pkg.sub", "pkg.sub.b"} and graph["pkg.sub.b"] == graph["pkg.sub"] == {"pkg.c"}
    assert cycles(graph) == [["pkg.a", "pkg.c", "pkg.sub", "pkg.sub.b"]]


def test_the_walk_finds_an_upward_import_from_model(tmp_path):
    pkg = _package(
        tmp_path,
        {
            "__init__.py": "",
            "errors.py": "",
            "scenario.py": "",
            "model/__init__.py": "",
            "model/ok.py": "from pkg.errors import E\nfrom pkg.model import ok2\n",
            "model/ok2.py": "",
            "model/bad.py": "def f():\n    from pkg.scenario import steps_of\n",
        },
    )
    graph, _ = import_graph(pkg)
    assert upward_from_model(graph, "pkg") == [("pkg.model.bad", "pkg.scenario")]
    assert cycles(graph) == []
