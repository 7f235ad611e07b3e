"""Shared test setup: one thread for torch, offscreen MuJoCo, and the hardware gate.

Tests marked ``hardware`` talk to a real Crazyradio / Crazyflie. They are skipped unless
``CF_OVERTAKE_HARDWARE=1`` is set, so a radio on a developer's desk never arms a drone
during ``make test``.
"""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")  # before anything imports mujoco

HARDWARE_ENV = "CF_OVERTAKE_HARDWARE"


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
