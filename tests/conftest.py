"""Shared test setup: one thread for torch, offscreen MuJoCo, and the hardware gate.

Tests marked ``hardware`` talk to a real Crazyradio / Crazyflie. They are skipped unless
``CF_OVERTAKE_HARDWARE=1`` is set, so a radio on a developer's desk never arms a drone
during ``make test``. Tests marked ``slow`` (a few seconds or more each) are skipped by
``make test-fast``.

Shared helpers: :data:`REPO`, the ``load_script`` fixture (a ``scripts/*.py`` CLI as a
module, so tests call its ``main(argv)`` without a subprocess); the policy test doubles
live in ``tests/doubles.py``.
"""

from __future__ import annotations

import importlib.util
import os
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")  # before anything imports mujoco

HARDWARE_ENV = "CF_OVERTAKE_HARDWARE"
REPO = Path(__file__).resolve().parents[1]
"""The repository root."""


def load_script(name: str) -> ModuleType:
    """``scripts/<name>.py`` imported as a module (it is not part of the package)."""
    path = REPO / "scripts" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"scripts_{name}", path)
    if spec is None or spec.loader is None:
        raise FileNotFoundError(f"no script {path}")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(name="load_script")
def load_script_fixture() -> Callable[[str], ModuleType]:
    """:func:`load_script`, for tests that run a CLI's ``main``."""
    return load_script


def pytest_configure(config: pytest.Config) -> None:
    try:
        import torch
    except ImportError:  # pragma: no cover - torch is a dependency
        return
    torch.set_num_threads(1)  # 2 threads spin-wait on 2-core machines (~20x slower)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if os.environ.get(HARDWARE_ENV) == "1":
        return
    skip = pytest.mark.skip(reason=f"talks to real hardware: set {HARDWARE_ENV}=1 to run")
    for item in items:
        if "hardware" in item.keywords:
            item.add_marker(skip)
