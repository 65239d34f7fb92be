"""Heterogeneous platoons and mixed traffic: ``vehicles.overrides`` and ``vehicles.mix``, validated.

- ``vehicles.overrides: [{ids: [3, 7], model: {...}, dynamics: {...}}]`` gives chosen vehicles their
  own controller (any registered one, with its own parameters) and their own dynamics (keys given
  replace the scenario's ``dynamics``);
- an override with ``from_time: t`` switches its vehicles to its ``model`` from the first step at or
  after t (``model.schedule``); several of one vehicle with increasing ``from_time`` form a schedule;
- ``vehicles.mix: {model: {...}, fraction: 0.3, placement: random | even, seed: 1}`` gives a
  penetration rate: round(fraction (N - 1)) vehicles among 1..N-1 not already overridden run
  ``model``. The resolved scenario (what a bag stores) lists the chosen ids as one more explicit
  override and ``mix`` is then null, so resolving it again gives the same run.

The open-road leader (vehicle N) follows its prescribed velocity and cannot be overridden.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from platoon_ros.untrusted import show

OVERRIDE_KEYS = ("ids", "model", "dynamics", "from_time")
MIX_KEYS = ("model", "fraction", "placement", "seed")
PLACEMENTS = ("random", "even")


def _key(k: Any) -> str:
    return k if isinstance(k, str) and k.isidentifier() and len(k) <= 40 else show(k)


def resolve(s: dict, typed_model: Any, check_model: Any, check_dynamics: Any, error: type[Exception]) -> None:
    """In place: ``s["vehicles"]["overrides"]`` checked and completed, ``mix`` turned into an override.

    ``typed_model(given, key)`` fills a model mapping's defaults, ``check_model(model, key)`` and
    ``check_dynamics(dyn, key)`` validate them (the scenario's own rules for ``model`` and
    ``dynamics``); ``error`` is the scenario's error class."""
    vehicles, n = s["vehicles"], s["vehicles"]["count"]
    last = n if s["road"]["type"] == "ring" else n - 1  # the open-road leader is prescribed
    given = vehicles["overrides"]
    if not isinstance(given, list):
        raise error(f"vehicles.overrides = {show(given)}: must be a list of {{ids, model, dynamics}}")
    taken: set[int] = set()
    out = []
    for idx, o in enumerate(given):
        key = f"vehicles.overrides[{idx}]"
        if not isinstance(o, dict):
            raise error(f"{key} = {show(o)}: must be a mapping with ids and a model or dynamics")
        for k in o:
            if k not in OVERRIDE_KEYS:
                raise error(f"{key}.{_key(k)}: unknown key (known: {', '.join(OVERRIDE_KEYS)})")
        ids = o.get("ids")
        if not isinstance(ids, list) or not ids:
            raise error(f"{key}.ids = {show(ids)}: must be a non-empty list of vehicle ids")
        for vid in ids:
            if isinstance(vid, bool) or not isinstance(vid, int) or not 1 <= vid <= last:
                raise error(
                    f"{key}.ids: {show(vid)} is not a vehicle id in 1..{last}"
                    + ("" if last == n else " (the open-road leader is prescribed)")
                )
            taken.add(vid)
        if "from_time" in o:
            ft = o["from_time"]
            if isinstance(ft, bool) or not isinstance(ft, (int, float)) or not math.isfinite(ft) or ft < 0:
                raise error(f"{key}.from_time = {show(ft)}: must be a finite number of seconds >= 0")
            if ft > 0 and o.get("dynamics") is not None:
                raise error(
                    f"{key}.dynamics: not with from_time = {ft:g} (a vehicle's dynamics cannot change mid-run;"
                    " give its dynamics in an override without from_time)"
                )
        entry = _entry(s, o, key, typed_model, check_model, check_dynamics, error) | {"ids": sorted(ids)}
        out.append(entry | ({"from_time": float(o["from_time"])} if "from_time" in o else {}))
    mix = vehicles["mix"]
    if mix is not None:
        out.append(_mixed(s, mix, taken, typed_model, check_model, check_dynamics, error))
    vehicles["overrides"] = [o for o in out if o["ids"]]
    vehicles["mix"] = None


def check_times(s: dict, error: type[Exception]) -> None:
    """In place, once ``simulation`` is valid: each override's ``from_time`` within the run, and no
    vehicle overridden twice from one step (model.spec.from_step: the first step at or after it).
    An entry whose step is 0 is the configuration from the start (its ``from_time`` dropped); a
    later one keeps ``from_time`` and drops ``dynamics`` (the vehicle's own stay)."""
    from platoon_ros.model.spec import from_step

    dt, duration = s["simulation"]["dt"], s["simulation"]["duration"]
    seen: set[tuple[int, int]] = set()
    for idx, o in enumerate(s["vehicles"]["overrides"]):
        key = f"vehicles.overrides[{idx}]"
        ft = o.get("from_time", 0.0)
        if ft > duration:
            raise error(f"{key}.from_time = {ft:g}: beyond simulation.duration = {duration:g} s")
        step = from_step(ft, dt)
        if step > round(duration / dt):  # (a duration that is not a whole number of steps)
            raise error(
                f"{key}.from_time = {ft:g}: its step {step} is after the run's last step {round(duration / dt)}"
            )
        for vid in o["ids"]:
            if (vid, step) in seen:
                at = f" from step {step} (from_time {ft:g} s)" if step else ""
                raise error(f"{key}.ids: vehicle {vid} is overridden twice{at}")
            seen.add((vid, step))
        if step == 0:
            o.pop("from_time", None)
        elif s["world"]["engine"] == "sumo":  # its sensed-predecessor path knows no schedule
            raise error(f"{key}.from_time = {ft:g}: a controller switch is not supported with world.engine sumo")
        else:
            o.pop("dynamics", None)


def _entry(
    s: dict, o: dict, key: str, typed_model: Any, check_model: Any, check_dynamics: Any, error: type[Exception]
) -> dict:
    model = typed_model(o["model"], f"{key}.model") if o.get("model") is not None else dict(s["model"])
    check_model(model, f"{key}.model")
    dyn_given = o.get("dynamics") or {}
    if not isinstance(dyn_given, dict):
        raise error(f"{key}.dynamics = {show(dyn_given)}: must be a mapping (tau, accel_max, decel_max)")
    for k in dyn_given:
        if k not in s["dynamics"]:
            raise error(f"{key}.dynamics.{_key(k)}: unknown key (known: {', '.join(s['dynamics'])})")
    dynamics = {**s["dynamics"], **dyn_given}
    check_dynamics(dynamics, f"{key}.dynamics")
    return {"model": model, "dynamics": dynamics}


def _mixed(
    s: dict, mix: Any, taken: set[int], typed_model: Any, check_model: Any, check_dynamics: Any, error: type[Exception]
) -> dict:
    key = "vehicles.mix"
    if not isinstance(mix, dict):
        raise error(f"{key} = {show(mix)}: must be a mapping with a model and a fraction")
    for k in mix:
        if k not in MIX_KEYS:
            raise error(f"{key}.{_key(k)}: unknown key (known: {', '.join(MIX_KEYS)})")
    if mix.get("model") is None:
        raise error(f"{key}.model: missing (the controller the mixed-in vehicles run)")
    fraction = mix.get("fraction")
    if isinstance(fraction, bool) or not isinstance(fraction, (int, float)) or not 0 <= fraction <= 1:
        raise error(f"{key}.fraction = {show(fraction)}: must be a number in [0, 1]")
    placement = mix.get("placement", "random")
    if placement not in PLACEMENTS:
        raise error(f"{key}.placement = {show(placement)}: must be one of {', '.join(PLACEMENTS)}")
    seed = mix.get("seed", s["initial"]["perturbation"]["seed"])
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise error(f"{key}.seed = {show(seed)}: must be a whole number >= 0")
    n = s["vehicles"]["count"]
    candidates = [i for i in range(1, n) if i not in taken]
    k = int(math.floor(fraction * (n - 1) + 0.5))
    if k > len(candidates):
        raise error(
            f"{key}.fraction = {fraction:g}: {k} vehicles, but only {len(candidates)} of 1..{n - 1} are not overridden"
        )
    if placement == "random":
        chosen = sorted(int(i) for i in np.random.default_rng(seed).choice(candidates, size=k, replace=False))
    else:  # evenly spread over the candidates, from the back
        chosen = [candidates[(2 * m + 1) * len(candidates) // (2 * k)] for m in range(k)]
    entry = _entry(s, {"model": mix["model"]}, key, typed_model, check_model, check_dynamics, error)
    return entry | {"ids": chosen}
