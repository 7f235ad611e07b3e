"""The exported C builds for the Crazyflie's Cortex-M4F and its figures are read from
that build (flash and RAM from arm-none-eabi-size, cycles estimated from the compiled
loops). Skipped, with the install line, when the cross toolchain is absent."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import REPO

from cf_overtake.onboard import OnboardModel, export_c, load_onboard_model
from cf_overtake.onboard.arm import ARM_GCC, TARGETS, arm_report
from cf_overtake.onboard.host import find_compiler

pytestmark = pytest.mark.skipif(
    find_compiler(ARM_GCC) is None,
    reason=f"{ARM_GCC} is not installed (apt-get install gcc-arm-none-eabi): the Cortex-M4F "
    "build of the exported policy is not checked",
)


def _model(width: int) -> OnboardModel:
    rng = np.random.default_rng(width)
    sizes = [30, width, width, 4]
    pairs = zip(sizes[:-1], sizes[1:], strict=True)
    weights = tuple(rng.normal(0, 0.1, (b, a)) for a, b in pairs)
    biases = tuple(np.zeros(b) for b in sizes[1:])
    return OnboardModel(weights, biases, np.zeros(30), np.ones(30), "canonical", 0)


def _report(model: OnboardModel, folder: Path) -> dict:
    export_c(model, folder)
    return arm_report(model, folder, folder / "arm")


def test_arm_build_links_without_libc_or_libm_and_scales_with_the_network(tmp_path: Path) -> None:
    small = _report(_model(32), tmp_path / "small")
    large = _report(_model(64), tmp_path / "large")
    for report in (small, large):
        assert report["flash_bytes"] >= report["weights_bytes"]
        assert report["ram_bytes"] >= report["size"]["bss"] + report["stack_bytes_bound"]
        assert report["libraries"].startswith("none but libgcc")
        assert report["cycles_estimate"]["loops"]["multiply_accumulate"]["macs_per_iteration"] >= 2
    extra_macs = (30 * 64 + 64 * 64 + 64 * 4) - (30 * 32 + 32 * 32 + 32 * 4)
    extra_cycles = large["cycles_estimate"]["cycles"] - small["cycles_estimate"]["cycles"]
    assert extra_macs < extra_cycles < 20 * extra_macs  # a few cycles per multiply-add


@pytest.mark.slow  # compiling 299 kB of weights: seconds
def test_shipped_student_fits_ram_but_not_flash(tmp_path: Path) -> None:
    """The 256 x 256 student's weights alone (299 kB) exceed the 256 kB budget."""
    report = _report(load_onboard_model(REPO / "agents" / "student_attitude.zip"), tmp_path)
    assert report["weights_bytes"] > TARGETS["flash_bytes"]
    assert not report["fits"]["flash"] and report["fits"]["ram"]


def test_onboard_student_fits_flash_ram_and_time(tmp_path: Path) -> None:
    """agents/onboard/student_attitude.zip (128 x 128) is the one sized for the budget."""
    report = _report(load_onboard_model(REPO / "agents" / "onboard" / "student_attitude.zip"),
                     tmp_path)  # fmt: skip
    assert report["fits"] == {"flash": True, "ram": True, "time": True}
