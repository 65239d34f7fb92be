"""The documentation against the code: the references list what the code defines, links resolve.

Each check reads the names from the code (scenario defaults, node parameters, topic constants and
functions, the controller registry, the event kinds the sources emit) and looks for them where the
docs say they are documented, so a doc that drifts from the code fails here.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DOCS = REPO / "docs"

# Files other engineers are writing in parallel. Links to them are allowed while they do not exist;
# once a file exists its links are checked like any other. Remove this set after the merge.
PENDING_DOCS = {
    "docs/guide/bags.md",
    "docs/reference/input-limits.md",
    "docs/design/network-input.md",
    "docs/design/world-intake.md",
    "docs/design/testing.md",
    "docs/guide/writing-a-controller.md",
}

README_MAX_LINES = 200


def _read(rel: str) -> str:
    return (REPO / rel).read_text(encoding="utf-8")


def _section(text: str, heading: str) -> str:
    """The body of the section under ``heading`` (a whole heading line) up to the next heading of
    the same or a higher level (lines inside fenced code are not headings)."""
    level = len(heading) - len(heading.lstrip("#"))
    lines = text.splitlines()
    start = lines.index(heading) + 1
    fenced = False
    for n in range(start, len(lines)):
        if lines[n].startswith("```"):
            fenced = not fenced
        m = re.match(r"^(#+) ", lines[n])
        if m and not fenced and len(m.group(1)) <= level:
            return "\n".join(lines[start:n])
    return "\n".join(lines[start:])


def _rows(text: str) -> dict[str, list[str]]:
    """Table rows by their first cell: ``| `name` | a | b |`` -> {"name": ["a", "b"]} (first cells
    holding one backticked name only)."""
    out = {}
    for line in text.splitlines():
        m = re.match(r"^\| `([^`|]+)`\s+\|(.*)\|\s*$", line)
        if m:
            out[m.group(1)] = [c.strip() for c in m.group(2).split("|")]
    return out


def _dotted_leaves(tree: dict, prefix: str = "") -> list[str]:
    out = []
    for key, value in tree.items():
        name = f"{prefix}.{key}" if prefix else key
        out += _dotted_leaves(value, name) if isinstance(value, dict) and value else [name]
    return out


# --- scenario schema ---------------------------------------------------------------------------


def _render_default(value) -> str:
    if isinstance(value, str):
        return f"`{value}`" if value else '`""`'
    return f"`{value!r}`" if isinstance(value, list) else repr(value)


def test_every_scenario_key_is_in_the_schema_with_its_default():
    from platoon_ros import scenario

    doc = _read("docs/reference/scenario-schema.md")
    rows = _rows(_section(doc, "## Top level"))
    leaves = _dotted_leaves(scenario.DEFAULTS)
    assert len(leaves) > 25  # the model section is the controller's own (docs/reference/controllers.md)
    missing = [k for k in leaves if k not in rows]
    assert not missing, f"docs/reference/scenario-schema.md 'Top level' has no row for {missing}"
    for key in leaves:
        default = _dotted_get(scenario.DEFAULTS, key)
        cells = rows[key]
        if default is None:
            assert "derived" in cells[1] or "stem" in cells[1], f"{key}: default cell {cells[1]!r} says neither"
        else:
            assert cells[1].startswith(_render_default(default)), f"{key}: default {default!r} vs {cells[1]!r}"
    assert not set(rows) - set(leaves), f"rows for keys the scenario does not have: {set(rows) - set(leaves)}"


def _dotted_get(tree: dict, dotted: str):
    for part in dotted.split("."):
        tree = tree[part]
    return tree


def test_every_typed_key_and_fault_key_is_in_the_schema():
    from platoon_ros import scenario
    from platoon_ros.model import faults

    doc = _read("docs/reference/scenario-schema.md")
    ov = _rows(_section(doc, "## `optimal_velocity`"))
    for kind, keys in scenario._OV_KEYS.items():
        assert kind in ov, f"optimal_velocity type {kind!r} has no row"
        for k, default in keys.items():
            if k != "type":
                assert f"`optimal_velocity.{k}`" in ov[kind][0], f"optimal_velocity.{k} ({kind}) missing"
    leader = _rows(_section(doc, "## `leader`"))
    for kind, keys in scenario._LEADER_KEYS.items():
        assert kind in leader, f"leader type {kind!r} has no row"
        for k in keys:
            if k != "type":
                assert f"`leader.{k}`" in leader[kind][0], f"leader.{k} ({kind}) missing"
    dist = _rows(_section(doc, "## `disturbances[n]`"))
    assert set(dist) == scenario._DISTURBANCE_KEYS
    fault_rows = _rows(_section(doc, "## `faults[n]`"))
    assert set(fault_rows) == set(faults.FAULT_KINDS)
    for kind, keys in faults._KIND_KEYS.items():
        for k in keys:
            assert f"`{k}`" in fault_rows[kind][0], f"faults kind {kind}: key {k!r} not in its row"
    corrupt = " ".join(fault_rows["corrupt"])
    for value in faults.CORRUPTIONS:
        assert f"`{value}`" in corrupt, f"corrupt value {value!r} not documented"


# --- ROS parameters ----------------------------------------------------------------------------


class _RecordingNode:
    """Stands in for an rclpy node: records what the vehicle node's declare_parameters declares."""

    def __init__(self):
        self.declared = {}

    def declare_parameter(self, name, value, descriptor):
        self.declared[name] = (value, descriptor)

    def get_parameter(self, name):
        class _P:
            value = self.declared[name][0]

        return _P()


def _render_param(value) -> str:
    if isinstance(value, bool):
        return "`true`" if value else "`false`"
    if isinstance(value, str):
        return f"`{value}`" if value else '`""`'
    return f"`{value!r}`"


def test_every_world_parameter_is_documented_with_default_and_read_only():
    from platoon_ros.ros import world_node

    rows = _rows(_section(_read("docs/reference/parameters.md"), "## `world_node` (node name `world`)"))
    assert set(rows) == set(world_node.PARAMETERS), (
        f"documented {sorted(rows)} vs declared {sorted(world_node.PARAMETERS)}"
    )
    for name, (default, _description, read_only) in world_node.PARAMETERS.items():
        default_cell, read_only_cell = rows[name][0], rows[name][1]
        assert default_cell.startswith(_render_param(default)), f"{name}: default {default!r} vs {default_cell!r}"
        assert read_only_cell == ("yes" if read_only else "no"), f"{name}: read-only {read_only} vs {read_only_cell!r}"
        lo_hi = world_node.RANGES.get(name)
        want = "-" if lo_hi is None else f"`{lo_hi[0]!r}..{lo_hi[1]!r}`"
        assert rows[name][2] == want, f"{name}: range {rows[name][2]!r}, the descriptor carries {want}"


def test_every_vehicle_parameter_is_documented():
    from platoon_ros.ros import vehicle_node

    node = _RecordingNode()
    vehicle_node.declare_parameters(node, 3)
    assert node.declared
    rows = _rows(_section(_read("docs/reference/parameters.md"), "## `vehicle_node` (node name `vehicle_<i>`)"))
    assert set(rows) == set(node.declared), f"documented {sorted(rows)} vs declared {sorted(node.declared)}"
    for name, (_value, descriptor) in node.declared.items():
        assert rows[name][1] == ("yes" if descriptor.read_only else "no"), name
        r = descriptor.integer_range or descriptor.floating_point_range
        want = f"`{r[0].from_value!r}..{r[0].to_value!r}`" if r else "-"
        assert rows[name][2] == want, f"{name}: range {rows[name][2]!r}, the descriptor carries {want}"


# --- topics ------------------------------------------------------------------------------------


def test_every_topic_is_in_the_topic_table_with_its_type():
    from platoon_ros import bag
    from platoon_ros.ros import interface, vehicle_node, world_node

    expected = {
        interface.TRAFFIC_TOPIC: interface.TRAFFIC_STATE,  # world.engine sumo
        interface.STATES_TOPIC: bag.PLATOON_STATE,
        interface.SCENARIO_TOPIC: bag.STRING,
        interface.EVENTS_TOPIC: bag.WORLD_EVENT,
        bag.CLOCK_TOPIC: bag.CLOCK,
        vehicle_node.ego_topic("<i>"): bag.VEHICLE_STATE,
        vehicle_node.position_topic("<k>"): bag.VEHICLE_STATE,
        interface.sensed_topic("<i>"): bag.VEHICLE_STATE,  # world.engine sumo with traffic
        vehicle_node.cmd_topic("<i>"): bag.ACCELERATION_COMMAND,
        vehicle_node.VEHICLE_EVENTS_TOPIC: bag.WORLD_EVENT,
        world_node.DISTURB_TOPIC: bag.STRING,
    }
    # relative names (resolved in the node's namespace), but the global /clock
    assert "/clock" in expected and "world/disturb" in expected and "vehicles/events" in expected
    assert [t for t in expected if t.startswith("/")] == ["/clock"]
    assert bag.STATES_TOPIC == "/world/states"  # what a root-namespace run records
    doc = _read("docs/reference/topics.md")
    rows = {t: cells for t, cells in _rows(doc.split("\n## ", 1)[0]).items() if "/msg/" in cells[0]}
    assert set(rows) == set(expected), f"documented {sorted(rows)} vs used {sorted(expected)}"
    for topic, msgtype in expected.items():
        assert rows[topic][0] == f"`{msgtype}`", f"{topic}: type {rows[topic][0]!r}, the code uses {msgtype}"


# --- controllers, events -----------------------------------------------------------------------


def test_every_registered_controller_is_in_the_readme_list():
    from platoon_ros.model import controllers

    rows = _rows(_section(_read("README.md"), "## Controllers"))
    assert set(controllers.registry()) <= set(rows), (
        f"README 'Controllers' lacks {sorted(set(controllers.registry()) - set(rows))}"
    )
    for name, cls in controllers.registry().items():
        summary = rows[name][0]
        assert summary == cls.summary, f"{name}: README says {summary!r}, the controller {cls.summary!r}"


CATEGORY_NAMES = ("COLLISION", "DISTURBANCE", "FAULT", "REACTION", "INFO")


def _emitted_event_kinds() -> set[tuple[str, str]]:
    """(category, kind) of every event the sources emit with a literal kind."""
    found = set()
    rels = sorted(str(p.relative_to(REPO)) for p in (REPO / "platoon_ros" / "ros").rglob("*.py"))
    faults = sorted(str(p.relative_to(REPO)) for p in (REPO / "platoon_ros" / "model" / "faults").glob("*.py"))
    assert "platoon_ros/model/faults/plan.py" in faults  # FaultPlan.timeline: the faults' reactions
    for rel in [*rels, *faults, "platoon_ros/model/schedule.py"]:
        src = _read(rel)
        found |= set(re.findall(r"\b(" + "|".join(CATEGORY_NAMES) + r"),\s*\"([a-z_]+)\"", src))
        found |= {("FAULT", k) for k in re.findall(r"self\.mark_dead\([^\"]*\"([a-z_]+)\"", src)}
    return found


def test_every_event_kind_is_in_the_events_reference():
    from platoon_ros.model import faults

    kinds = _emitted_event_kinds()
    kinds |= {("FAULT", k) for k in faults.FAULT_KINDS} | {("COLLISION", "collision")}
    kinds |= {("DISTURBANCE", "set_velocity"), ("DISTURBANCE", "acceleration")}
    assert len(kinds) >= 25
    table = _section(_read("docs/reference/events.md"), "## Kinds")
    documented = set()
    for line in table.splitlines():
        m = re.match(r"^\| ([A-Z]+) \| ([^|]+) \|", line)
        if m:
            documented |= {(m.group(1), k) for k in re.findall(r"`([a-z_]+)`", m.group(2))}
    assert not kinds - documented, f"events not in docs/reference/events.md 'Kinds': {sorted(kinds - documented)}"


# --- README and links --------------------------------------------------------------------------


def test_readme_is_short():
    lines = _read("README.md").count("\n")
    assert lines <= README_MAX_LINES, f"README.md has {lines} lines (at most {README_MAX_LINES}: move detail to docs/)"


def _markdown_files() -> list[Path]:
    return [REPO / "README.md", REPO / "ARCHITECTURE.md", *sorted(DOCS.rglob("*.md"))]


def _slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def _anchors(path: Path) -> set[str]:
    seen: dict[str, int] = {}
    out = set()
    text = re.sub(r"^```.*?^```", "", path.read_text(encoding="utf-8"), flags=re.M | re.S)
    for heading in re.findall(r"^#{1,6} (.+)$", text, flags=re.M):
        slug = _slug(heading)
        n = seen.get(slug, 0)
        seen[slug] = n + 1
        out.add(slug if n == 0 else f"{slug}-{n}")
    return out


def _strip_code(text: str) -> str:
    text = re.sub(r"^```.*?^```", "", text, flags=re.M | re.S)
    return re.sub(r"`[^`\n]*`", "", text)


def _links(path: Path) -> list[str]:
    return re.findall(r"\]\(([^)\s]+)\)", _strip_code(path.read_text(encoding="utf-8")))


def test_docs_tree_exists():
    for rel in ("docs/guide", "docs/reference", "docs/design", "docs/results"):
        assert any((REPO / rel).glob("*.md")), f"{rel} has no documents"


@pytest.mark.parametrize("path", _markdown_files(), ids=lambda p: str(p.relative_to(REPO)))
def test_every_relative_link_resolves(path):
    broken = []
    for link in _links(path):
        if re.match(r"^[a-z][a-z0-9+.-]*:", link):  # http:, https:, mailto:
            continue
        target, _, anchor = link.partition("#")
        file = (path.parent / target).resolve() if target else path
        rel = file.relative_to(REPO).as_posix() if file.is_relative_to(REPO) else str(file)
        if not file.exists():
            if rel not in PENDING_DOCS:
                broken.append(f"{link} (no file {rel})")
            continue
        if anchor and file.suffix == ".md" and anchor not in _anchors(file):
            broken.append(f"{link} (no heading #{anchor} in {rel})")
    assert not broken, f"{path.relative_to(REPO)}: broken links: {broken}"
