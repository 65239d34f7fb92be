"""One batch on a worker: resolve its runs (the ``--set`` path), simulate them as one engine batch,
compute each run's metrics (``analysis.analyze``, as ``platoon analyze --json``) and the linear
verdict of ``platoon stability`` (``stability_report.analyse``, cached per parameter point).

The result is plain columns (lists), so any Dask worker can return it to the client.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import math
from typing import Any

import numpy as np

from platoon_ros import analysis, engine, scenario, stability_report
from platoon_ros.errors import InputError
from platoon_ros.model.spec import Model, Perturbation, Scenario
from platoon_ros.sweep import fastmetrics
from platoon_ros.untrusted import show

# metrics of `platoon analyze --json` that go into the table, by the same names
METRICS = (
    "growth_rate_per_s",
    "headway_std_m",
    "headway_peak_to_peak_m",
    "min_headway_m",
    "collision_count",
    "amplification",
    "converge_time_s",
    "max_abs_acceleration_mps2",
    "max_abs_jerk_mps3",
    "stable",
)
LINEAR = (
    "linear_verdict",
    "linear_max_real_part_per_s",
    "linear_discrete_verdict",
    "linear_discrete_growth_rate_per_s",
    "linear_string_stable",
)
COMPUTED = ("run", "repeat", "seed", "scenario_hash") + METRICS + LINEAR

_linear_cache: dict[str, dict] = {}
_NO_PERTURBATION = Perturbation((0.0, 0.0), (0.0, 0.0), 0)  # per worker process: parameter point -> linear columns


def scenario_hash(s: Scenario) -> str:
    """16 hex digits of the SHA-256 of the resolved scenario (its mapping, ``to_dict()``) as sorted JSON."""
    text = json.dumps(s.to_dict(), sort_keys=True, default=repr)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def run_batch(
    base: dict,
    fixed: list[str],
    runs: list[int],
    repeats: list[int],
    assignments: list[list[tuple[str, Any]]],
    with_linear: bool = True,
) -> dict[str, list]:
    """The table's computed columns for one batch (``runs`` in order)."""
    resolved = resolve_runs(base, fixed, assignments)
    result = engine.simulate_batch(resolved)
    computed = batch_metrics(resolved, result)
    cols: dict[str, list] = {c: [] for c in COMPUTED}
    for r, (run, s) in enumerate(zip(runs, resolved)):
        lin = linear(s) if with_linear else dict.fromkeys(LINEAR)
        row = {"run": run, "repeat": repeats[r], "seed": int(s.network.seed), "scenario_hash": scenario_hash(s)}
        row.update((k, computed[r][k]) for k in METRICS)
        row.update(lin)
        for c in COMPUTED:
            cols[c].append(row[c])
    return cols


def batch_metrics(resolved: list[Scenario], result: Any) -> list[dict]:
    """``metrics`` of every run of a batch, computed across runs (``fastmetrics``: the same bits)."""
    groups: dict[tuple, list[int]] = {}
    runs = [result.run(r) for r in range(len(resolved))]
    for r, (s, one) in enumerate(zip(resolved, runs)):
        key = (fastmetrics.metric_key(s), one.position.shape, s.simulation.dt)
        groups.setdefault(key, []).append(r)
    out: list[dict] = [{} for _ in resolved]
    for members in groups.values():
        s = resolved[members[0]]
        position = np.concatenate([runs[r].position for r in members], axis=1)
        acceleration = np.concatenate([runs[r].acceleration for r in members], axis=1)
        for r, m in zip(members, fastmetrics.analyze_many(s, bag_time(s, position.shape[0]), position, acceleration)):
            out[r] = m
    return out


def bag_time(s: Scenario, states: int) -> np.ndarray:
    """A bag's time base: whole nanoseconds, ``j * dt_ns / 1e9`` (differs from ``j * dt`` in the last
    bit, which moves a least-squares growth rate by as much)."""
    dt_ns = int(round(s.simulation.dt * 1e9))
    return (np.arange(states, dtype=np.int64) * dt_ns) / 1e9


def resolve_runs(base: dict, fixed: list[str], assignments: list[list[tuple[str, Any]]]) -> list[Scenario]:
    """Each run's resolved scenario: ``base`` with the ``fixed`` ``--set`` items, then its (dotted key,
    value) assignments; equal to ``scenario.resolve(base, fixed + the assignments as --set items)``.

    The first run is resolved in full; a later run that sets the same keys, all of them keys
    ``scenario.with_values`` checks on their own (a controller parameter, ``network.seed``), is
    the first run's typed scenario with its values replaced: the same checks and errors, at a
    fraction of a full resolution."""
    raw = copy.deepcopy(base)
    for item in fixed:
        scenario.apply_override(raw, item)
    out: list[Scenario] = []
    first: Scenario | None = None
    first_keys: list[str] = []
    for items in assignments:
        for key, value in items:
            set_dotted(raw, key, value)  # raw stays what every run before set, as in a full resolution
        keys = [k for k, _v in items]
        s = scenario.with_values(first, items) if first is not None and keys == first_keys else None
        if s is None:
            s = scenario.resolve(raw)  # resolve copies raw: the next run's values replace these
            if first is None:
                first, first_keys = s, keys
        out.append(s)
    return out


def set_dotted(raw: dict, key: str, value: Any) -> None:
    """``scenario.apply_override(raw, f"{key}={text}")`` for the value ``text`` reads as, without
    parsing text again: the same walk (missing or null levels become mappings), the same error."""
    node = raw
    parts = key.split(".")
    for p in parts[:-1]:
        if p not in node or node[p] is None:
            node[p] = {}
        if not isinstance(node[p], dict):
            raise scenario.ScenarioError(f"--set {show(key)}: {show(p)} is not a mapping")
        node = node[p]
    node[parts[-1]] = copy.deepcopy(value)


def metrics(s: Scenario, one: Any) -> dict:
    """``analysis.analyze`` of one run of the engine on the bag's time base: ``platoon analyze --json``
    of its bag. The reference ``batch_metrics`` is tested against."""
    ser = analysis.series(
        s, bag_time(s, one.position.shape[0]), one.position[:, 0], one.velocity[:, 0], one.acceleration[:, 0]
    )
    return analysis.analyze(ser)


def linear(s: Scenario) -> dict:
    """The linear verdict columns; None where ``platoon stability`` has none (no equilibrium, a law
    it cannot linearise)."""
    key = repr(_parameters(s))
    hit = _linear_cache.get(key)
    if hit is not None:
        return hit
    out: dict[str, Any] = dict.fromkeys(LINEAR)
    try:
        rep = stability_report.analyse(s)
    except InputError:
        rep = None
    if rep is not None:
        out["linear_verdict"] = rep["continuous"]["verdict"]
        out["linear_max_real_part_per_s"] = _finite(rep["continuous"]["max_real_part"])
        out["linear_discrete_verdict"] = rep["discrete"]["verdict"]
        out["linear_discrete_growth_rate_per_s"] = _finite(rep["discrete"]["growth_rate"])
        if "string" in rep:
            out["linear_string_stable"] = rep["string"]["string_stable"]
    if len(_linear_cache) > 100_000:
        _linear_cache.clear()
    _linear_cache[key] = out
    return out


def _parameters(s: Scenario) -> tuple[Scenario, list[tuple[str, float]]]:
    """What the linear analysis depends on: the scenario without its name, seeds and perturbation
    (the model's parameters sorted: equal points, equal keys)."""
    p = dataclasses.replace(
        s,
        name="",
        description="",
        disturbances=(),
        faults=(),
        model=Model(s.model.type, {}),
        initial=dataclasses.replace(s.initial, perturbation=_NO_PERTURBATION),
        network=dataclasses.replace(s.network, seed=0),
    )
    return p, sorted(s.model.params.items())


def _finite(v: Any) -> float | None:
    return float(v) if v is not None and math.isfinite(v) else None
