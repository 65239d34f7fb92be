"""The ``faults:`` list and the ``safety:`` mapping checked, once, at the edge (called by ``scenario.resolve``)."""

from __future__ import annotations

import math
from typing import Any, TypeGuard

from platoon_ros.errors import show
from platoon_ros.model.errors import ScenarioError
from platoon_ros.model.faults.kinds import (
    _COMMON,
    _DEFAULT_MAGNITUDE,
    _KIND_KEYS,
    CORRUPT_FIELDS,
    CORRUPTIONS,
    FAULT_KINDS,
    TIMEOUT_POLICIES,
)


def _is_number(v: Any) -> TypeGuard[float]:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def validate_faults(faults: Any, count: int, duration: float, dt: float) -> list[dict[str, Any]]:
    """The ``faults:`` list checked and with every default filled in.

    Raises :class:`ScenarioError` with one line naming the key, e.g.
    ``faults[2].vehicle = 99: must be a vehicle id in 1..12``.
    """
    if not isinstance(faults, list):
        raise ScenarioError(f"faults = {show(faults)}: must be a list of fault entries")
    return [_validate_fault(n, f, count, duration, dt) for n, f in enumerate(faults)]


def _validate_fault(n: int, f: Any, count: int, duration: float, dt: float) -> dict[str, Any]:
    key = f"faults[{n}]"
    if not isinstance(f, dict):
        raise ScenarioError(f"{key} = {show(f)}: must be a mapping with a kind and a time")
    kind = f.get("kind")
    if "kind" not in f:
        raise ScenarioError(f"{key}.kind: missing (one of {', '.join(FAULT_KINDS)})")
    if not isinstance(kind, str) or kind not in FAULT_KINDS:
        raise ScenarioError(f"{key}.kind = {show(kind)}: must be one of {', '.join(FAULT_KINDS)}")
    spec = _KIND_KEYS[kind]
    known = (*_COMMON, *spec)
    for k in f:
        if k not in known:
            name = k if isinstance(k, str) and k.isidentifier() and len(k) <= 40 else show(k)
            raise ScenarioError(f"{key}.{name}: unknown key for kind {kind} (known: {', '.join(known)})")
    for k, (required, _d) in {"time": (True, None), **spec}.items():
        if required and k not in f:
            raise ScenarioError(f"{key}.{k}: missing (kind {kind} needs it)")
    out: dict[str, Any] = {"kind": kind}
    t = f["time"]
    if not _is_number(t) or not 0 <= t <= duration:
        raise ScenarioError(f"{key}.time = {show(t)}: must be a number in [0, simulation.duration = {show(duration)}]")
    out["time"] = float(t)
    vehicle = f.get("vehicle", count)
    if not _is_int(vehicle) or not 1 <= vehicle <= count:
        raise ScenarioError(f"{key}.vehicle = {show(vehicle)}: must be a vehicle id in 1..{count}")
    out["vehicle"] = vehicle
    if "duration" in spec:
        d = f.get("duration", None if kind == "clock_skew" else dt)
        if d is not None or kind != "clock_skew":
            if not _is_number(d) or d <= 0:
                raise ScenarioError(f"{key}.duration = {show(d)}: must be a number > 0 (seconds)")
            d = float(d)
        out["duration"] = d
    if kind == "drop":
        p = f.get("probability", 1.0)
        if not _is_number(p) or not 0 < p <= 1:
            raise ScenarioError(f"{key}.probability = {show(p)}: must be a number in (0, 1]")
        out["probability"] = float(p)
    if kind == "corrupt":
        value = f["value"]
        if not isinstance(value, str) or value not in CORRUPTIONS:
            raise ScenarioError(f"{key}.value = {show(value)}: must be one of {', '.join(CORRUPTIONS)}")
        out["value"] = value
        fld = f.get("field", "position")
        if fld not in CORRUPT_FIELDS or (fld != "position" and value not in ("nan", "inf")):
            allowed = ", ".join(CORRUPT_FIELDS) if value in ("nan", "inf") else "position"
            raise ScenarioError(f"{key}.field = {show(fld)}: must be {allowed} for value {value}")
        out["field"] = fld
        if value in _DEFAULT_MAGNITUDE:
            m = f.get("magnitude", _DEFAULT_MAGNITUDE[value])
            if not _is_number(m) or m <= 0:
                raise ScenarioError(
                    f"{key}.magnitude = {show(m)}: must be a number > 0 ({'metres' if value == 'jump' else 'seconds'})"
                )
            out["magnitude"] = float(m)
        elif f.get("magnitude") is not None:  # None: how a resolved scenario stores "unused"
            raise ScenarioError(f"{key}.magnitude: not used by value {value} (only jump, future_stamp, past_stamp)")
        else:
            out["magnitude"] = None
    if kind == "clock_skew":
        off = f["offset"]
        if not _is_number(off) or off == 0:
            raise ScenarioError(f"{key}.offset = {show(off)}: must be a non-zero number of seconds")
        out["offset"] = float(off)
    return out


def validate_safety(safety: dict[str, Any], network: dict[str, Any], dt: float) -> dict[str, Any]:
    """The ``safety:`` mapping checked (unknown keys are refused by the scenario merge)."""
    out = dict(safety)
    for k in ("stale_after", "max_speed", "brake_deceleration"):
        v = out[k]
        if not _is_number(v) or v <= 0:
            raise ScenarioError(f"safety.{k} = {show(v)}: must be a number > 0")
        out[k] = float(v)
    v = out["future_tolerance"]
    if not _is_number(v) or v < 0:
        raise ScenarioError(f"safety.future_tolerance = {show(v)}: must be a number >= 0 (seconds)")
    out["future_tolerance"] = float(v)
    if out["timeout_policy"] not in TIMEOUT_POLICIES:
        raise ScenarioError(
            f"safety.timeout_policy = {show(out['timeout_policy'])}: must be one of {', '.join(TIMEOUT_POLICIES)}"
        )
    if out["stale_after"] < dt:
        raise ScenarioError(
            f"safety.stale_after = {show(out['stale_after'])}: must be at least one step (dt = {show(dt)})"
        )
    return out
