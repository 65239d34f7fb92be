"""Strict JSON output: every JSON the tools print or write parses with any standard parser.

``json.dumps`` writes ``NaN``, ``Infinity`` and ``-Infinity`` for non-finite floats, which
are not JSON (RFC 8259). :func:`dumps` maps every non-finite float (numpy ones too) to
``null`` first, then dumps with ``allow_nan=False``.
"""

from __future__ import annotations

import json
import math
from typing import Any


def finite(value: Any) -> Any:
    """``value`` with every non-finite float (in dicts, lists, tuples) replaced by None."""
    if isinstance(value, float):  # numpy.float64 is a float subclass
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite(v) for v in value]
    if hasattr(value, "dtype") and hasattr(value, "tolist"):  # numpy scalars and arrays
        return finite(value.tolist())
    return value


def dumps(value: Any, **kwargs) -> str:
    return json.dumps(finite(value), allow_nan=False, **kwargs)
