"""Scenario files: load, apply ``--set`` overrides, fill defaults, validate once.

A scenario is a YAML mapping (docs/guide/scenarios.md). ``load_scenario`` and ``resolve`` return
the typed :class:`~platoon_ros.model.spec.Scenario` (frozen dataclasses, every default filled in);
its ``to_dict()`` is the resolved mapping every run keeps (in its bag, on ``/world/scenario``).
Any problem raises :class:`ScenarioError`, whose message is one line naming the key and the value.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

from platoon_ros import mixed
from platoon_ros.errors import InputError
from platoon_ros.model import controllers
from platoon_ros.model.errors import ScenarioError as ScenarioError  # re-exported
from platoon_ros.model.spec import Disturbance, Model
from platoon_ros.model.spec import Scenario as Scenario  # re-exported
from platoon_ros.model.spec import steps_of as steps_of  # re-exported
from platoon_ros.untrusted import load_yaml, load_yaml_file, show, show_path

# Input limits (docs/reference/input-limits.md). The file size, nesting and alias bounds are
# platoon_ros.untrusted's.
MAX_VEHICLES = 1000
MAX_STEPS = 10_000_000
MAX_STATE_VALUES = 25_000_000  # vehicles.count * (steps + 1): each state array is at most 200 MB
MAX_ACCELERATION = 100.0  # m/s^2, about 10 g: no vehicle brakes or accelerates harder
MAX_EVENTS = 10_000  # entries of disturbances, and of faults


ROAD_TYPES = ("ring", "open", "sumo")
OV_TYPES = ("cosine", "triangular", "tanh")
LEADER_TYPES = ("ring_follow", "sinusoid")
TIME_MODES = ("lockstep", "realtime")

_LINK = {"delay": 0.0, "jitter": 0.0, "loss": 0.0}

# Defaults for every key; None means "derived" (filled in by _derive).
DEFAULTS: dict[str, Any] = {
    "name": None,
    "description": "",
    # net..lane: type sumo (lane: an alias of lanes)
    "road": {"type": "ring", "length": None, "net": None, "route": None, "lanes": None, "lane": None},
    "vehicles": {"count": 12, "length": 5.0, "overrides": [], "mix": None},  # platoon_ros.mixed
    "model": None,  # {type: a registered controller, its parameters}; default povm
    "optimal_velocity": None,
    "leader": None,
    "initial": {"headway": None, "perturbation": {"position": [0.0, 0.0], "velocity": [0.0, 0.0], "seed": 1}},
    "simulation": {"dt": 0.1, "duration": 60.0, "time_mode": "lockstep"},
    "network": {"leader": dict(_LINK), "predecessor": dict(_LINK), "seed": None},
    # each vehicle's actuator (model.kernel.Dynamics): the command clipped to [-decel_max, accel_max],
    # then a first-order lag tau (s); the defaults are today's point masses, bit for bit
    # what advances the state (platoon_ros.sumo: docs/guide/sumo.md)
    "world": {"engine": "internal", "seed": None, "traffic_flow": 0.0, "cut_in_policy": "fallback", "gui": False},
    "dynamics": {"tau": 0.0, "accel_max": math.inf, "decel_max": math.inf},
    "disturbances": [],
    "faults": [],
    # how vehicles and the world answer faults (platoon_ros.model.faults.SAFETY_DEFAULTS)
    "safety": {
        "stale_after": 1.0,
        "max_speed": 60.0,
        "future_tolerance": 0.0,
        "timeout_policy": "hold",
        "brake_deceleration": 3.0,
    },
}

_OV_KEYS = {
    "cosine": {"type": "cosine", "h_min": 7.0, "h_max": 37.0, "v_max": 20.0},
    "triangular": {"type": "triangular", "v_max": 30.0, "rho_c": 5.0 / 37.0, "rho_max": 5.0 / 7.0},
    "tanh": {"type": "tanh", "v_max": 20.0, "h_c": 22.0, "width": 8.0},
}
_LEADER_KEYS = {
    "ring_follow": {"type": "ring_follow"},
    "sinusoid": {"type": "sinusoid", "v0": 15.0, "amplitude": 5.0, "period": 10.0},
}
_DISTURBANCE_KEYS = {"time", "vehicle", "set_velocity", "acceleration", "duration"}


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


def with_values(s: Scenario, items: Sequence[tuple[str, Any]]) -> Scenario | None:
    """``s`` (resolved) with the (dotted key, value) ``items`` set and checked as :func:`resolve`
    checks them, with the same one-line errors, without resolving the whole scenario again (the
    sweep's hot path). Only for keys nothing else derives from or is checked against: a parameter
    of ``s``'s controller (no ``vehicles.overrides``) and ``network.seed``; None for any other key
    (then resolve in full)."""
    law = controllers.registry()[s.model.type]
    names = {prm.name for prm in law.params}
    model: dict[str, Any] | None = None
    seed: Any = s.network.seed
    for key, value in items:
        section, _, name = key.partition(".")
        if value is None:  # null: a default or a derived value
            return None
        if section == "model" and name in names and not s.vehicles.overrides:
            model = model if model is not None else {"type": s.model.type, **s.model.params}
            model[name] = value
        elif key == "network.seed":
            seed = value
        else:
            return None
    if model is not None:  # resolve's order: the model before the network
        _check_model(model, "model")
    if not _is_int(seed) or seed < 0:
        raise ScenarioError(f"network.seed = {show(seed)}: must be a whole number >= 0")
    out = s
    if model is not None:
        out = dataclasses.replace(out, model=Model(s.model.type, {k: v for k, v in model.items() if k != "type"}))
    if seed != s.network.seed:
        out = dataclasses.replace(out, network=dataclasses.replace(s.network, seed=seed))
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


# --- internals --------------------------------------------------------------------------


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


DEFAULT_CONTROLLER = "povm"


def _controller_keys() -> dict[str, dict[str, Any]]:
    """Every registered controller's keys and defaults, as ``model:`` takes them."""
    try:
        registry = controllers.registry()
    except controllers.ControllerError as err:
        raise ScenarioError(str(err)) from None
    return {name: {"type": name, **cls.defaults()} for name, cls in registry.items()}


def _typed(given: Any, table: dict[str, Any], key: str, what: str = "type") -> dict[str, Any]:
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
    law = controllers.registry()[model["type"]]
    for prm in law.params:
        reason = prm.check(model[prm.name])
        if reason is not None:
            raise ScenarioError(f"{key}.{prm.name} = {show(model[prm.name])}: {reason} (controller {law.name})")
        model[prm.name] = float(model[prm.name])
    reason = law.check({prm.name: model[prm.name] for prm in law.params})
    if reason is not None:
        raise ScenarioError(f"{key}: {reason} (controller {law.name})")


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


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
