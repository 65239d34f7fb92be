"""The typed scenario: validation returns ``spec.Scenario``, and nothing reads it by string keys.

``scenario/merge.py`` and ``scenario/checks.py`` (the validator, on the raw mapping), ``model/spec.py`` (``to_dict`` / ``from_dict``)
and ``mixed.py`` (the validator of ``vehicles.overrides`` / ``mix``, called by ``scenario.resolve``
on the raw mapping) are the only modules that index a scenario mapping. Everything else reads
fields (``s.simulation.dt``), so a renamed or missing field is a type error, not a KeyError at run time.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest
from conftest import CONFIG, PAPER

from platoon_ros import scenario as sc
from platoon_ros.model.spec import Scenario

REPO = Path(__file__).resolve().parent.parent
PACKAGE = REPO / "platoon_ros"
# the scripts beside the package that read typed scenarios too (the sweep bench, the API example)
SCRIPTS = ("bench/sweep_bench.py", "bench/runtime_bench.py", "examples/experiment.py")
# the modules that work on the raw or resolved mapping itself (world_keys: resolve's check of
# the world section, on the raw mapping)
MAPPING_MODULES = {
    "scenario/merge.py",  # the scenario package's merge and checks: the validator, on the raw mapping
    "scenario/checks.py",
    "model/spec.py",
    "mixed.py",
    "world_keys.py",
}
# names a scenario goes by in this code base
SCENARIO_NAMES = {"scenario", "s", "sc", "scen", "resolved", "sim"}
# top-level sections no other mapping of the code base has ("road" has: a stability report's)
SECTION_KEYS = {
    "vehicles",
    "optimal_velocity",
    "initial",
    "simulation",
    "network",
    "dynamics",
    "disturbances",
    "safety",
    "world",
}
# names of mappings that share a section's key but are no scenario (a stability report's "vehicles")
NOT_SCENARIOS = {"report"}


def _target(node: ast.expr) -> str | None:
    """The name (or attribute) a subscript or .get() is applied to: ``s``, ``self.s``, ``run.scenario``."""
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.Attribute):
        return node.attr
    return None


def string_key_reads(source: str, filename: str = "<source>") -> list[tuple[int, str]]:
    """(line, text) of every read of a scenario by a string key in ``source``."""
    out = []
    for node in ast.walk(ast.parse(source, filename)):
        key = target = None
        if isinstance(node, ast.Subscript) and isinstance(node.slice, ast.Constant):
            key, target = node.slice.value, node.value
        elif (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Attribute)
            and node.func.attr == "get"
            and node.args
            and isinstance(node.args[0], ast.Constant)
        ):
            key, target = node.args[0].value, node.func.value
        if not isinstance(key, str):
            continue
        name = _target(target)
        if name in NOT_SCENARIOS:
            continue
        if key in SECTION_KEYS or name in SCENARIO_NAMES:
            out.append((node.lineno, ast.unparse(node)))
    return out


def test_the_check_finds_string_key_reads():
    # today's reads before the typed scenario, as they were written: each is found
    for code in (
        'dt = s["simulation"]["dt"]',
        'n = scenario["vehicles"]["count"]',
        'ring = self.s["road"]["type"] == "ring"',
        'f = run.scenario.get("faults")',
        'out["network"]["leader"]["delay"] = 0.5',
        'if s.get("world", {}).get("engine") == "sumo": pass',
        'seed = base["network"]["seed"]',
        'v = scenario["optimal_velocity"]',
    ):
        assert string_key_reads(code), code
    # field reads, and other mappings' keys, are not
    for code in (
        "dt = s.simulation.dt",
        'a = s.model["a"]',
        'x = needs["leader"]',
        'y = r["model"]',
        'rows = report["vehicles"]',
        "e = s.world.engine",
    ):
        assert not string_key_reads(code), code


def test_no_module_reads_the_scenario_by_string_keys():
    found = []
    files = sorted(PACKAGE.rglob("*.py"))
    # the modules merged since the check was written are among them: SUMO, the linear analysis of
    # mixed platoons, degradation, experiments, sweeps, the API, the vehicle adapter
    for rel in ("sumo/world.py", "model/linear_mixed.py", "model/degradation.py", "sweep/work.py", "api.py"):
        assert PACKAGE / rel in files, rel
    files += [REPO / f for f in SCRIPTS]
    for f in files:
        rel = f.relative_to(PACKAGE).as_posix() if f.is_relative_to(PACKAGE) else f.relative_to(REPO).as_posix()
        if rel in MAPPING_MODULES:
            continue
        found += [f"{rel}:{line}: {text}" for line, text in string_key_reads(f.read_text(), str(f))]
    assert not found, "read fields of spec.Scenario instead:\n" + "\n".join(found)


@pytest.mark.parametrize("path", sorted(CONFIG.glob("*.yaml")) + sorted(PAPER.glob("*.yaml")), ids=lambda p: p.name)
def test_validation_returns_the_typed_scenario_and_its_mapping_resolves_to_itself(path):
    s = sc.load_scenario(path)
    assert isinstance(s, Scenario)
    d = s.to_dict()
    # the bag's /world/scenario: YAML text of the mapping; read back it is the same scenario
    import yaml

    assert yaml.safe_load(sc.dump(s)) == d
    assert Scenario.from_dict(d) == s and sc.resolve(d) == s
    # the sections in the order of the scenario file, as a bag has always stored them
    assert list(d) == list(sc.DEFAULTS)


def test_fields_hold_what_the_file_says(tmp_path):
    f = tmp_path / "open.yaml"
    f.write_text(
        "road: {type: open}\nvehicles: {count: 4}\nmodel: {type: tovm, a: 1.0, b: 0.3}\n"
        "leader: {type: sinusoid, v0: 12, amplitude: 2, period: 8}\nsimulation: {dt: 0.05, duration: 3}\n"
        "network: {leader: {delay: 0.2}}\n"
        "disturbances: [{time: 1, vehicle: 2, acceleration: -2, duration: 0.5}]\n"
        "faults: [{kind: drop, time: 1, vehicle: 3, probability: 0.5}]\n"
    )
    s = sc.load_scenario(f, ["vehicles.overrides=[{ids: [2], model: {type: ovm, a: 0.7}, dynamics: {tau: 0.2}}]"])
    assert s.name == "open" and not s.road.ring and s.road.length is None
    assert (s.vehicles.count, s.vehicles.length) == (4, 5.0)
    assert (s.model.type, dict(s.model.params)) == ("tovm", {"a": 1.0, "b": 0.3})
    assert (s.leader.type, s.leader.v0, s.leader.amplitude, s.leader.period) == ("sinusoid", 12.0, 2.0, 8.0)
    assert s.initial.headway == 22.0  # the open road's default
    assert s.optimal_velocity.type == "triangular"  # the open road's default V
    assert (s.simulation.dt, s.simulation.duration, s.steps) == (0.05, 3.0, 60)
    assert (s.network.leader.delay, s.network.predecessor.delay, s.network.seed) == (0.2, 0.0, 1)
    (d,) = s.disturbances
    assert (d.time, d.vehicle, d.acceleration, d.duration, d.set_velocity) == (1, 2, -2, 0.5, None)
    (fault,) = s.faults
    assert (fault.kind, fault.vehicle, fault.probability, fault.duration) == ("drop", 3, 0.5, 0.05)
    (o,) = s.vehicles.overrides
    assert o.ids == (2,) and (o.model.type, dict(o.model.params)) == ("ovm", {"a": 0.7})
    assert (o.dynamics.tau, o.dynamics.accel_max) == (0.2, float("inf"))


def test_a_recorded_scenario_is_validated_again_and_a_plugin_controller_is_taken_as_recorded():
    d = sc.load_scenario(CONFIG / "ring_povm.yaml").to_dict()
    d["model"] = {"type": "not_installed_here", "gain": 0.5}  # a plugin's controller, recorded elsewhere
    s = sc.recorded(d)
    assert (s.model.type, dict(s.model.params)) == ("not_installed_here", {"gain": 0.5})
    bad_dt = sc.load_scenario(CONFIG / "ring_povm.yaml").to_dict()
    bad_dt["simulation"]["dt"] = "fast"
    with pytest.raises(sc.ScenarioError, match="simulation.dt"):
        sc.recorded(bad_dt)
    del d["road"]  # an unknown controller does not excuse a missing section
    with pytest.raises(sc.ScenarioError, match="model.type = 'not_installed_here'"):
        sc.recorded(d)
