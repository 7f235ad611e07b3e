"""Cycles per inference on a Cortex-M4F, **estimated** from the compiled code (no
hardware, no cycle-accurate simulator here).

How: the linked image is disassembled (``arm-none-eabi-objdump -d``). Every
instruction gets its cost from the Cortex-M4 and FPv4-SP timing tables
(:data:`CYCLES`; ARM DDI 0439B §3.3 and §7.2: ALU 1, LDR 2, taken branch 1 + P with
P = 2, VLDR 2, VLDM 1 + N, VADD / VMUL 1, VMLA / VFMA 3, VDIV / VSQRT 14, ...). The
loops of ``cfo_policy_forward`` are found from its backward branches and identified by
what they hold, and their iteration cycles multiplied by the trip counts the network's
shape gives:

- the multiply-accumulate loop (the most FP multiplies: the four-way unrolled row),
  ``n_out * (n_in // 4)`` iterations per layer, and its remainder loop (one multiply),
  ``n_out * (n_in % 4)``; the per-row code around them (its enclosing loop's other
  instructions) ``n_out`` times;
- the activation loop (the one with a call: ``cfo_tanhf``, counted with every
  instruction of ``cfo_tanhf`` once, i.e. both of its branches: an upper bound) once
  per hidden unit; the normalisation loop once per input;
- everything else (the observation, the features, the finite checks, the clip, the
  setpoint map with libgcc's soft-float double routines) is bounded: every instruction
  once, plus each loop body ``max_trip`` more times (:data:`HELPER_TRIP` in libgcc).

Flash wait states: at 168 MHz the STM32F405 reads flash with 5 wait states; the ART
accelerator hides them for the loops' instructions (its 1 kB instruction cache), not
for the weights, which stream through its 8-line data cache: one miss per 16-byte line
(:data:`FLASH_WAIT_STATES` cycles per 16 bytes of weights). Pipelining of neighbouring
loads (which the table does not credit) and bus contention (which it ignores) pull the
real figure in opposite directions; a DWT cycle count on a Crazyflie is the measurement
that would settle it.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

__all__ = ["CYCLES", "FLASH_WAIT_STATES", "Instruction", "parse_objdump", "estimate_cycles"]

FLASH_WAIT_STATES = 5
"""STM32F405 flash wait states at 168 MHz and 3.3 V (RM0090 Table 10)."""

BRANCH_REFILL = 2
"""Pipeline refill of a taken branch, P in 1 + P (1 to 3 on the Cortex-M4)."""

HELPER_TRIP = 16
"""Passes bounding a loop of libgcc's soft-float helpers: the quotient loop of
``__aeabi_ddiv`` retires 4 bits a pass (53-bit mantissa: 14 passes); the others normalise
subnormal numbers (which the setpoint map never makes), counted as often."""

CYCLES: dict[str, int] = {
    # FPv4-SP (ARM DDI 0439B Table 7-1); VLDM / VSTM / VPUSH / VPOP: 1 + N, below
    "vldr": 2, "vstr": 2, "vmov": 1, "vadd": 1, "vsub": 1, "vmul": 1, "vnmul": 1,
    "vmla": 3, "vmls": 3, "vnmla": 3, "vnmls": 3, "vfma": 3, "vfms": 3, "vfnma": 3,
    "vfnms": 3, "vdiv": 14, "vsqrt": 14, "vcmp": 1, "vcmpe": 1, "vmrs": 1, "vmsr": 1,
    "vcvt": 1, "vneg": 1, "vabs": 1,
    # Cortex-M4 integer (ARM DDI 0439B Table 3-1); LDM / STM / PUSH / POP: 1 + N, below
    "ldr": 2, "ldrb": 2, "ldrh": 2, "ldrsb": 2, "ldrsh": 2, "ldrd": 3, "str": 1,
    "strb": 1, "strh": 1, "strd": 2, "mul": 1, "mla": 2, "mls": 2, "umull": 1,
    "smull": 1, "umlal": 1, "smlal": 1, "udiv": 12, "sdiv": 12, "it": 1,
}  # fmt: skip
"""Cycles of an instruction by mnemonic (condition and width suffixes stripped); any
other data-processing instruction costs 1, a taken branch 1 + :data:`BRANCH_REFILL`."""

_MULTIPLIES = ("vmul", "vmla", "vfma", "vnmla", "vnmul")
_LINE = re.compile(r"^\s*([0-9a-f]+):\s+(\S+)\s*(.*)$")
_FUNC = re.compile(r"^([0-9a-f]+) <([^>]+)>:$")
_BRANCH = re.compile(
    r"^(b|bl|blx|bx|cbz|cbnz)(eq|ne|cs|hs|cc|lo|mi|pl|vs|vc|hi|ls|ge|lt|gt|le|al)?(\.n|\.w)?$"
)  # noqa: E501
_CONDITIONS = ("eq", "ne", "cs", "hs", "cc", "lo", "mi", "pl", "vs", "vc", "hi", "ls", "ge", "lt", "gt", "le")  # fmt: skip  # noqa: E501


@dataclass(frozen=True)
class Instruction:
    """One disassembled instruction: its address, mnemonic and operands."""

    address: int
    mnemonic: str
    operands: str

    @property
    def base(self) -> str:
        """The mnemonic without width (``.w``/``.n``), type (``.f32``) or condition."""
        name = self.mnemonic.split(".")[0]
        if name in CYCLES or name.startswith(("vldm", "vstm", "ldm", "stm", "push", "pop")):
            return name
        for cond in _CONDITIONS:
            if name.endswith(cond) and name[: -len(cond)] in CYCLES:
                return name[: -len(cond)]
        return name

    def branch_target(self) -> int | None:
        """The target address of a direct branch (None for anything else)."""
        if not _BRANCH.match(self.mnemonic) or self.mnemonic.startswith(("bl", "bx")):
            return None
        match = re.search(r"\b([0-9a-f]+) <", self.operands)
        return int(match.group(1), 16) if match else None

    def calls(self) -> str | None:
        """The function a ``bl`` calls (None for anything else)."""
        if self.mnemonic.split(".")[0] != "bl":
            return None
        match = re.search(r"<([^>+]+)>", self.operands)
        return match.group(1) if match else None

    def cycles(self) -> int:
        """Its cost from the timing tables (taken branches: see :meth:`branch_cycles`)."""
        base = self.base
        if base.startswith(("vldm", "vstm", "vpush", "vpop", "ldm", "stm", "push", "pop")):
            registers = self.operands.split("{")[-1].split("}")[0]
            return 1 + _register_count(registers)
        if _BRANCH.match(self.mnemonic) or base in ("b", "bl", "bx", "cbz", "cbnz"):
            return 1 + BRANCH_REFILL
        return CYCLES.get(base, 1)


def _register_count(registers: str) -> int:
    count = 0
    for part in registers.split(","):
        part = part.strip()
        if "-" in part:
            lo, hi = (int(re.sub(r"\D", "", r)) for r in part.split("-"))
            count += hi - lo + 1
        elif part:
            count += 1
    return count


def parse_objdump(text: str) -> dict[str, list[Instruction]]:
    """Functions -> their instructions, from ``objdump -d --no-show-raw-insn``."""
    functions: dict[str, list[Instruction]] = {}
    current: list[Instruction] | None = None
    for line in text.splitlines():
        func = _FUNC.match(line.strip())
        if func:
            current = functions.setdefault(func.group(2), [])
            continue
        match = _LINE.match(line)
        if match and current is not None and not match.group(2).startswith("."):
            current.append(Instruction(int(match.group(1), 16), match.group(2), match.group(3)))
    return functions


def _loops(code: list[Instruction]) -> list[tuple[int, int]]:
    """(first, last) instruction indices of every loop: a conditional backward branch's
    span (an unconditional one jumps back to shared code: gcc ends its loops with a
    condition)."""
    index = {ins.address: i for i, ins in enumerate(code)}
    spans = []
    for i, ins in enumerate(code):
        target = ins.branch_target()
        conditional = ins.mnemonic.split(".")[0] not in ("b",)
        if target is not None and conditional and target <= ins.address and target in index:
            spans.append((index[target], i))
    return sorted(set(spans))


def _innermost(spans: list[tuple[int, int]]) -> list[tuple[int, int]]:
    return [s for s in spans if not any(o != s and s[0] <= o[0] and o[1] <= s[1] for o in spans)]


def _cost(code: list[Instruction], span: tuple[int, int]) -> int:
    return sum(ins.cycles() for ins in code[span[0] : span[1] + 1])


def _count(code: list[Instruction], span: tuple[int, int], names: tuple[str, ...]) -> int:
    return sum(ins.base in names for ins in code[span[0] : span[1] + 1])


class CycleEstimateError(RuntimeError):
    """The compiled code is not shaped as the estimate expects (say which loop)."""


def _bounded(code: list[Instruction], max_trip: int) -> int:
    """Every instruction once, plus each loop body ``max_trip`` more times."""
    return sum(i.cycles() for i in code) + sum(_cost(code, s) * max_trip for s in _loops(code))


def estimate_cycles(
    functions: dict[str, list[Instruction]],
    layers: list[tuple[int, int]],
    input_size: int,
    weight_bytes: int,
    max_trip: int,
) -> dict[str, object]:
    """The estimate of one ``cfo_build_observation`` + ``cfo_policy_act`` +
    ``cfo_action_to_setpoint``, and its parts (cycles).

    :param functions: the image's disassembly (:func:`parse_objdump`).
    :param layers: (n_in, n_out) of every layer, first to last.
    :param input_size: entries of the network's input.
    :param weight_bytes: bytes of weights streamed from flash per inference.
    :param max_trip: iterations bounding the loops outside the network (the longest
        vector they walk).
    :raises CycleEstimateError: a loop of ``cfo_policy_forward`` not found.
    """
    forward = functions.get("cfo_policy_forward")
    if not forward:
        raise CycleEstimateError("cfo_policy_forward is not in the image")
    spans = _loops(forward)
    inner = _innermost(spans)

    def pick(what: str, ok: object) -> tuple[int, int]:
        found = [s for s in inner if ok(s)]  # type: ignore[operator]
        if len(found) != 1:
            raise CycleEstimateError(
                f"found {len(found)} {what} loops in cfo_policy_forward, expected 1: the cycle "
                "estimate (cf_overtake/onboard/cycles.py) needs updating for this compiler"
            )
        return found[0]

    mac = max(inner, key=lambda s: _count(forward, s, _MULTIPLIES))
    unroll = _count(forward, mac, _MULTIPLIES)
    if unroll < 2:
        raise CycleEstimateError("no unrolled multiply-accumulate loop in cfo_policy_forward")
    remainder = pick("remainder", lambda s: s != mac and _count(forward, s, _MULTIPLIES) == 1
                     and _count(forward, s, ("vsub",)) == 0)  # fmt: skip
    activation = pick("activation", lambda s: any(i.calls() for i in forward[s[0] : s[1] + 1]))
    normalise = pick("normalisation", lambda s: _count(forward, s, ("vsub",)) == 1)
    rows = [s for s in spans if s[0] <= mac[0] and mac[1] <= s[1] and s != mac]
    if not rows:
        raise CycleEstimateError("the multiply-accumulate loop has no enclosing row loop")
    row = min(rows, key=lambda s: s[1] - s[0])
    nested = {i for s in inner if row[0] <= s[0] and s[1] <= row[1] for i in range(s[0], s[1] + 1)}
    row_overhead = sum(forward[i].cycles() for i in range(row[0], row[1] + 1) if i not in nested)
    tanh = sum(i.cycles() for i in functions.get("cfo_tanhf", []))
    hidden = sum(n_out for _, n_out in layers[:-1])
    mac_cycles = sum(n_out * (n_in // unroll) for n_in, n_out in layers) * _cost(forward, mac)
    mac_cycles += sum(n_out * (n_in % unroll) for n_in, n_out in layers) * _cost(forward, remainder)
    parts = {
        "multiply_accumulate": mac_cycles,
        "row_overhead": sum(n_out for _, n_out in layers) * row_overhead,
        "activations": hidden * (_cost(forward, activation) + tanh),
        "normalisation": input_size * _cost(forward, normalise),
        "flash_wait_states": FLASH_WAIT_STATES * -(-weight_bytes // 16),
    }
    rest = ("cfo_build_observation", "cfo_policy_act", "cfo_policy_input",
            "cfo_canonical_features", "cfo_action_to_setpoint")  # fmt: skip
    bound = sum(_bounded(functions.get(name, []), max_trip) for name in rest)
    helpers = [f for f in functions if f.startswith("__")]  # libgcc (soft-float double)
    calls = [i.calls() for i in functions.get("cfo_action_to_setpoint", []) if i.calls()]
    bound += sum(_bounded(functions.get(str(c), []), HELPER_TRIP) for c in calls if c in helpers)
    # the forward pass's own code outside the loops above (prologue, layer loop, clip)
    outside = (
        set(range(len(forward)))
        - {i for s in spans if s[0] <= mac[0] and mac[1] <= s[1] for i in range(s[0], s[1] + 1)}
        - {i for s in (activation, normalise) for i in range(s[0], s[1] + 1)}
    )
    bound += sum(forward[i].cycles() for i in outside) * len(layers)
    parts["everything_else_bound"] = bound
    return {
        "cycles": int(sum(parts.values())),
        "parts": {k: int(v) for k, v in parts.items()},
        "loops": {
            "multiply_accumulate": {
                "macs_per_iteration": unroll,
                "instructions": mac[1] - mac[0] + 1,
                "cycles_per_iteration": _cost(forward, mac),
            },
            "remainder": {
                "instructions": remainder[1] - remainder[0] + 1,
                "cycles_per_iteration": _cost(forward, remainder),
            },
            "row_overhead_cycles": row_overhead,
            "tanh_cycles_bound": tanh,
        },  # fmt: skip
        "method": "static: disassembly x Cortex-M4/FPv4 timing tables x trip counts "
        f"(taken branch 1+{BRANCH_REFILL}, {FLASH_WAIT_STATES} flash wait states per "
        "16-byte line of weights); an estimate, not a measurement",
    }
