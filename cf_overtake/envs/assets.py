"""Locate the MJCF scene shipped with the package.

In an installed wheel the top-level ``assets/`` folder is the package data
``cf_overtake/assets`` (pyproject ``package-dir``); in a source checkout it sits at
``<repo>/assets``. Both places are tried, in that order.
"""

from __future__ import annotations

from pathlib import Path

import cf_overtake

__all__ = ["SCENE_FILE", "asset_path"]

SCENE_FILE = "cf_overtake.xml"
"""File name of the CfOvertake-v0 scene."""


def asset_path(name: str = SCENE_FILE) -> Path:
    """Absolute path of the asset ``name``.

    :raises FileNotFoundError: if neither the installed nor the source-checkout
        location holds it.
    """
    package_dir = Path(cf_overtake.__file__).resolve().parent
    candidates = (package_dir / "assets" / name, package_dir.parent / "assets" / name)
    for path in candidates:
        if path.is_file():
            return path
    tried = ", ".join(str(p) for p in candidates)
    raise FileNotFoundError(
        f"asset {name!r} not found (tried {tried}). In a source checkout it lives in the "
        "top-level assets/ folder; in an installed package it must be shipped as package data "
        "cf_overtake/assets (reinstall with `pip install .` from the repository root)."
    )
