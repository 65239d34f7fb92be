"""The merged mapping checked section by section (values made floats in place); a problem is one
:class:`ScenarioError` line naming the key."""

from __future__ import annotations

import math
from typing import Any

from platoon_ros import mixed
from platoon_ros.model import controllers
from platoon_ros.model.errors import ScenarioError
from platoon_ros.model.spec import steps_of
from platoon_ros.scenario.disturbances import _validate_disturbance
from platoon_ros.scenario.merge import _controller_keys, _is_int, _is_number, _typed
from platoon_ros.scenario.schema import MAX_EVENTS, MAX_STATE_VALUES, MAX_STEPS, MAX_VEHICLES, ROAD_TYPES, TIME_MODES
from platoon_ros.untrusted import show


def _check_dynamics(d: dict[str, Any], key: str) -> None:
    """In place: a ``dynamics`` mapping's values checked and made floats."""
    tau = d["tau"]
    if not _is_number(tau) or not math.isfinite(tau) or tau < 0:
        raise ScenarioError(f"{key}.tau = {show(tau)}: must be a finite number of seconds >= 0")
    d["tau"] = float(tau)
    for name in ("accel_max", "decel_max"):
        v = d[name]
        if not _is_number(v) or math.isnan(v) or not v > 0:
            raise ScenarioError(f"{key}.{name} = {show(v)}: must be a number > 0 (m/s^2; .inf: no bound)")
        d[name] = float(v)


def _check_model(model: dict[str, Any], key: str) -> None:
    """Each parameter of the controller against its declared range, then the controller's own check."""
    law = controllers.law_class(model["type"])
    for prm in law.params:
        reason = prm.check(model[prm.name])
        if reason is not None:
            raise ScenarioError(f"{key}.{prm.name} = {show(model[prm.name])}: {reason} (controller {law.name})")
        model[prm.name] = float(model[prm.name])
    reason = law.check({prm.name: model[prm.name] for prm in law.params})
    if reason is not None:
        raise ScenarioError(f"{key}: {reason} (controller {law.name})")


def _num(
    s: dict[str, Any], dotted: str, *, positive: bool = False, nonneg: bool = False, below_one: bool = False
) -> float:
    node: Any = s
    for p in dotted.split("."):
        node = node[p]
    if not _is_number(node) or not math.isfinite(node):
        raise ScenarioError(f"{dotted} = {show(node)}: must be a finite number")
    if positive and node <= 0:
        raise ScenarioError(f"{dotted} = {show(node)}: must be > 0")
    if nonneg and node < 0:
        raise ScenarioError(f"{dotted} = {show(node)}: must be >= 0")
    if below_one and not (0 <= node < 1):
        raise ScenarioError(f"{dotted} = {show(node)}: must be in [0, 1)")
    return float(node)


def _set_float(s: dict[str, Any], dotted: str, **kw: bool) -> None:
    parts = dotted.split(".")
    node = s
    for p in parts[:-1]:
        node = node[p]
    node[parts[-1]] = _num(s, dotted, **kw)


def _validate(s: dict[str, Any]) -> None:
    if not isinstance(s["name"], str) or not s["name"]:
        raise ScenarioError(f"name = {show(s['name'])}: must be a non-empty string")
    if not isinstance(s["description"], str):
        raise ScenarioError(f"description = {show(s['description'])}: must be a string")
    road = s["road"]
    if road["type"] not in ROAD_TYPES:
        raise ScenarioError(f"road.type = {show(road['type'])}: must be one of {', '.join(ROAD_TYPES)}")
    ring = road["type"] == "ring"
    count = s["vehicles"]["count"]
    if not _is_int(count) or count < 2:
        raise ScenarioError(f"vehicles.count = {show(count)}: must be a whole number >= 2")
    if count > MAX_VEHICLES:
        raise ScenarioError(f"vehicles.count = {count}: over the limit of {MAX_VEHICLES} vehicles")
    _set_float(s, "vehicles.length", positive=True)
    _check_model(s["model"], "model")
    _check_dynamics(s["dynamics"], "dynamics")
    mixed.resolve(
        s,
        lambda given, key: _typed(given, _controller_keys(), key, what="controller"),
        _check_model,
        _check_dynamics,
        ScenarioError,
    )
    ov = s["optimal_velocity"]
    for k in ov:
        if k != "type":
            _set_float(s, f"optimal_velocity.{k}", positive=True)
    if ov["type"] == "cosine" and ov["h_max"] <= ov["h_min"]:
        raise ScenarioError(f"optimal_velocity.h_max = {show(ov['h_max'])}: must be > h_min = {show(ov['h_min'])}")
    if ov["type"] == "triangular" and not ov["rho_c"] < ov["rho_max"]:
        raise ScenarioError(f"optimal_velocity.rho_max = {show(ov['rho_max'])}: must be > rho_c = {show(ov['rho_c'])}")
    leader = s["leader"]
    if ring and leader["type"] != "ring_follow":
        raise ScenarioError(f"leader.type = {show(leader['type'])}: the ring's leader must be ring_follow")
    if not ring and leader["type"] == "ring_follow":
        raise ScenarioError("leader.type = 'ring_follow': only on road.type ring (open road: sinusoid)")
    if leader["type"] == "sinusoid":
        _set_float(s, "leader.v0", nonneg=True)
        _set_float(s, "leader.amplitude", nonneg=True)
        _set_float(s, "leader.period", positive=True)
    if ring:
        _set_float(s, "road.length", positive=True)
    elif road["length"] is not None:
        raise ScenarioError(f"road.length = {show(road['length'])}: the open road has no length (leave it out)")
    _set_float(s, "initial.headway", positive=True)
    if ring and abs(s["initial"]["headway"] - road["length"] / count) > 1e-9:
        raise ScenarioError(
            f"initial.headway = {show(s['initial']['headway'])}: on the ring it must equal "
            f"road.length / vehicles.count = {show(road['length'] / count)}"
        )
    pert = s["initial"]["perturbation"]
    for k in ("position", "velocity"):
        rng = pert[k]
        if (
            not isinstance(rng, list)
            or len(rng) != 2
            or not all(_is_number(v) and math.isfinite(v) for v in rng)
            or rng[0] > rng[1]
        ):
            raise ScenarioError(f"initial.perturbation.{k} = {show(rng)}: must be a range [low, high] of numbers")
        pert[k] = [float(v) for v in rng]
    for k in ("perturbation.seed",):
        if not _is_int(pert["seed"]) or pert["seed"] < 0:
            raise ScenarioError(f"initial.{k} = {show(pert['seed'])}: must be a whole number >= 0")
    sim = s["simulation"]
    _set_float(s, "simulation.dt", positive=True)
    _set_float(s, "simulation.duration", positive=True)
    if sim["duration"] < sim["dt"]:
        raise ScenarioError(
            f"simulation.duration = {show(sim['duration'])}: must be at least one step "
            f"(simulation.dt = {show(sim['dt'])})"
        )
    steps = sim["duration"] / sim["dt"]  # a float: round() of 1e300 / 1e-300 would be inf
    if steps > MAX_STEPS + 0.5:
        shown = f"{steps:,.0f}" if steps < 1e15 else f"{steps:.3g}"
        raise ScenarioError(
            f"simulation.duration / simulation.dt = {sim['duration']:g} / {sim['dt']:g} = {shown} "
            f"steps: over the limit of 10^7 steps (raise simulation.dt or shorten simulation.duration)"
        )
    if count * (steps_of(s) + 1) > MAX_STATE_VALUES:
        raise ScenarioError(
            f"vehicles.count * (simulation.duration / simulation.dt + 1) = {count} * "
            f"{steps_of(s) + 1}: over the limit of {MAX_STATE_VALUES:,} state values"
        )
    mixed.check_times(s, ScenarioError)  # vehicles.overrides' from_time, against dt and duration
    if sim["time_mode"] not in TIME_MODES:
        raise ScenarioError(f"simulation.time_mode = {show(sim['time_mode'])}: must be one of {', '.join(TIME_MODES)}")
    net = s["network"]
    for link in ("leader", "predecessor"):
        _set_float(s, f"network.{link}.delay", nonneg=True)
        _set_float(s, f"network.{link}.jitter", nonneg=True)
        _set_float(s, f"network.{link}.loss", below_one=True)
    if not _is_int(net["seed"]) or net["seed"] < 0:
        raise ScenarioError(f"network.seed = {show(net['seed'])}: must be a whole number >= 0")
    from platoon_ros.model import faults

    s["safety"] = faults.validate_safety(s["safety"], net, sim["dt"])  # first: it bounds set_velocity
    if not isinstance(s["disturbances"], list):
        raise ScenarioError(f"disturbances = {show(s['disturbances'])}: must be a list of events")
    for k in ("disturbances", "faults"):
        if isinstance(s[k], list) and len(s[k]) > MAX_EVENTS:
            raise ScenarioError(f"{k}: {len(s[k])} entries, over the limit of {MAX_EVENTS}")
    for n, ev in enumerate(s["disturbances"]):
        _validate_disturbance(ev, f"disturbances[{n}]", sim["duration"], count, s["safety"]["max_speed"])
    s["faults"] = faults.validate_faults(s["faults"], count, sim["duration"], sim["dt"])
