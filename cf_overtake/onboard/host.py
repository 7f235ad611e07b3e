"""The exported C, built for this machine with gcc and called through :mod:`ctypes`.

:func:`build_host_library` compiles the sources :func:`~cf_overtake.onboard.codegen.export_c`
wrote into a shared library with the flags the ARM build uses where they touch the
arithmetic (C99, ``-O2``, ``-ffp-contract=off``: no fused multiply-adds, so the host
and the reference round alike; ``-fno-math-errno``: ``sqrtf`` is the instruction).
:class:`HostPolicy` is that library as Python functions on NumPy arrays.
"""

from __future__ import annotations

import ctypes
import shutil
import subprocess
from pathlib import Path

import numpy as np

from cf_overtake.onboard.codegen import C_SOURCES

__all__ = [
    "COMMON_CFLAGS",
    "OnboardBuildError",
    "HostPolicy",
    "build_host_library",
    "find_compiler",
]

COMMON_CFLAGS = (
    "-std=c99",
    "-O2",
    "-ffp-contract=off",
    "-fno-math-errno",
    "-Wall",
    "-Wextra",
    "-Werror",
    "-pedantic",
)
"""Compiler flags of both builds (host and Cortex-M4F)."""


class OnboardBuildError(RuntimeError):
    """A compiler is missing or refused the generated C (the message says which)."""


def find_compiler(name: str = "gcc") -> str | None:
    """The path of compiler ``name``, or None if it is not installed."""
    return shutil.which(name)


def _run(cmd: list[str]) -> str:
    result = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if result.returncode != 0:
        raise OnboardBuildError(f"{' '.join(cmd[:2])} ... failed: {result.stderr.strip()}")
    return result.stdout


def build_host_library(src_dir: str | Path, out: str | Path | None = None) -> Path:
    """Compile the policy in ``src_dir`` into a shared library (default
    ``src_dir/libcfo_policy.so``); returns its path.

    :raises OnboardBuildError: no gcc (install it: ``apt-get install gcc``) or a
        compile error.
    """
    gcc = find_compiler("gcc")
    if gcc is None:
        raise OnboardBuildError("gcc is not installed: apt-get install gcc")
    src = Path(src_dir)
    lib = Path(out) if out is not None else src / "libcfo_policy.so"
    lib.parent.mkdir(parents=True, exist_ok=True)
    sources = [str(src / name) for name in C_SOURCES]
    _run([gcc, *COMMON_CFLAGS, "-shared", "-fPIC", f"-I{src}", *sources, "-o", str(lib)])
    return lib


class _Setpoint(ctypes.Structure):
    _fields_ = [
        ("roll_deg", ctypes.c_float),
        ("pitch_deg", ctypes.c_float),
        ("yaw_rate_dps", ctypes.c_float),
        ("thrust", ctypes.c_uint16),
    ]


_FLOATS = np.ctypeslib.ndpointer(dtype=np.float32, flags="C_CONTIGUOUS")


class HostPolicy:
    """The C policy of a host build, one function per C entry point.

    The library keeps its state (the history ring) in static memory: one
    ``HostPolicy`` per library file at a time.

    :param library: the shared library of :func:`build_host_library`.
    :param input_size: the network's input size (the model's), to size the buffers.
    """

    def __init__(self, library: str | Path, input_size: int) -> None:
        self._lib = ctypes.CDLL(str(Path(library).resolve()))
        self.input_size = int(input_size)
        lib = self._lib
        lib.cfo_policy_reset.restype = None
        lib.cfo_policy_reset.argtypes = []
        lib.cfo_build_observation.restype = None
        lib.cfo_build_observation.argtypes = [_FLOATS] * 9
        lib.cfo_canonical_features.restype = None
        lib.cfo_canonical_features.argtypes = [_FLOATS, _FLOATS]
        lib.cfo_policy_input.restype = None
        lib.cfo_policy_input.argtypes = [_FLOATS, _FLOATS]
        lib.cfo_policy_forward.restype = None
        lib.cfo_policy_forward.argtypes = [_FLOATS, _FLOATS]
        lib.cfo_policy_act.restype = ctypes.c_int
        lib.cfo_policy_act.argtypes = [_FLOATS, _FLOATS]
        lib.cfo_action_to_setpoint.restype = None
        lib.cfo_action_to_setpoint.argtypes = [_FLOATS, ctypes.POINTER(_Setpoint)]
        lib.cfo_tanhf.restype = ctypes.c_float
        lib.cfo_tanhf.argtypes = [ctypes.c_float]

    @staticmethod
    def _vector(values: np.ndarray, size: int, what: str) -> np.ndarray:
        x = np.ascontiguousarray(values, dtype=np.float32)
        if x.shape != (size,):
            raise ValueError(f"{what} must have shape ({size},), got {x.shape}")
        return x

    def reset(self) -> None:
        """A new episode (forget the remembered steps)."""
        self._lib.cfo_policy_reset()

    def observation(
        self,
        pos_m: np.ndarray,
        quat_wxyz: np.ndarray,
        vel_world_mps: np.ndarray,
        rates_radps: np.ndarray,
        target_m: np.ndarray,
        obstacle_pos_m: np.ndarray,
        obstacle_vel_mps: np.ndarray,
        prev_action: np.ndarray,
    ) -> np.ndarray:
        """``cfo_build_observation``: the observation (26,) of the onboard estimate
        (world position m, quaternion w-first, world velocity m/s, body rates rad/s),
        the target (m), the obstacle (m, m/s) and the last action."""
        sizes = (3, 4, 3, 3, 3, 3, 3, 4)
        names = ("pos_m", "quat_wxyz", "vel_world_mps", "rates_radps", "target_m",
                 "obstacle_pos_m", "obstacle_vel_mps", "prev_action")  # fmt: skip
        values = (pos_m, quat_wxyz, vel_world_mps, rates_radps, target_m, obstacle_pos_m,
                  obstacle_vel_mps, prev_action)  # fmt: skip
        args = [self._vector(v, n, name) for v, n, name in zip(values, sizes, names, strict=True)]
        out = np.empty(26, np.float32)
        self._lib.cfo_build_observation(*args, out)
        return out

    def canonical_features(self, obs: np.ndarray) -> np.ndarray:
        """``cfo_canonical_features`` of one observation (30,)."""
        out = np.empty(30, np.float32)
        self._lib.cfo_canonical_features(self._vector(obs, 26, "obs"), out)
        return out

    def policy_input(self, obs: np.ndarray) -> np.ndarray:
        """``cfo_policy_input``: the network's input (advances the history)."""
        out = np.empty(self.input_size, np.float32)
        self._lib.cfo_policy_input(self._vector(obs, 26, "obs"), out)
        return out

    def forward(self, network_input: np.ndarray) -> np.ndarray:
        """``cfo_policy_forward``: the action (4,) of one network input."""
        out = np.empty(4, np.float32)
        self._lib.cfo_policy_forward(self._vector(network_input, self.input_size, "input"), out)
        return out

    def act(self, obs: np.ndarray) -> np.ndarray:
        """``cfo_policy_act``: the action (4,) of one observation (advances the history).

        :raises ValueError: the C refused a non-finite observation.
        """
        out = np.empty(4, np.float32)
        if self._lib.cfo_policy_act(self._vector(obs, 26, "obs"), out) != 0:
            raise ValueError("the on-board policy refused a non-finite observation")
        return out

    def setpoint(self, action: np.ndarray) -> tuple[float, float, float, int]:
        """``cfo_action_to_setpoint``: (roll deg, pitch deg, yaw rate deg/s, thrust) of
        an action, in the order of ``send_setpoint``."""
        sp = _Setpoint()
        self._lib.cfo_action_to_setpoint(self._vector(action, 4, "action"), ctypes.byref(sp))
        return (sp.roll_deg, sp.pitch_deg, sp.yaw_rate_dps, int(sp.thrust))

    def tanh(self, x: float) -> float:
        """``cfo_tanhf``."""
        return float(self._lib.cfo_tanhf(float(x)))
