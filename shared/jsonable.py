"""Plain Python values (floats, lists, dicts with string keys) from numpy-laden results, ready for JSON."""

from __future__ import annotations

from typing import Any

import numpy as np


def jsonable_dict(d: dict) -> dict[str, Any]:
    return {str(k): jsonable(v) for k, v in d.items()}


def jsonable(x: object) -> object:
    """Plain python floats/lists/dicts so the result goes straight into JSON."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        return float(x)
    if isinstance(x, (np.bool_, bool)):
        return bool(x)
    if isinstance(x, (np.integer, int)):
        return int(x)
    return x
