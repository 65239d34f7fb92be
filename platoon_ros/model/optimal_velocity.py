"""Optimal velocity functions V(h): the target speed for a headway h (head to head, metres).

Every function works elementwise on numpy arrays and on plain floats, and has a
``derivative`` used by the stability analysis. They are used exactly as defined:
no clamping of headways, so a negative headway gives V = 0 as the formulas say.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CosineOV:
    """The paper's eq. (ovf1): 0 below h_min, v_max above h_max, a half cosine between."""

    h_min: float
    h_max: float
    v_max: float

    def __call__(self, headway):
        h = np.asarray(headway, dtype=float)
        s = np.clip((h - self.h_min) / (self.h_max - self.h_min), 0.0, 1.0)
        return 0.5 * self.v_max * (1.0 - np.cos(np.pi * s))

    def derivative(self, headway):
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

    def __call__(self, headway):
        h = np.asarray(headway, dtype=float)
        with np.errstate(divide="ignore", invalid="ignore"):
            rho = np.where(h > 0, self.length / np.where(h > 0, h, 1.0), np.inf)
            congested = self.v_max * self.rho_c * (rho - self.rho_max) / (rho * (self.rho_c - self.rho_max))
        return np.where(rho <= self.rho_c, self.v_max, np.where(rho >= self.rho_max, 0.0, congested))

    def derivative(self, headway):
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

    def __call__(self, headway):
        h = np.asarray(headway, dtype=float)
        return 0.5 * self.v_max * (np.tanh((h - self.h_c) / self.width) + np.tanh(self.h_c / self.width))

    def derivative(self, headway):
        h = np.asarray(headway, dtype=float)
        return 0.5 * self.v_max / self.width / np.cosh((h - self.h_c) / self.width) ** 2


OptimalVelocity = CosineOV | TriangularOV | TanhOV


def make_optimal_velocity(spec: dict, vehicle_length: float) -> OptimalVelocity:
    """Build V from a validated scenario's ``optimal_velocity`` mapping."""
    kind = spec["type"]
    if kind == "cosine":
        return CosineOV(spec["h_min"], spec["h_max"], spec["v_max"])
    if kind == "triangular":
        return TriangularOV(spec["v_max"], spec["rho_c"], spec["rho_max"], vehicle_length)
    if kind == "tanh":
        return TanhOV(spec["v_max"], spec["h_c"], spec.get("width", 1.0))
    raise ValueError(f"unknown optimal velocity type {kind!r}")
