"""From a SweepSpec to runs and batches: the points of the axes, the repeats' channel seeds, the
overrides each run applies (the ``--set`` path: ``scenario.resolve(base, ["key=value", ...])``).

Run ``i`` is the i-th of: grid points (the axes' product, the last grid axis fastest), then for
each grid point every random sample, then every repeat. A batch is one engine batch
(``engine.batch_key``): runs may differ in anything the engine vectorises (controller parameters,
V's parameters, the start, the channel, seeds, faults, disturbances, dynamics, the ring's length),
never in a value of a shape axis (``shapes``); within that, runs of equal values are adjacent.
"""

from __future__ import annotations

import hashlib
import itertools
import json
from dataclasses import dataclass
from typing import Any

import numpy as np
import yaml

from platoon_ros.sweep.spec import SweepSpec

VECTOR_KEYS = ("model.a", "model.b")  # the engine runs these as arrays in one batch
# keys that can change engine.batch_key (N, steps, dt, road type, vehicle length, V's form, leader
# type, world, controller per vehicle): a batch never mixes their values
SHAPE_SECTIONS = ("vehicles", "simulation", "world")
SHAPE_KEYS: tuple[str, ...] = ("model", "model.type", "road", "road.type", "leader", "leader.type")
SHAPE_KEYS += ("optimal_velocity", "optimal_velocity.type")
PLAN_VERSION = 2  # 2: the growth rate by the written-out least squares (its last bits): no resume across


def shapes(key: str) -> bool:
    """Whether an axis ``key`` may change the runs' ``engine.batch_key``."""
    return key in SHAPE_KEYS or key.split(".", 1)[0] in SHAPE_SECTIONS


@dataclass(frozen=True)
class Plan:
    spec: SweepSpec
    columns: tuple  # the axes' dotted keys, in file order
    points: list  # one tuple of axis values per point (grid x samples), in run order
    base_seed: int  # network.seed of the resolved base scenario: repeat r runs with base_seed + r
    batches: list  # lists of run indices

    @property
    def runs(self) -> int:
        return len(self.points) * self.spec.repeats

    def point_of(self, run: int) -> tuple[tuple, int]:
        """(axis values, repeat) of a run."""
        return self.points[run // self.spec.repeats], run % self.spec.repeats

    def overrides(self, run: int) -> list[str]:
        """The ``--set`` items of a run: the fixed ones, its axis values, its channel seed."""
        values, repeat = self.point_of(run)
        items = [f"{k}={yaml_text(v)}" for k, v in self.spec.fixed]
        items += [f"{k}={yaml_text(v)}" for k, v in zip(self.columns, values)]
        if self.spec.repeats > 1:
            items.append(f"network.seed={self.base_seed + repeat}")
        return items

    def assignments(self, run: int) -> list[tuple[str, object]]:
        """The run's axis values and channel seed as (dotted key, value), after the fixed items:
        what ``overrides`` writes as text, without the text (``work.set_dotted`` applies them)."""
        values, repeat = self.point_of(run)
        out = list(zip(self.columns, values))
        if self.spec.repeats > 1:
            out.append(("network.seed", self.base_seed + repeat))
        return out

    def fingerprint(self) -> str:
        """What the stored batches were computed from: a resumed sweep must have the same."""
        text = json.dumps(
            [
                PLAN_VERSION,
                self.spec.scenario,
                self.spec.fixed,
                self.columns,
                self.points,
                self.spec.repeats,
                self.base_seed,
                self.batches,
                self.spec.linear,
            ],
            sort_keys=True,
            default=repr,
        )
        return hashlib.sha256(text.encode()).hexdigest()


def yaml_text(value: Any) -> str:
    """``value`` as ``--set`` takes it (YAML that reads back as the same value, floats bit for bit)."""
    text = yaml.safe_dump(value, default_flow_style=True, width=1 << 30)
    return text[: -len("\n...\n")] if text.endswith("\n...\n") else text.rstrip("\n")


def random_samples(spec: SweepSpec) -> list[tuple]:
    """``samples`` joint draws of the random axes (file order), from one generator seeded with ``seed``.

    uniform: low + (high - low) u, u ~ U[0, 1). lhs (Latin hypercube): sample j of an axis lies in
    stratum perm[j] of ``samples`` equal strata, a random permutation per axis, so every stratum
    holds exactly one sample.
    """
    rng = np.random.default_rng(spec.seed)
    k = spec.samples
    cols = []
    for axis in spec.axes:
        if not axis.random:
            continue
        if axis.kind == "uniform":
            u = rng.random(k)
        else:
            u = (rng.permutation(k) + rng.random(k)) / k
        cols.append([float(v) for v in axis.low + (axis.high - axis.low) * u])
    return list(zip(*cols)) if cols else [()]


def points(spec: SweepSpec) -> list[tuple]:
    """Every point: axis values in file order, grid product (last grid axis fastest) x random samples."""
    grid = [a for a in spec.axes if not a.random]
    samples = random_samples(spec)
    out = []
    for g in itertools.product(*(a.values for a in grid)):
        for r in samples:
            gi, ri = iter(g), iter(r)
            out.append(tuple(next(ri) if a.random else next(gi) for a in spec.axes))
    return out


def make_plan(spec: SweepSpec, base_seed: int) -> Plan:
    columns = tuple(a.key for a in spec.axes)
    pts = points(spec)
    repeats = spec.repeats
    vector = [i for i, c in enumerate(columns) if c in VECTOR_KEYS]
    shape = [i for i, c in enumerate(columns) if shapes(c)]
    rest = [i for i in range(len(columns)) if i not in vector and i not in shape]

    def order(run: int) -> tuple:
        values = pts[run // repeats]
        return (
            tuple(repr(values[i]) for i in shape),
            tuple(repr(values[i]) for i in rest),
            run % repeats,
            run,
        )

    batches: list[list[int]] = []
    last_shape = None
    for run in sorted(range(len(pts) * repeats), key=order):
        this_shape = tuple(repr(pts[run // repeats][i]) for i in shape)
        if not batches or len(batches[-1]) >= spec.batch_size or this_shape != last_shape:
            batches.append([])
        batches[-1].append(run)
        last_shape = this_shape
    return Plan(spec, columns, pts, base_seed, batches)
