"""A raw mapping merged over ``DEFAULTS`` (unknown keys refused), the derived defaults filled in, and
the typed sections (``model``, ``optimal_velocity``, ``leader``) completed from their tables."""

from __future__ import annotations

import copy
from collections.abc import Iterator, Mapping
from typing import Any

from platoon_ros.model import controllers
from platoon_ros.model.errors import ScenarioError
from platoon_ros.scenario.schema import _LEADER_KEYS, _OV_KEYS, DEFAULT_CONTROLLER
from platoon_ros.untrusted import show


def _merge(default: Any, given: Any, prefix: str) -> Any:
    if isinstance(default, dict) and default:
        if given is None:
            given = {}
        if not isinstance(given, dict):
            raise ScenarioError(f"{prefix or 'scenario'} = {show(given)}: must be a mapping")
        out = {}
        for key in given:
            if key not in default:
                raise ScenarioError(f"{_join(prefix, _key(key))}: unknown key (known: {', '.join(default)})")
        for key, dval in default.items():
            out[key] = _merge(dval, given.get(key), _join(prefix, key)) if key in given else copy.deepcopy(dval)
        return out
    return copy.deepcopy(given) if given is not None else copy.deepcopy(default)


def _join(prefix: str, key: Any) -> str:
    return f"{prefix}.{key}" if prefix else str(key)


def _key(key: Any) -> str:
    """A key from the file as it goes into a message: short, and quoted only when it is not a plain name."""
    return key if isinstance(key, str) and key.isidentifier() and len(key) <= 40 else show(key)


def _derive(s: dict[str, Any]) -> None:
    road = s["road"]
    ring = road.get("type") == "ring"
    s["model"] = _typed(
        s["model"] if s["model"] is not None else {"type": DEFAULT_CONTROLLER},
        _controller_keys(),
        "model",
        what="controller",
    )
    if s["optimal_velocity"] is None:
        s["optimal_velocity"] = {"type": "cosine" if ring else "triangular"}
    s["optimal_velocity"] = _typed(s["optimal_velocity"], _OV_KEYS, "optimal_velocity")
    if s["leader"] is None:
        s["leader"] = {"type": "ring_follow" if ring else "sinusoid"}
    s["leader"] = _typed(s["leader"], _LEADER_KEYS, "leader")
    count = s["vehicles"]["count"]
    if ring and road["length"] is None:
        road["length"] = 264.0
    if s["initial"]["headway"] is None:
        if ring and _is_number(road["length"]) and _is_int(count) and count > 0:
            s["initial"]["headway"] = float(road["length"]) / count
        elif not ring:
            s["initial"]["headway"] = 22.0
    if s["network"]["seed"] is None:
        s["network"]["seed"] = s["initial"]["perturbation"]["seed"]
    if s["name"] is None:
        s["name"] = "scenario"


class _ControllerKeys(Mapping[str, dict[str, Any]]):
    """Every registered controller's keys and defaults, as ``model:`` takes them, by name. A
    built-in's are had without reading the entry points (``controllers.law_class``); listing them
    all (an unknown type's message) reads them."""

    def __getitem__(self, name: str) -> dict[str, Any]:
        if not isinstance(name, str) or not self._has(name):
            raise KeyError(name)
        return {"type": name, **controllers.law_class(name).defaults()}

    def __contains__(self, name: object) -> bool:
        return isinstance(name, str) and self._has(name)

    def __iter__(self) -> Iterator[str]:
        return iter(self._all())

    def __len__(self) -> int:
        return len(self._all())

    @staticmethod
    def _has(name: str) -> bool:
        try:
            return controllers.is_registered(name)
        except controllers.ControllerError as err:
            raise ScenarioError(str(err)) from None

    @staticmethod
    def _all() -> dict[str, Any]:
        try:
            return controllers.registry()
        except controllers.ControllerError as err:
            raise ScenarioError(str(err)) from None


def _controller_keys() -> Mapping[str, dict[str, Any]]:
    return _ControllerKeys()


def _typed(given: Any, table: Mapping[str, Any], key: str, what: str = "type") -> dict[str, Any]:
    if not isinstance(given, dict):
        raise ScenarioError(f"{key} = {show(given)}: must be a mapping with a 'type'")
    kind = given.get("type")
    if not isinstance(kind, str) or kind not in table:
        raise ScenarioError(f"{key}.type = {show(kind)}: must be one of {', '.join(table)}")
    out = dict(table[kind])
    for k, v in given.items():
        if k not in out:
            raise ScenarioError(f"{key}.{_key(k)}: unknown key for {what} {kind} (known: {', '.join(out)})")
        out[k] = v
    return out


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)
