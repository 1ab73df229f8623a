"""Plain-JSON conversion of experiment results (NumPy/JAX scalars and arrays)."""

from __future__ import annotations

import numpy as np

__all__ = ["jsonable"]


def jsonable(obj):
    """``obj`` with dicts/lists/tuples walked and NumPy/JAX numbers turned into Python ones
    (arrays into nested lists), so ``json.dumps`` accepts it."""
    if isinstance(obj, dict):
        return {k: jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, (np.floating, np.integer, np.bool_)):
        return obj.item()
    if hasattr(obj, "__array__") and not isinstance(obj, (str, bytes)):
        return np.asarray(obj).tolist()
    return obj
