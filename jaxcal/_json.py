"""The one JSON sanitiser: numpy and JAX values -> plain Python, strict JSON (no NaN)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np


def to_json(obj):
    """`obj` as plain JSON data: numpy/JAX arrays -> (nested) lists, numpy scalars -> float /
    int / bool, tuples -> lists, dict keys -> str, dataclasses -> dicts of their fields, NaN
    and inf -> None (strict JSON, so ``json.dumps(to_json(obj), allow_nan=False)`` works).
    Other values pass unchanged."""
    if isinstance(obj, dict):
        return {str(k): to_json(v) for k, v in obj.items()}
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):  # e.g. jaxcal.ba.records
        return {f.name: to_json(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [to_json(v) for v in obj]
    if isinstance(obj, np.generic):  # before float: np.float64 is a float subclass
        return to_json(obj.item())
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if hasattr(obj, "tolist"):  # numpy and JAX arrays
        return to_json(np.asarray(obj).tolist())
    return obj
