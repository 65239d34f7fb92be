"""A disturbance checked: a scenario's ``disturbances`` entries and a ``/world/disturb`` request."""

from __future__ import annotations

import math
from typing import Any

from platoon_ros.model.errors import ScenarioError
from platoon_ros.model.spec import Disturbance, Scenario
from platoon_ros.scenario.merge import _is_int, _is_number, _key
from platoon_ros.scenario.schema import _DISTURBANCE_KEYS, MAX_ACCELERATION
from platoon_ros.untrusted import show


def disturbance(ev: Any, scenario: Scenario, key: str = "disturbance") -> Disturbance:
    """One disturbance mapping (a ``/world/disturb`` request, say) checked against a resolved
    scenario as its own ``disturbances`` entries are; :class:`ScenarioError` names ``key``."""
    s = scenario
    _validate_disturbance(ev, key, s.simulation.duration, s.vehicles.count, s.safety.max_speed)
    return Disturbance(**ev)


def _validate_disturbance(ev: Any, key: str, duration: float, count: int, vmax: float) -> None:
    if not isinstance(ev, dict):
        raise ScenarioError(f"{key} = {show(ev)}: must be a mapping")
    for k in ev:
        if k not in _DISTURBANCE_KEYS:
            raise ScenarioError(f"{key}.{_key(k)}: unknown key (known: {', '.join(sorted(_DISTURBANCE_KEYS))})")
    for k in ("time", "vehicle"):
        if k not in ev:
            raise ScenarioError(f"{key}.{k}: missing")
    t = ev["time"]
    if not _is_number(t) or not math.isfinite(t) or t < 0 or t > duration:
        raise ScenarioError(f"{key}.time = {show(t)}: must be a number in [0, simulation.duration]")
    v = ev["vehicle"]
    if not _is_int(v) or not 1 <= v <= count:
        raise ScenarioError(f"{key}.vehicle = {show(v)}: must be a vehicle id in 1..{count}")
    has_set, has_acc = "set_velocity" in ev, "acceleration" in ev
    if has_set == has_acc:
        raise ScenarioError(f"{key}: give exactly one of set_velocity or acceleration (with duration)")
    if has_set and (not _is_number(ev["set_velocity"]) or not abs(ev["set_velocity"]) <= vmax):
        raise ScenarioError(
            f"{key}.set_velocity = {show(ev['set_velocity'])}: must be a number in "
            f"[-safety.max_speed, safety.max_speed] = [-{vmax:g}, {vmax:g}] m/s"
        )
    if has_acc:
        if not _is_number(ev["acceleration"]) or not abs(ev["acceleration"]) <= MAX_ACCELERATION:
            raise ScenarioError(
                f"{key}.acceleration = {show(ev['acceleration'])}: must be a number in "
                f"[-{MAX_ACCELERATION:g}, {MAX_ACCELERATION:g}] m/s^2"
            )
        d = ev.get("duration")
        if not isinstance(d, (int, float)) or isinstance(d, bool) or not 0 < d < math.inf:
            raise ScenarioError(f"{key}.duration = {show(d)}: must be a finite number > 0")
