"""The numpy side of ``obs.ops`` and V for the Fleet's (runs, vehicles) arrays."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np


def _power(base: Any, exponent: Any) -> Any:
    """``np.power``, with a per-run exponent giving each run the bits of its exponent as a scalar:
    numpy computes a scalar exponent of 2, 0.5 or -1 as square, sqrt or reciprocal."""
    out = np.power(base, exponent)
    if np.size(exponent) <= 1:
        return out
    for special, same in ((2.0, np.square), (0.5, np.sqrt), (-1.0, np.reciprocal)):
        at = np.broadcast_to(np.asarray(exponent) == special, np.shape(out))
        if at.any():
            out[at] = same(np.broadcast_to(base, np.shape(out))[at])
    return out


class _NumpyOps:
    maximum = staticmethod(np.maximum)
    minimum = staticmethod(np.minimum)
    sqrt = staticmethod(np.sqrt)
    exp = staticmethod(np.exp)
    where = staticmethod(np.where)
    power = staticmethod(_power)


NUMPY_OPS = _NumpyOps()


def array_V(V: Any) -> Callable[[np.ndarray], Any]:
    """V for the kernel's arrays: in place on its (fresh) argument where V offers it."""
    inplace: Callable[[np.ndarray], Any] | None = getattr(V, "inplace", None)
    return inplace if inplace is not None else V
