"""Writing results as JSON: one place for the folder creation and the NumPy values.

The files are standard JSON (RFC 8259): a value that is not finite (NaN, +-inf, e.g. the
separation in a scene without another drone) is written as ``null``, which every
strict parser (JavaScript's ``JSON.parse``, ``jq``) reads.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["to_jsonable", "finite_or_null", "dumps", "write_json"]


def to_jsonable(obj: Any) -> Any:
    """``json.dumps`` default: NumPy scalars and arrays as Python values, others as repr."""
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    return repr(obj)


def finite_or_null(data: Any) -> Any:
    """``data`` with NumPy values made Python ones and non-finite floats made None."""
    if isinstance(data, np.ndarray | np.generic):
        data = data.tolist() if isinstance(data, np.ndarray) else data.item()
    if isinstance(data, float):
        return data if math.isfinite(data) else None
    if isinstance(data, dict):
        return {k: finite_or_null(v) for k, v in data.items()}
    if isinstance(data, list | tuple):
        return [finite_or_null(v) for v in data]
    return data


def dumps(data: Any) -> str:
    """Standard JSON text of ``data``, indented (non-finite numbers as null)."""
    return json.dumps(finite_or_null(data), indent=2, default=to_jsonable, allow_nan=False)


def write_json(path: str | Path, data: Any) -> Path:
    """Write ``data`` to ``path`` as standard JSON (parent folders created), atomically:
    written next to it, then renamed, so a reader never sees half a file; returns it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = dumps(data)
    partial = path.with_name(f".{path.name}.partial")
    partial.write_text(text)
    os.replace(partial, path)
    return path
