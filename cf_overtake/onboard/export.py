"""The export as one call: C sources, and on request the host check and the ARM figures.

:class:`ExportConfig` is the command line of ``scripts/export_onboard.py`` (its parser
is derived from the fields, :func:`build_parser`); :func:`run_export` does the work and
returns the figures it measured (also written as JSON when any were measured).
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from cf_overtake.onboard.codegen import export_c
from cf_overtake.onboard.model import load_onboard_model

__all__ = ["ExportConfig", "build_parser", "run_export", "FIGURES_FILE"]

FIGURES_FILE = "onboard_figures.json"
"""Default name of the figures' JSON, in the output folder."""


@dataclass
class ExportConfig:
    """One export (every field is a flag of ``scripts/export_onboard.py``)."""

    student: str = field(
        default="agents/student_attitude.zip",
        metadata={"help": "the student zip (attitude mode)"},
    )
    out: str = field(
        default="outputs/onboard/student_attitude",
        metadata={"help": "folder of the C sources (created); builds go below it"},
    )
    check_observations: int = field(
        default=0,
        metadata={"help": "> 0: build for the host with gcc and compare the C with the torch "
                  "and NumPy students on this many observations of held-out mixed episodes"},
    )  # fmt: skip
    arm: bool = field(
        default=False,
        metadata={"help": "build for the Cortex-M4F (arm-none-eabi-gcc): flash, RAM, cycles"},
    )
    app: bool = field(
        default=False,
        metadata={"help": "also write the Crazyflie firmware app (OUT/app: an out-of-tree app "
                  "with the policy; build it in a firmware checkout, docs/onboard.md)"},
    )  # fmt: skip
    firmware_build: str | None = field(
        default=None,
        metadata={"help": "with --app: a configured firmware build folder (OUT/app/build "
                  "after `make -C OUT/app CRAZYFLIE_BASE=...` has compiled its drivers): "
                  "compile the app with the firmware's flags and headers, report its size"},
    )  # fmt: skip
    json: str | None = field(
        default=None,
        metadata={"help": f"the figures' JSON (default: OUT/{FIGURES_FILE} when measured)"},
    )

    def check(self) -> None:
        """Raise ``ValueError`` naming a bad field."""
        n = self.check_observations
        if isinstance(n, bool) or not isinstance(n, int) or n < 0:
            raise ValueError(f"check_observations must be an integer >= 0, got {n!r}")
        if self.firmware_build and not self.app:
            raise ValueError("--firmware-build compiles the app: give --app too")


def build_parser(description: str | None = None) -> argparse.ArgumentParser:
    """The parser of :class:`ExportConfig`'s fields (defaults and help from them)."""
    from cf_overtake.cli import OneLineParser

    parser = OneLineParser(description=description,
                           formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    for f in fields(ExportConfig):
        flag = "--" + f.name.replace("_", "-")
        if f.type in (bool, "bool"):
            parser.add_argument(flag, action="store_true", help=f.metadata["help"])
        elif f.name == "check_observations":
            parser.add_argument(flag, type=int, default=f.default,
                                help=f"{f.metadata['help']} (default: {f.default})")  # fmt: skip
        else:
            shown = "" if f.default is None else f" (default: {f.default})"
            parser.add_argument(flag, default=f.default, help=f.metadata["help"] + shown)
    return parser


def _env_control_dt_s() -> float:
    """The env's default control period (s): what a student without one was trained at."""
    import inspect

    from cf_overtake.envs.cf_overtake_env import CfOvertakeEnv

    return float(inspect.signature(CfOvertakeEnv.__init__).parameters["control_dt_s"].default)


def run_export(config: ExportConfig) -> dict[str, Any]:
    """Write the C sources; with ``check_observations`` the host comparison, with
    ``arm`` the Cortex-M4F build; returns the figures (and writes them as JSON if any
    were measured).

    :raises OnboardExportError: a student the export refuses.
    :raises OnboardBuildError: a compiler missing or failing.
    """
    from cf_overtake import jsonio

    config.check()
    out = Path(config.out)
    model = load_onboard_model(config.student)
    files = export_c(model, out)
    figures: dict[str, Any] = {
        "student": str(config.student),
        "features": model.features,
        "history_steps": model.history_steps,
        "hidden_sizes": list(model.hidden_sizes),
        "parameters": model.n_parameters,
        "multiply_adds": model.multiply_adds,
        "sources": [str(f) for f in files],
    }
    if config.app:
        from cf_overtake.onboard.app import export_app
        from cf_overtake.policies.student_file import read_description

        env = read_description(config.student).env_options
        control_dt_s = float(env.get("control_dt_s", _env_control_dt_s()))
        figures["app"] = [str(f) for f in export_app(model, out / "app", control_dt_s)]
    if config.firmware_build:
        from cf_overtake.onboard.arm import app_object_sizes

        figures["app_firmware_objects"] = app_object_sizes(
            out / "app", config.firmware_build, out / "app_objects"
        )
    measured = False
    if config.check_observations:
        from cf_overtake.onboard.compare import compare_host
        from cf_overtake.onboard.host import HostPolicy, build_host_library
        from cf_overtake.onboard.reference import (
            HELD_OUT_SCENARIO,
            held_out_episodes,
            held_out_seed,
        )

        library = build_host_library(out, out / "host" / "libcfo_policy.so")
        t0 = time.perf_counter()
        episodes = held_out_episodes(config.student, config.check_observations)
        result = compare_host(model, HostPolicy(library, model.input_size), episodes)
        result.update(scenario=HELD_OUT_SCENARIO, first_seed=held_out_seed(),
                      seconds=time.perf_counter() - t0)  # fmt: skip
        figures["host_check"] = result
        measured = True
    measured = measured or bool(config.firmware_build)
    if config.arm:
        from cf_overtake.onboard.arm import arm_report

        figures["arm"] = arm_report(model, out, out / "arm")
        measured = True
    if measured:
        path = Path(config.json) if config.json else out / FIGURES_FILE
        jsonio.write_json(path, figures)
        figures["json"] = str(path)
    return figures
