"""Results files are standard JSON: non-finite numbers become null, writes are atomic."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from cf_overtake.jsonio import write_json


def _refuse(constant: str) -> None:
    raise ValueError(f"non-standard JSON constant {constant}")


def test_non_finite_values_are_written_as_null(tmp_path: Path) -> None:
    data = {
        "separation_m": math.inf,
        "nan": float("nan"),
        "numpy": np.float64(-np.inf),
        "array": np.array([1.0, np.nan]),
        "nested": [{"x": (math.inf, 2)}],
        "fine": 1.5,
    }
    path = write_json(tmp_path / "sub" / "m.json", data)
    parsed = json.loads(path.read_text(), parse_constant=_refuse)
    assert parsed == {
        "separation_m": None,
        "nan": None,
        "numpy": None,
        "array": [1.0, None],
        "nested": [{"x": [None, 2]}],
        "fine": 1.5,
    }
    assert list(path.parent.iterdir()) == [path]  # no partial file left behind
