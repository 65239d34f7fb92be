"""The vehicles of ``vehicles.overrides`` as groups of the Fleet's columns, and parameter columns.

A parameter is a float, or an array broadcasting against a (runs, columns) observation: a (runs, 1)
column where it differs between runs, a (runs or 1, columns) block where it differs between columns.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from platoon_ros.model import controllers
from platoon_ros.model.controllers.base import Controller
from platoon_ros.model.platoon import Platoon


class Group:
    """Vehicles of ``vehicles.overrides`` that run one controller with one set of parameters."""

    def __init__(self, law: Controller, k: dict[str, Any], cols: np.ndarray, ring: bool, n: int):
        self.law, self.cols = law, cols
        self.role = f"group:{law.name}:{cols[0]}"
        self.closure: tuple[Controller, dict[str, Any]] | None = None
        has_leader = ring and cols[-1] == n - 1
        self.followers = cols != n - 1
        if has_leader:
            closure, ck = law.ring_closure(k)
            if type(closure) is type(law):
                k = {name: with_last_column(k[name], ck[name], len(cols)) for name in k}
            else:  # over the leader's column alone
                self.closure = (closure, {name: last_column(v) if np.ndim(v) == 2 else v for name, v in ck.items()})
        self.k = k
        self.fallback = law.fallback(k)


def override_groups(p: Platoon, runs: int) -> list[tuple[Controller, dict[str, Any], np.ndarray]]:
    """The vehicles of ``vehicles.overrides`` by controller; a parameter that differs between
    their columns (or runs: a (runs,) array) becomes a (runs or 1, columns) array."""
    by_law: dict[str, list[tuple[int, Any]]] = {}
    for vid, (name, params) in sorted((p.overrides or {}).items()):
        by_law.setdefault(name, []).append((vid - 1, params))
    out = []
    for name, members in by_law.items():
        k: dict[str, Any] = {}
        for key in members[0][1]:
            values = [params[key] for _, params in members]
            if all(np.ndim(v) == 0 and v == values[0] for v in values):
                k[key] = values[0]
            else:
                rows = runs if any(np.ndim(v) for v in values) else 1
                k[key] = np.stack([np.broadcast_to(np.asarray(v, dtype=float), (rows,)) for v in values], axis=1)
        out.append((controllers.get(name), k, np.array([c for c, _ in members])))
    return out


def column(value: Any) -> Any:
    arr = np.asarray(value, dtype=float)
    return float(arr) if arr.ndim == 0 else arr.reshape(-1, 1)


def with_last_column(value: Any, last: Any, n: int) -> Any:
    """A parameter whose last column (the ring leader's) takes the closure's value."""
    if last is value:
        return value
    out = np.array(np.broadcast_to(value, np.broadcast_shapes(np.shape(value), np.shape(last), (1, n))), dtype=float)
    out[..., -1] = np.broadcast_to(np.asarray(last, dtype=float), out.shape)[..., -1]
    return out


def last_column(a: Any) -> Any:
    return a[:, -1:] if isinstance(a, np.ndarray) else a
