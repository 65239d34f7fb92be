"""Optimal velocity functions V(h): the target speed for a headway h (head to head, metres).

Every function works elementwise on numpy arrays and on plain floats, and has a
``derivative`` used by the stability analysis. They are used exactly as defined:
no clamping of headways, so a negative headway gives V = 0 as the formulas say.

``scalar(h)`` is the same function on one Python float, without numpy's per-call overhead
(about 4 us for a 0-d array against 0.2 us): a vehicle node evaluates V once or twice per
step on scalars. It does exactly ``__call__``'s operations in the same order, so it returns
the same bits (``test/test_fast_paths.py`` checks it): Python float arithmetic is IEEE double
like numpy's, and ``math.cos`` is used only where it agrees with ``np.cos`` (checked at import,
see ``_COS``). ``tanh`` keeps ``np.tanh``: numpy's SIMD tanh differs from ``math.tanh`` in the
last bit for about one value in ten.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from platoon_ros.errors import InputError
from platoon_ros.model import spec as spec_


def _pick_cos() -> Callable[[float], float]:
    """``math.cos`` if it gives ``np.cos``'s bits on a dense sample of [0, pi] (the only range
    ``CosineOV`` uses), else a float wrapper of ``np.cos``, so the scalar path never differs."""
    x = np.linspace(0.0, np.pi, 4097)
    x = np.concatenate([x, np.random.default_rng(7).uniform(0.0, np.pi, 4096)])
    if np.array_equal(np.cos(x), np.array([math.cos(t) for t in x.tolist()])):
        return math.cos
    return lambda t: float(np.cos(t))


_COS: Callable[[float], float] = _pick_cos()
_CLIP_FROM = 4096  # values: where np.clip's one pass beats maximum + minimum (measured, numpy 2.3)
_PI = float(np.pi)
_INF = math.inf


@dataclass(frozen=True)
class CosineOV:
    """The paper's eq. (ovf1): 0 below h_min, v_max above h_max, a half cosine between."""

    h_min: float
    h_max: float
    v_max: float

    def __call__(self, headway: ArrayLike) -> Any:
        h = np.asarray(headway, dtype=float)
        s = np.clip((h - self.h_min) / (self.h_max - self.h_min), 0.0, 1.0)
        return 0.5 * self.v_max * (1.0 - np.cos(np.pi * s))

    def scalar(self, h: float) -> float:
        """``__call__`` on one float (``np.clip`` keeps NaN, as these comparisons do)."""
        s = (h - self.h_min) / (self.h_max - self.h_min)
        if s < 0.0:
            s = 0.0
        elif s > 1.0:
            s = 1.0
        return 0.5 * self.v_max * (1.0 - _COS(_PI * s))

    def inplace(self, h: np.ndarray) -> np.ndarray:
        """``__call__`` written into ``h`` itself (a float64 array): the same operations, no temporaries."""
        np.subtract(h, self.h_min, out=h)
        np.divide(h, self.h_max - self.h_min, out=h)
        # np.clip(h, 0, 1): one pass over a large block, two cheaper calls on a small one; the two
        # differ only on -0.0 (clip keeps it), and cos(pi -0.0) = cos(0.0): V is the same either way
        if h.size >= _CLIP_FROM:
            np.clip(h, 0.0, 1.0, out=h)
        else:
            np.maximum(h, 0.0, out=h)
            np.minimum(h, 1.0, out=h)
        np.multiply(np.pi, h, out=h)
        np.cos(h, out=h)
        np.subtract(1.0, h, out=h)
        np.multiply(0.5 * self.v_max, h, out=h)
        return h

    def derivative(self, headway: ArrayLike) -> Any:
        h = np.asarray(headway, dtype=float)
        inside = (h > self.h_min) & (h < self.h_max)
        width = self.h_max - self.h_min
        s = (h - self.h_min) / width
        return np.where(inside, 0.5 * self.v_max * np.pi / width * np.sin(np.pi * s), 0.0)


@dataclass(frozen=True)
class TriangularOV:
    """V_I of the paper's open-road simulation: the triangular fundamental diagram.

    Occupancy rho(h) = length / h; v_max for rho <= rho_c, 0 for rho >= rho_max, and
    v_max rho_c (rho - rho_max) / (rho (rho_c - rho_max)) between.
    """

    v_max: float
    rho_c: float
    rho_max: float
    length: float

    def __call__(self, headway: ArrayLike) -> Any:
        h = np.asarray(headway, dtype=float)
        with np.errstate(divide="ignore", invalid="ignore"):
            rho = np.where(h > 0, self.length / np.where(h > 0, h, 1.0), np.inf)
            congested = self.v_max * self.rho_c * (rho - self.rho_max) / (rho * (self.rho_c - self.rho_max))
        return np.where(rho <= self.rho_c, self.v_max, np.where(rho >= self.rho_max, 0.0, congested))

    def scalar(self, h: float) -> float:
        """``__call__`` on one float: the same branches (NaN and h <= 0 give rho = inf, V = 0)."""
        rho = self.length / h if h > 0 else _INF
        if rho <= self.rho_c:
            return float(self.v_max)
        if rho >= self.rho_max:
            return 0.0
        return self.v_max * self.rho_c * (rho - self.rho_max) / (rho * (self.rho_c - self.rho_max))

    def derivative(self, headway: ArrayLike) -> Any:
        # In the congested branch V = c (1 - rho_max h / l) with c = v_max rho_c / (rho_c - rho_max).
        h = np.asarray(headway, dtype=float)
        c = self.v_max * self.rho_c / (self.rho_c - self.rho_max)
        h_c = self.length / self.rho_c
        h_jam = self.length / self.rho_max
        inside = (h > h_jam) & (h < h_c)
        return np.where(inside, -c * self.rho_max / self.length, 0.0)


@dataclass(frozen=True)
class TanhOV:
    """Bando's form V(h) = v_max / 2 (tanh((h - h_c) / width) + tanh(h_c / width))."""

    v_max: float
    h_c: float
    width: float = 1.0

    def __call__(self, headway: ArrayLike) -> Any:
        h = np.asarray(headway, dtype=float)
        return 0.5 * self.v_max * (np.tanh((h - self.h_c) / self.width) + np.tanh(self.h_c / self.width))

    @cached_property
    def _tanh_offset(self) -> float:
        return float(np.tanh(self.h_c / self.width))

    def scalar(self, h: float) -> float:
        """``__call__`` on one float; tanh itself stays numpy's (see the module docstring)."""
        return 0.5 * self.v_max * (float(np.tanh((h - self.h_c) / self.width)) + self._tanh_offset)

    def derivative(self, headway: ArrayLike) -> Any:
        h = np.asarray(headway, dtype=float)
        return 0.5 * self.v_max / self.width / np.cosh((h - self.h_c) / self.width) ** 2


OptimalVelocity = CosineOV | TriangularOV | TanhOV


def make_optimal_velocity(spec: spec_.OptimalVelocity, vehicle_length: float) -> OptimalVelocity:
    """Build V from a validated scenario's ``optimal_velocity``."""
    kind, k = spec.type, spec.params
    if kind == "cosine":
        return CosineOV(k["h_min"], k["h_max"], k["v_max"])
    if kind == "triangular":
        return TriangularOV(k["v_max"], k["rho_c"], k["rho_max"], vehicle_length)
    if kind == "tanh":
        return TanhOV(k["v_max"], k["h_c"], k.get("width", 1.0))
    raise InputError(f"unknown optimal velocity type {kind!r}")
