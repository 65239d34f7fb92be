"""Scenario files: load, apply ``--set`` overrides, fill defaults, validate once.

A scenario is a YAML mapping (docs/guide/scenarios.md). ``load_scenario`` and ``resolve`` return
the typed :class:`~platoon_ros.model.spec.Scenario` (frozen dataclasses, every default filled in);
its ``to_dict()`` is the resolved mapping every run keeps (in its bag, on ``/world/scenario``).
Any problem raises :class:`ScenarioError`, whose message is one line naming the key and the value.

The package by job: ``schema`` (limits, types, ``DEFAULTS``), ``merge`` (defaults merged and derived),
``checks`` (each section validated), ``disturbances``; the entry points are here.
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

from platoon_ros.errors import InputError
from platoon_ros.model import controllers
from platoon_ros.model.errors import ScenarioError as ScenarioError  # re-exported
from platoon_ros.model.spec import Link, Model
from platoon_ros.model.spec import Scenario as Scenario  # re-exported
from platoon_ros.model.spec import steps_of as steps_of  # re-exported
from platoon_ros.scenario.checks import _check_dynamics as _check_dynamics
from platoon_ros.scenario.checks import _check_model, _num, _validate
from platoon_ros.scenario.disturbances import disturbance as disturbance
from platoon_ros.scenario.merge import _derive, _is_int, _merge
from platoon_ros.scenario.schema import _DISTURBANCE_KEYS as _DISTURBANCE_KEYS
from platoon_ros.scenario.schema import _LEADER_KEYS as _LEADER_KEYS
from platoon_ros.scenario.schema import _OV_KEYS as _OV_KEYS
from platoon_ros.scenario.schema import DEFAULT_CONTROLLER as DEFAULT_CONTROLLER
from platoon_ros.scenario.schema import DEFAULTS
from platoon_ros.scenario.schema import LEADER_TYPES as LEADER_TYPES
from platoon_ros.scenario.schema import MAX_ACCELERATION as MAX_ACCELERATION
from platoon_ros.scenario.schema import MAX_EVENTS as MAX_EVENTS
from platoon_ros.scenario.schema import MAX_STATE_VALUES as MAX_STATE_VALUES
from platoon_ros.scenario.schema import MAX_STEPS as MAX_STEPS
from platoon_ros.scenario.schema import MAX_VEHICLES as MAX_VEHICLES
from platoon_ros.scenario.schema import OV_TYPES as OV_TYPES
from platoon_ros.scenario.schema import ROAD_TYPES as ROAD_TYPES
from platoon_ros.scenario.schema import TIME_MODES as TIME_MODES
from platoon_ros.untrusted import load_yaml, load_yaml_file, show, show_path


def load_scenario(path: str | Path, overrides: list[str] | None = None) -> Scenario:
    """Read a scenario file, apply ``dotted.key=value`` overrides and resolve it."""
    path = Path(path)
    try:
        raw = load_yaml_file(path, "scenario file")
    except ScenarioError:
        raise
    except InputError as err:
        raise ScenarioError(str(err)) from None
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise ScenarioError(f"scenario file {show_path(path)}: must be a mapping of keys, got {type(raw).__name__}")
    raw.setdefault("name", path.stem)
    return resolve(raw, overrides, path.parent)


def resolve(raw: Mapping[str, Any], overrides: list[str] | None = None, base: Path | None = None) -> Scenario:
    """Apply overrides to a raw scenario mapping, fill defaults, validate (``road.net`` relative to
    ``base``, the scenario file's directory): the typed scenario."""
    mapping = copy.deepcopy(dict(raw))
    for item in overrides or []:
        apply_override(mapping, item)
    merged = _merge(DEFAULTS, mapping, "")
    _derive(merged)
    _validate(merged)
    from platoon_ros import world_keys

    world_keys.validate(merged, base)
    return Scenario.from_dict(merged)


_LINK_CHECKS = {"delay": {"nonneg": True}, "jitter": {"nonneg": True}, "loss": {"below_one": True}}


def with_values(s: Scenario, items: Sequence[tuple[str, Any]]) -> Scenario | None:
    """``s`` (resolved) with the (dotted key, value) ``items`` set and checked as :func:`resolve`
    checks them, with the same one-line errors, without resolving the whole scenario again (the
    sweep's hot path). Only for keys nothing else derives from or is checked against: a parameter
    of ``s``'s controller (no ``vehicles.overrides``), a link's ``network.{leader,predecessor}.
    {delay,jitter,loss}`` and ``network.seed``; None for any other key (then resolve in full)."""
    law = controllers.law_class(s.model.type)
    names = {prm.name for prm in law.params}
    model: dict[str, Any] | None = None
    links: dict[str, dict[str, Any]] = {}
    seed: Any = s.network.seed
    for key, value in items:
        section, _, name = key.partition(".")
        link, _, field = name.partition(".")
        if value is None:  # null: a default or a derived value
            return None
        if section == "model" and name in names and not s.vehicles.overrides:
            model = model if model is not None else {"type": s.model.type, **s.model.params}
            model[name] = value
        elif key == "network.seed":
            seed = value
        elif section == "network" and link in ("leader", "predecessor") and field in _LINK_CHECKS:
            links.setdefault(link, {})[field] = value
        else:
            return None
    if model is not None:  # resolve's order: the model, the links (leader first, as listed), the seed
        _check_model(model, "model")
    network = s.network
    for link in ("leader", "predecessor"):
        if link in links:
            mapping = {"network": {link: {**getattr(network, link).to_dict(), **links[link]}}}
            checked = {f: _num(mapping, f"network.{link}.{f}", **kw) for f, kw in _LINK_CHECKS.items()}
            changed = Link(**checked)
            if link == "leader":
                network = dataclasses.replace(network, leader=changed)
            else:
                network = dataclasses.replace(network, predecessor=changed)
    if not _is_int(seed) or seed < 0:
        raise ScenarioError(f"network.seed = {show(seed)}: must be a whole number >= 0")
    out = s
    if model is not None:
        out = dataclasses.replace(out, model=Model(s.model.type, {k: v for k, v in model.items() if k != "type"}))
    if seed != network.seed:
        network = dataclasses.replace(network, seed=seed)
    if network is not s.network:
        out = dataclasses.replace(out, network=network)
    return out


def recorded(mapping: Mapping[str, Any]) -> Scenario:
    """The typed scenario of a resolved mapping read back (a bag's ``/world/scenario``): validated
    again, except that a controller not registered here (a plugin's, not installed) is taken as
    recorded. :class:`ScenarioError` (one line) if it is not a resolved scenario."""
    try:
        return resolve(mapping)
    except ScenarioError as err:
        if "model.type = " not in str(err):
            raise
        try:  # every section must still be there, with the fields the typed tree has
            return Scenario.from_dict(mapping)
        except (KeyError, TypeError, ValueError, AttributeError):
            raise err from None


def apply_override(raw: dict[str, Any], item: str) -> None:
    """Apply one ``dotted.key=value`` (value parsed as YAML) in place."""
    if "=" not in item:
        raise ScenarioError(f"--set {show(item)}: expected dotted.key=value")
    key, _, text = item.partition("=")
    key = key.strip()
    parts = key.split(".")
    if not key or any(not p for p in parts):
        raise ScenarioError(f"--set {show(item)}: empty key")
    try:
        value = load_yaml(text, f"--set {key if len(key) <= 80 else show(key)}") if text.strip() else None
    except InputError as err:
        raise ScenarioError(str(err)) from None
    node = raw
    for p in parts[:-1]:
        if p not in node or node[p] is None:
            node[p] = {}
        if not isinstance(node[p], dict):
            raise ScenarioError(f"--set {show(key)}: {show(p)} is not a mapping")
        node = node[p]
    node[parts[-1]] = value


def dump(scenario: Scenario) -> str:
    """The resolved scenario as YAML text (what ``/world/scenario`` carries)."""
    return yaml.safe_dump(scenario.to_dict(), sort_keys=False)
