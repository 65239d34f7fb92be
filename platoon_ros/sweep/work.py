"""One batch on a worker: resolve its runs (the ``--set`` path), simulate them as one engine batch,
compute every run's metrics at once (``analysis.run_metrics``, as ``platoon analyze --json``) and the linear
verdict of ``platoon stability`` (``stability_report.analyse``, cached per parameter point).

The result is plain columns (lists), so any Dask worker can return it to the client.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import math
import re
from typing import Any

import numpy as np

from platoon_ros import analysis, engine, scenario
from platoon_ros.errors import InputError
from platoon_ros.model.spec import Link, Model, Perturbation, Scenario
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
    return _digest(json.dumps(s.to_dict(), sort_keys=True, default=repr))


def _digest(text: str) -> str:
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
    resolved, shared = _resolve_runs(base, fixed, assignments)
    result = engine.simulate_batch(resolved)
    cols: dict[str, list] = {"run": list(runs), "repeat": list(repeats)}
    cols["seed"] = [int(s.network.seed) for s in resolved]
    cols["scenario_hash"] = _hashes(resolved, shared)
    cols.update(batch_metrics(resolved, result))
    lin = [linear(s) if with_linear else dict.fromkeys(LINEAR) for s in resolved]
    cols.update((c, [row[c] for row in lin]) for c in LINEAR)
    return {c: cols[c] for c in COMPUTED}


def run_batches(
    base: dict,
    fixed: list[str],
    batches: list[tuple[list[int], list[int], list[list[tuple[str, Any]]]]],
    with_linear: bool = True,
) -> list[dict[str, list]]:
    """``run_batch`` of each (runs, repeats, assignments) of a task: one Dask task holds several
    batches, so that Dask's cost per task is paid once per second or so of work, not per batch."""
    return [run_batch(base, fixed, runs, repeats, assign, with_linear) for runs, repeats, assign in batches]


CHUNK_VALUES = 1 << 17  # values of a (T, runs, N) block the metrics take at once: it stays in cache


def batch_metrics(resolved: list[Scenario], result: Any) -> dict[str, list]:
    """The table's metric columns (``METRICS``) of every run of a batch: ``analysis.run_metrics``
    across the runs of each engine batch, so each value is ``platoon analyze --json``'s of the run.
    In blocks of runs that fit in cache (a run's values do not depend on the others in its block)."""
    out: dict[str, list] = {k: [None] * len(resolved) for k in METRICS}
    for members, position, acceleration in _parts(result):
        s = resolved[members[0]]
        ring = s.road.ring
        time = bag_time(s, position.shape[0])
        step = max(2, CHUNK_VALUES // max(1, position.shape[0] * position.shape[2]))
        for lo in range(0, len(members), step):
            block = members[lo : lo + step]
            length = np.asarray([resolved[i].road.length for i in block], dtype=float) if ring else None
            h = _headways(position[:, lo : lo + step], length)
            if not ring:
                h = h[:, :, :-1]  # the open-road leader has no headway
            m = analysis.run_metrics(
                time,
                h,
                acceleration[:, lo : lo + step],
                np.asarray([float(resolved[i].initial.headway) for i in block]),
                float(s.vehicles.length),
                ring,
                locate=False,
            )
            for key, values in analysis.table_columns(m).items():
                column = out[key]
                for i, v in zip(block, values):
                    column[i] = v
    return out


def _parts(result: Any) -> list[tuple[list[int], np.ndarray, np.ndarray]]:
    """(scenario indices, (T, R, N) positions, accelerations) of each engine batch of ``result``."""
    if isinstance(result, engine.BatchResult):
        return [(list(range(len(result))), result.position, result.acceleration)]
    members: dict[int, list[tuple[int, int]]] = {}
    for i, (part, k) in result.where.items():
        members.setdefault(part, []).append((k, i))
    out = []
    for part, pairs in sorted(members.items()):
        pairs.sort()
        p = result.parts[part]
        out.append(([i for _k, i in pairs], p.position, p.acceleration))
    return out


def _headways(position: np.ndarray, ring_length: np.ndarray | None) -> np.ndarray:
    """``platoon.headways`` of (T, R, N) positions with each run's ring length, the same values: a
    shifted subtraction along each step's row of R x N values (whose wrapped-around last columns are
    then overwritten), read straight from a block of runs of the history: no copy of the block."""
    x = np.asarray(position, dtype=float)
    h = np.empty(x.shape)
    steps = x.shape[0]
    xf = x.reshape(steps, -1)  # a view for a block of runs of a C-ordered history (else a copy)
    hf = h.reshape(steps, -1)
    np.subtract(xf[:, 1:], xf[:, :-1], out=hf[:, :-1])
    h[..., -1] = x[..., 0] + ring_length - x[..., -1] if ring_length is not None else np.nan
    return h


def bag_time(s: Scenario, states: int) -> np.ndarray:
    """A bag's time base: whole nanoseconds, ``j * dt_ns / 1e9`` (differs from ``j * dt`` in the last
    bit, which moves a least-squares growth rate by as much)."""
    dt_ns = int(round(s.simulation.dt * 1e9))
    return (np.arange(states, dtype=np.int64) * dt_ns) / 1e9


def resolve_runs(base: dict, fixed: list[str], assignments: list[list[tuple[str, Any]]]) -> list[Scenario]:
    """Each run's resolved scenario: ``base`` with the ``fixed`` ``--set`` items, then its (dotted key,
    value) assignments; equal to ``scenario.resolve(base, fixed + the assignments as --set items)``."""
    return _resolve_runs(base, fixed, assignments)[0]


def _resolve_runs(
    base: dict, fixed: list[str], assignments: list[list[tuple[str, Any]]]
) -> tuple[list[Scenario], list[Scenario | None]]:
    """``resolve_runs``, and for each run the scenario it was derived from by ``with_values`` (None:
    resolved in full).

    The first run is resolved in full; a later run that sets the same keys, all of them keys
    ``scenario.with_values`` checks on their own (a controller parameter, ``network.seed``), is
    the first run's typed scenario with its values replaced: the same checks and errors, at a
    fraction of a full resolution."""
    raw = copy.deepcopy(base)
    for item in fixed:
        scenario.apply_override(raw, item)
    out: list[Scenario] = []
    derived: list[Scenario | None] = []
    first: Scenario | None = None
    first_keys: list[str] = []
    for items in assignments:
        for key, value in items:
            set_dotted(raw, key, value)  # raw stays what every run before set, as in a full resolution
        keys = [k for k, _v in items]
        s = scenario.with_values(first, items) if first is not None and keys == first_keys else None
        derived.append(first if s is not None else None)
        if s is None:
            s = scenario.resolve(raw)  # resolve copies raw: the next run's values replace these
            if first is None:
                first, first_keys = s, keys
        out.append(s)
    return out, derived


_SLOT = "@@platoon-sweep-slot-{}@@"
_SLOTS = re.compile(r'"@@platoon-sweep-slot-(\d+)@@"')


def _hashes(resolved: list[Scenario], derived: list[Scenario | None]) -> list[str]:
    """``scenario_hash`` of each run. A run derived from another by ``with_values`` differs from it
    only in the controller's parameters, the links' delay, jitter and loss and ``network.seed``: its
    JSON text is the other's with those values written in (one text per batch, split at the values),
    so only the SHA-256 is per run."""
    templates: dict[tuple[int, bool], tuple[list[str], list[Any]] | None] = {}
    out = []
    for s, origin in zip(resolved, derived):
        t = None
        if origin is not None and s.model.params.keys() == origin.model.params.keys():
            net, first = s.network, origin.network  # with_values keeps a link it does not change
            key = (id(origin), net.leader is not first.leader or net.predecessor is not first.predecessor)
            if key not in templates:
                templates[key] = _template(origin, key[1])
            t = templates[key]
        if t is None:
            out.append(scenario_hash(s))
            continue
        texts, getters = t
        values = [json.dumps(get(s)) for get in getters]
        out.append(_digest("".join(x for pair in zip(texts, values) for x in pair) + texts[-1]))
    return out


_LINKS = tuple((link, field) for link in ("leader", "predecessor") for field in ("delay", "jitter", "loss"))


def _template(origin: Scenario, links: bool) -> tuple[list[str], list[Any]] | None:
    """``origin``'s sorted JSON split at its controller parameters, seed and (``links``) the links'
    values (the texts between them), and how to read each of those values from a derived run; None
    if a slot is not unique. Without ``links`` the links are the origin's (written in as text)."""
    names = sorted(origin.model.params)
    slots: dict[str, Any] = {name: _SLOT.format(i) for i, name in enumerate(names)}
    seed: Any = _SLOT.format(len(names))
    net = dataclasses.replace(origin.network, seed=seed)
    if links:
        mark: dict[tuple[str, str], Any] = {lf: _SLOT.format(len(names) + 1 + i) for i, lf in enumerate(_LINKS)}
        leader = Link(mark["leader", "delay"], mark["leader", "jitter"], mark["leader", "loss"])
        pred = Link(mark["predecessor", "delay"], mark["predecessor", "jitter"], mark["predecessor", "loss"])
        net = dataclasses.replace(net, leader=leader, predecessor=pred)
    marked = dataclasses.replace(origin, model=Model(origin.model.type, slots), network=net)
    parts = _SLOTS.split(json.dumps(marked.to_dict(), sort_keys=True, default=repr))
    texts, order = parts[0::2], [int(i) for i in parts[1::2]]
    if sorted(order) != list(range(len(names) + 1 + (len(_LINKS) if links else 0))):
        return None
    readers: list[Any] = [lambda s, n=n: s.model.params[n] for n in names]
    readers.append(lambda s: s.network.seed)
    readers += [lambda s, lf=lf: getattr(getattr(s.network, lf[0]), lf[1]) for lf in _LINKS]
    return texts, [readers[i] for i in order]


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
    from platoon_ros import stability_report  # scipy: imported only by sweeps with the linear verdict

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
