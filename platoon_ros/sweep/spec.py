"""The sweep file: read once through ``untrusted``, checked key by key, one line per problem.

A sweep file names a base scenario (a path relative to the sweep file, or an inline mapping),
fixed overrides (``set``, as ``--set``), the ``axes`` (dotted scenario keys), ``repeats`` per
point and, for random axes, ``samples`` and ``seed``. docs/guide/sweeps.md has the format.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from platoon_ros.errors import InputError
from platoon_ros.untrusted import load_yaml_file, show, show_path

MAX_RUNS = 10_000_000  # runs in one sweep (points x repeats)
MAX_AXIS_VALUES = 1_000_000  # values of one grid axis
MAX_BATCH = 100_000
MAX_DEFAULT_BATCH = 256  # runs per batch: large enough for the engine's numpy calls, small enough to resume
TASKS = 64  # a small sweep is still cut into about this many tasks, so every worker gets some
KEYS = ("scenario", "set", "axes", "repeats", "samples", "seed", "batch_size", "name", "linear")
RANDOM_KINDS = ("uniform", "lhs")


class SweepError(InputError):
    """A sweep file or sweep option that cannot be used: one line, exit status 2."""


@dataclass(frozen=True)
class Axis:
    """One axis: ``kind`` is list, linspace, uniform or lhs. Grid axes carry their values; random
    axes their bounds [low, high] (drawn with the sweep's samples and seed)."""

    key: str
    kind: str
    values: tuple = ()
    low: float = 0.0
    high: float = 0.0

    @property
    def random(self) -> bool:
        return self.kind in RANDOM_KINDS


@dataclass(frozen=True)
class SweepSpec:
    name: str
    scenario: dict  # the raw base scenario mapping (not resolved: the overrides apply first)
    fixed: tuple  # ("dotted.key", value) pairs of ``set``
    axes: tuple  # Axis, in file order
    repeats: int = 1
    samples: int = 0  # points drawn for the random axes (0: there are none)
    seed: int = 0
    batch_size: int = MAX_DEFAULT_BATCH
    source: str = ""  # the sweep file's path, for messages
    linear: bool = True  # the linear verdict columns (False: null, not computed)


def load(path: str | Path) -> SweepSpec:
    """Read and check a sweep file."""
    path = Path(path)
    try:
        data = load_yaml_file(path, "sweep file")
    except InputError as err:
        raise SweepError(str(err)) from None
    where = f"sweep file {show_path(path)}"
    return parse(data, path.parent, where, default_name=path.stem)


def parse(data: Any, base_dir: Path, where: str = "sweep", default_name: str = "sweep") -> SweepSpec:
    """A SweepSpec from the file's mapping; ``base_dir`` resolves a relative scenario path."""
    if not isinstance(data, dict):
        raise SweepError(f"{where}: must be a mapping of keys, got {type(data).__name__}")
    for key in data:
        if key not in KEYS:
            raise SweepError(f"{where}: unknown key {show(key)} (known: {', '.join(KEYS)})")
    if "scenario" not in data:
        raise SweepError(f"{where}: scenario: missing (a path or an inline scenario mapping)")
    scenario = _scenario(data["scenario"], base_dir, where)
    fixed = _fixed(data.get("set"), where)
    axes = _axes(data.get("axes"), where)
    repeats = _count(data.get("repeats", 1), f"{where}: repeats", 1, MAX_RUNS)
    has_random = any(a.random for a in axes)
    samples = data.get("samples")
    if has_random:
        if samples is None:
            raise SweepError(f"{where}: samples: missing (random axes need the number of points to draw)")
        samples = _count(samples, f"{where}: samples", 1, MAX_RUNS)
    elif samples is not None:
        raise SweepError(f"{where}: samples: given without a uniform or lhs axis")
    seed = _count(data.get("seed", 0), f"{where}: seed", 0, 2**32 - 1)
    runs = repeats * (samples or 1)
    for a in axes:
        if not a.random:
            runs *= len(a.values)
    default_batch = min(MAX_DEFAULT_BATCH, max(1, -(-runs // TASKS)))
    batch = _count(data.get("batch_size", default_batch), f"{where}: batch_size", 1, MAX_BATCH)
    if runs > MAX_RUNS:
        raise SweepError(f"{where}: {runs} runs (points x repeats): at most {MAX_RUNS}")
    keys = [k for k, _ in fixed]
    for a in axes:
        if a.key in keys:
            raise SweepError(f"{where}: axes.{a.key}: also fixed by set")
    if repeats > 1 and any(k == "network.seed" for k in keys + [a.key for a in axes]):
        raise SweepError(f"{where}: repeats: {repeats} draws channel seeds; network.seed cannot also be set or an axis")
    name = data.get("name", default_name)
    if not isinstance(name, str) or not name or len(name) > 100:
        raise SweepError(f"{where}: name: {show(name)}: must be a short string")
    linear = data.get("linear", True)
    if not isinstance(linear, bool):
        raise SweepError(f"{where}: linear: {show(linear)}: must be true or false")
    return SweepSpec(name, scenario, tuple(fixed), tuple(axes), repeats, samples or 0, seed, batch, where, linear)


def _scenario(value: Any, base_dir: Path, where: str) -> dict:
    if isinstance(value, dict):
        raw = dict(value)
        raw.setdefault("name", "scenario")
        return raw
    if not isinstance(value, str) or not value:
        raise SweepError(f"{where}: scenario: {show(value)}: must be a path or a scenario mapping")
    path = Path(value) if Path(value).is_absolute() else base_dir / value
    try:
        raw = load_yaml_file(path, "scenario file")
    except InputError as err:
        raise SweepError(f"{where}: scenario: {err}") from None
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise SweepError(f"{where}: scenario {show_path(path)}: must be a mapping of keys")
    raw.setdefault("name", path.stem)
    return raw


def _dotted(key: Any, where: str) -> str:
    if not isinstance(key, str) or not key or len(key) > 200 or any(not p for p in key.split(".")):
        raise SweepError(f"{where}: {show(key)}: must be a dotted scenario key such as model.a")
    return key


def _fixed(value: Any, where: str) -> list[tuple[str, Any]]:
    if value is None:
        return []
    if not isinstance(value, dict):
        raise SweepError(f"{where}: set: must be a mapping of dotted keys to values")
    return [(_dotted(k, f"{where}: set"), v) for k, v in value.items()]


def _axes(value: Any, where: str) -> list[Axis]:
    if value is None:
        return []
    if not isinstance(value, dict):
        raise SweepError(f"{where}: axes: must be a mapping of dotted keys to values or {{linspace: ...}}")
    return [_axis(_dotted(k, f"{where}: axes"), v, f"{where}: axes.{k}") for k, v in value.items()]


def _axis(key: str, value: Any, where: str) -> Axis:
    if isinstance(value, list):
        if not value:
            raise SweepError(f"{where}: an empty list")
        if len(value) > MAX_AXIS_VALUES:
            raise SweepError(f"{where}: {len(value)} values: at most {MAX_AXIS_VALUES}")
        return Axis(key, "list", tuple(value))
    if not isinstance(value, dict) or len(value) != 1:
        raise SweepError(
            f"{where}: {show(value)}: must be a list, {{linspace: [start, stop, count]}}, "
            "{uniform: [low, high]} or {lhs: [low, high]}"
        )
    ((kind, args),) = value.items()
    if kind == "linspace":
        if not (isinstance(args, list) and len(args) == 3):
            raise SweepError(f"{where}: linspace: {show(args)}: must be [start, stop, count]")
        start, stop = _number(args[0], f"{where}: linspace start"), _number(args[1], f"{where}: linspace stop")
        n = _count(args[2], f"{where}: linspace count", 1, MAX_AXIS_VALUES)
        return Axis(key, "linspace", tuple(linspace(start, stop, n)))
    if kind in RANDOM_KINDS:
        if not (isinstance(args, list) and len(args) == 2):
            raise SweepError(f"{where}: {kind}: {show(args)}: must be [low, high]")
        low, high = _number(args[0], f"{where}: {kind} low"), _number(args[1], f"{where}: {kind} high")
        if not low < high:
            raise SweepError(f"{where}: {kind}: [{low!r}, {high!r}]: low must be below high")
        return Axis(key, kind, (), low, high)
    raise SweepError(f"{where}: {show(kind)}: unknown axis kind (known: list, linspace, uniform, lhs)")


def linspace(start: float, stop: float, n: int) -> list[float]:
    """``numpy.linspace(start, stop, n)`` as floats (the values the runs get)."""
    import numpy as np

    return [float(v) for v in np.linspace(start, stop, n)]


def _number(v: Any, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise SweepError(f"{where}: {show(v)}: must be a finite number")
    return float(v)


def _count(v: Any, where: str, low: int, high: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or not low <= v <= high:
        raise SweepError(f"{where}: {show(v)}: must be a whole number in {low}..{high}")
    return v
