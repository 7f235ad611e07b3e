"""Writing results as JSON: one place for the folder creation and the NumPy values."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["to_jsonable", "write_json"]


def to_jsonable(obj: Any) -> Any:
    """``json.dumps`` default: NumPy scalars and arrays as Python values, others as repr."""
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    return repr(obj)


def write_json(path: str | Path, data: Any) -> Path:
    """Write ``data`` to ``path`` (parent folders created), indented; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=2, default=to_jsonable))
    return path
