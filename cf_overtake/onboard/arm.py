"""The policy built for the Crazyflie's STM32F405 (Cortex-M4F): flash, RAM, cycles.

:func:`arm_report` compiles the exported C with ``arm-none-eabi-gcc`` (:data:`ARM_CFLAGS`
and the host build's :data:`~cf_overtake.onboard.host.COMMON_CFLAGS`) and links it
alone with ``-nostdlib`` plus libgcc, keeping the entry points the app calls: the link
succeeding is the proof that nothing of libc or libm is needed (libgcc gives the
soft-float double routines of the setpoint map). From the image:

- **flash** = ``text + data`` of ``arm-none-eabi-size`` (code, the const weights, the
  initialised data's copy);
- **RAM** = ``data + bss`` (the static buffers) plus the stack: every function's frame
  summed (its ``push`` / ``vpush`` / ``sub sp``), a bound on any call chain since
  nothing recurses;
- **cycles**: :func:`cf_overtake.onboard.cycles.estimate_cycles` (an estimate from the
  instruction count of the compiled loops, not a measurement).

They are compared with :data:`TARGETS` (issue 23: 256 kB flash, 16 kB RAM, 2 ms at
168 MHz).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from cf_overtake.onboard.codegen import C_SOURCES
from cf_overtake.onboard.cycles import estimate_cycles, parse_objdump
from cf_overtake.onboard.host import COMMON_CFLAGS, OnboardBuildError, _run, find_compiler
from cf_overtake.onboard.model import OnboardModel

__all__ = ["ARM_CFLAGS", "ENTRY_POINTS", "TARGETS", "CPU_HZ", "arm_report", "ARM_GCC"]

ARM_GCC = "arm-none-eabi-gcc"
"""The cross compiler (Debian: ``apt-get install gcc-arm-none-eabi``)."""

ARM_CFLAGS = (
    "-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16",
    "-ffunction-sections", "-fdata-sections",
)  # fmt: skip
"""The Crazyflie 2.x's core: Cortex-M4 with the single-precision FPU, hard-float ABI."""

ENTRY_POINTS = ("cfo_policy_act", "cfo_policy_reset", "cfo_build_observation",
                "cfo_action_to_setpoint")  # fmt: skip
"""What the on-board app calls; the link keeps these and what they reach."""

CPU_HZ = 168_000_000
"""The STM32F405's clock on a Crazyflie 2.x (Hz)."""

TARGETS = {"flash_bytes": 256 * 1024, "ram_bytes": 16 * 1024, "inference_ms": 2.0}
"""Issue 23's budget for the policy: flash, RAM, time per inference at :data:`CPU_HZ`."""


def _tool(name: str) -> str:
    path = find_compiler(name)
    if path is None:
        raise OnboardBuildError(
            f"{name} is not installed: apt-get install gcc-arm-none-eabi (Debian / Ubuntu)"
        )
    return path


def _stack_bytes(functions: dict[str, Any]) -> dict[str, int]:
    """Each function's frame (bytes) from its prologue: push, vpush, sub sp."""
    frames = {}
    for name, code in functions.items():
        total = 0
        for ins in code[:12]:  # prologues are the first few instructions
            base = ins.mnemonic.split(".")[0]
            if base in ("push", "vpush") or (base == "stmdb" and ins.operands.startswith("sp!")):
                total += 4 * (ins.cycles() - 1)
            elif base in ("sub", "subw") and ins.operands.startswith("sp, "):
                match = re.search(r"#(\d+)", ins.operands)
                total += int(match.group(1)) if match else 0
        frames[name] = total
    return frames


def arm_report(model: OnboardModel, src_dir: str | Path, build_dir: str | Path) -> dict[str, Any]:
    """Build the exported C in ``src_dir`` for the Cortex-M4F into ``build_dir`` and
    return its flash, RAM and cycle figures against :data:`TARGETS`.

    :raises OnboardBuildError: the toolchain is missing or the build fails.
    """
    gcc, size, objdump = _tool(ARM_GCC), _tool("arm-none-eabi-size"), _tool("arm-none-eabi-objdump")
    src, build = Path(src_dir), Path(build_dir)
    build.mkdir(parents=True, exist_ok=True)
    image = build / "cfo_policy.elf"
    keep = [f"-Wl,-u,{name}" for name in ENTRY_POINTS]
    _run([gcc, *COMMON_CFLAGS, *ARM_CFLAGS, f"-I{src}", *(str(src / s) for s in C_SOURCES),
          "-nostdlib", "-nostartfiles", "-Wl,--gc-sections", f"-Wl,-e,{ENTRY_POINTS[0]}",
          *keep, "-lgcc", "-o", str(image)])  # fmt: skip
    berkeley = _run([size, "-B", "-d", str(image)]).splitlines()[1].split()
    text, data, bss = (int(v) for v in berkeley[:3])
    disassembly = _run([objdump, "-d", "--no-show-raw-insn", str(image)])
    (build / "cfo_policy.dis").write_text(disassembly)
    functions = parse_objdump(disassembly)
    frames = _stack_bytes(functions)
    stack = sum(frames.values())
    layers = [(int(w.shape[1]), int(w.shape[0])) for w in model.weights]
    weight_bytes = 4 * sum(w.size + b.size for w, b in zip(model.weights, model.biases,
                                                            strict=True))  # fmt: skip
    estimate = estimate_cycles(functions, layers, model.input_size, weight_bytes,
                               max_trip=max(model.input_size, 26))  # fmt: skip
    cycles = int(estimate["cycles"])  # type: ignore[call-overload]
    flash, ram = text + data, data + bss + stack
    inference_ms = 1e3 * cycles / CPU_HZ
    return {
        "compiler": _run([gcc, "--version"]).splitlines()[0],
        "flags": [*COMMON_CFLAGS, *ARM_CFLAGS],
        "image": str(image),
        "size": {"text": text, "data": data, "bss": bss},
        "weights_bytes": weight_bytes,
        "flash_bytes": flash,
        "stack_bytes_bound": stack,
        "ram_bytes": ram,
        "libraries": "none but libgcc (soft-float double helpers: "
        + ", ".join(sorted(f for f in functions if f.startswith("__aeabi")))
        + ")",
        "cycles_estimate": estimate,
        "cpu_hz": CPU_HZ,
        "inference_ms_estimate": inference_ms,
        "targets": TARGETS,
        "fits": {
            "flash": flash <= TARGETS["flash_bytes"],
            "ram": ram <= TARGETS["ram_bytes"],
            "time": inference_ms <= TARGETS["inference_ms"],
        },
    }


APP_UNITS = ("cfo_app", "cfo_policy", "cfo_model")
"""The app's translation units (``OUT/app/src``)."""


def firmware_cflags(firmware_build: str | Path) -> list[str]:
    """The compiler command of a firmware object in a configured firmware build folder
    (``KBUILD_OUTPUT`` of ``make -C OUT/app``), without its source, output and
    dependency-file arguments: the firmware's own flags, include paths and defines.

    :raises OnboardBuildError: no compiled firmware object there yet.
    """
    build = Path(firmware_build)
    commands = sorted((build / "src" / "drivers" / "src").glob(".*.o.cmd"))
    if not commands:
        raise OnboardBuildError(
            f"no compiled firmware object under {build}/src/drivers/src: run "
            "`make -C OUT/app CRAZYFLIE_BASE=...` until the drivers are built"
        )
    line = commands[0].read_text().splitlines()[0].split(":=", 1)[1].split()
    source_dir = next(a[2:] for a in line if a.startswith("-I") and a.endswith("drivers/src"))
    drop = {f"-I{source_dir}", "-Isrc/drivers/src"}
    flags, skip = [], False
    for arg in line:
        if skip:
            skip = False
        elif arg == "-o":
            skip = True
        elif not (arg in drop or arg.startswith("-Wp,-MD") or arg.endswith(".c")):
            flags.append(arg)
    return flags


def app_object_sizes(
    app_dir: str | Path, firmware_build: str | Path, out_dir: str | Path
) -> dict[str, Any]:
    """Compile the app's units with the firmware's own flags and headers (and
    ``-Werror -Wextra``) and return their ``arm-none-eabi-size`` (bytes).

    :raises OnboardBuildError: the toolchain is missing, or a unit does not compile.
    """
    size = _tool("arm-none-eabi-size")
    src, out = Path(app_dir) / "src", Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    flags = firmware_cflags(firmware_build)
    objects = {}
    from cf_overtake.onboard.app import POLICY_FIRMWARE_CFLAGS

    for unit in APP_UNITS:
        obj = out / f"{unit}.o"
        own = (
            [f for f in flags if f != "-Os"] + list(POLICY_FIRMWARE_CFLAGS)
            if unit == "cfo_policy"
            else flags
        )
        _run([*own, "-Werror", "-Wextra", "-Wno-unused-parameter", f"-I{src}",
              "-c", str(src / f"{unit}.c"), "-o", str(obj)])  # fmt: skip
        text, data, bss = (
            int(v) for v in _run([size, "-B", "-d", str(obj)]).splitlines()[1].split()[:3]
        )
        objects[unit] = {"text": text, "data": data, "bss": bss}
    flash = sum(o["text"] + o["data"] for o in objects.values())
    ram = sum(o["data"] + o["bss"] for o in objects.values())
    flags_note = "the firmware's (from its build folder's .o.cmd) + -Werror -Wextra"
    return {"objects": objects, "flash_bytes": flash, "static_ram_bytes": ram, "flags": flags_note}
