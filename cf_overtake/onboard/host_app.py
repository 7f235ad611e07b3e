"""The Crazyflie app built for this machine, driven tick by tick: what the virtual
Crazyflie (:mod:`cf_overtake.hardware.virtual_cf`) runs as its on-board app.

:func:`app_library` exports a student's app (:func:`~cf_overtake.onboard.app.export_app`:
``cfo_app.c``, the policy's C, ``cfo_app_config.h``) and compiles it with the firmware's
test double (``app/host/``) into a shared library in the project's cache folder, once
per content (the key hashes every source). :class:`HostApp` loads a private copy of it
(the app keeps its state in static memory: one copy per virtual Crazyflie) and is the
firmware around it: the estimate it reads through the log API, the app-channel packets
it receives, its parameters and log variables by name, the setpoints it gives the
commander, one FreeRTOS tick (1 ms) at a time.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

__all__ = [
    "HostApp",
    "AppVariable",
    "CommanderSetpoint",
    "APP_GROUP",
    "app_library",
    "student_control_dt_s",
]

APP_GROUP = "cfo"
"""The app's parameter and log group (``PARAM_GROUP_START(cfo)`` in ``cfo_app.c``)."""

_PARAM_TYPES = {0: "float", 1: "uint8_t"}
"""``PARAM_*`` codes of the test double's ``cfo_host_firmware.h`` -> C type."""
_LOG_TYPES = {0: "uint8_t", 1: "uint16_t", 2: "uint32_t"}
"""``LOG_*`` codes of the test double -> C type."""
_CTYPES = {"float": ctypes.c_float, "uint8_t": ctypes.c_uint8, "uint16_t": ctypes.c_uint16,
           "uint32_t": ctypes.c_uint32}  # fmt: skip
_MAX_VARIABLES = 32


def student_control_dt_s(student: str | Path) -> float:
    """The control period a student was trained at (s): its env options', else the
    env's default (the app's tick)."""
    import inspect

    from cf_overtake.envs.cf_overtake_env import CfOvertakeEnv
    from cf_overtake.policies.student_file import read_description

    env = read_description(student).env_options
    default = inspect.signature(CfOvertakeEnv.__init__).parameters["control_dt_s"].default
    return float(env.get("control_dt_s", default))


def _cache_folder() -> Path:
    from cf_overtake.cache import cache_dir, private_dir

    return private_dir(cache_dir() / "onboard", "on-board app cache folder")


def app_library(student: str | Path, cache: str | Path | None = None) -> Path:
    """The host build of ``student``'s app (exported and compiled if not cached).

    :param student: an attitude-mode student zip.
    :param cache: folder of the builds (default: ``onboard/`` in the project's cache,
        :func:`cf_overtake.cache.cache_dir`, private to the user).
    :raises OnboardExportError: a student the export refuses (e.g. rotor speeds).
    :raises OnboardBuildError: no gcc, or a compile error.
    """
    from cf_overtake.onboard.app import HOST_FIRMWARE, build_app_host_library, export_app
    from cf_overtake.onboard.model import load_onboard_model

    model = load_onboard_model(student)
    folder = Path(cache) if cache is not None else _cache_folder()
    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        files = export_app(model, Path(tmp) / "app", student_control_dt_s(student))
        digest = hashlib.sha256()
        host = resources.files("cf_overtake.onboard") / "app" / "host"
        sources = sorted(files, key=lambda p: p.name)
        for path in sources:
            digest.update(path.name.encode() + b"\0" + path.read_bytes())
        for name in (*HOST_FIRMWARE, "cfo_host_firmware.h"):
            digest.update(name.encode() + b"\0" + (host / name).read_bytes())
        out = folder / f"cfo_app_{digest.hexdigest()[:16]}.so"
        if not out.is_file():
            built = build_app_host_library(Path(tmp) / "app", Path(tmp) / out.name)
            os.replace(built, out)  # atomic: a concurrent build gives the same file
    return out


class _Attitude(ctypes.Structure):
    _fields_ = [("timestamp", ctypes.c_uint32)] + [(n, ctypes.c_float) for n in "rpy"]


class _Point(ctypes.Structure):
    _fields_ = [("timestamp", ctypes.c_uint32)] + [(n, ctypes.c_float) for n in "xyz"]


class _Setpoint(ctypes.Structure):
    """``setpoint_t`` of the test double (``cfo_host_firmware.h``)."""

    _fields_ = [
        ("timestamp", ctypes.c_uint32),
        ("attitude", _Attitude),
        ("attitudeRate", _Attitude),
        ("thrust", ctypes.c_float),
        ("position", _Point),
        ("velocity", _Point),
        ("mode", ctypes.c_int * 7),  # x y z roll pitch yaw quat
    ]


MODE_DISABLE, MODE_ABS, MODE_VELOCITY = range(3)
"""``stab_mode_t``."""


@dataclass(frozen=True)
class CommanderSetpoint:
    """One setpoint the app gave the commander, as the firmware holds it.

    :param position_m: modeAbs on x, y, z: hold this position (world, m), else None.
    :param roll_deg: roll (deg), modeAbs (angle mode).
    :param pitch_deg: pitch (deg) in the firmware's sense (cflib's sent pitch, negated).
    :param yaw_rate_dps: yaw rate (deg/s) in the firmware's sense.
    :param thrust: thrust command (0..65535).
    :param relaxed: the app handed the priority back after this one (motors off).
    """

    position_m: tuple[float, float, float] | None
    roll_deg: float
    pitch_deg: float
    yaw_rate_dps: float
    thrust: float
    relaxed: bool = False


@dataclass(frozen=True)
class AppVariable:
    """One of the app's parameters or log variables: ``group.name``, C type, address."""

    name: str
    ctype: str
    address: int

    def read(self) -> float:
        """Its value now."""
        return float(_CTYPES[self.ctype].from_address(self.address).value)

    def write(self, value: float) -> None:
        """Set it (a parameter written by the host)."""
        kind = _CTYPES[self.ctype]
        kind.from_address(self.address).value = value if self.ctype == "float" else int(value)


class HostApp:
    """One running copy of the app (see the module doc).

    :param library: a build of :func:`app_library` (copied, then loaded privately).
    """

    def __init__(self, library: str | Path) -> None:
        library = Path(library)
        with tempfile.TemporaryDirectory() as tmp:  # a fresh copy: fresh static memory
            copy = Path(tmp) / library.name
            shutil.copyfile(library, copy)
            self._lib = lib = ctypes.CDLL(str(copy))
        lib.cfo_host_run.argtypes = [ctypes.c_uint32]
        lib.cfo_host_run.restype = ctypes.c_uint32
        lib.cfo_host_push_packet.argtypes = [ctypes.c_char_p, ctypes.c_size_t]
        lib.cfo_host_push_packet.restype = ctypes.c_int
        lib.cfo_host_shutdown.argtypes, lib.cfo_host_shutdown.restype = [], None
        self._estimate = (ctypes.c_float * 16).in_dll(lib, "cfo_host_estimate")
        self._setpoint = _Setpoint.in_dll(lib, "cfo_host_setpoint")
        self._setpoints = ctypes.c_uint32.in_dll(lib, "cfo_host_setpoints")
        self._relaxed = ctypes.c_uint32.in_dll(lib, "cfo_host_relaxed")
        self._next_wake = ctypes.c_uint32.in_dll(lib, "cfo_host_next_wake")
        self._seen = (0, 0)
        self._closed = False
        self.params = self._table(f"cfo_host_param_{APP_GROUP}", _PARAM_TYPES)
        self.logs = self._table(f"cfo_host_log_{APP_GROUP}", _LOG_TYPES)
        self.tick_ms = int(lib.cfo_host_run(0))  # starts the app's task: it waits for tick 1+

    def _table(self, function: str, types: dict[int, str]) -> dict[str, AppVariable]:
        out = (ctypes.c_void_p * _MAX_VARIABLES)()
        names = (ctypes.c_char_p * _MAX_VARIABLES)()
        codes = (ctypes.c_int * _MAX_VARIABLES)()
        n = getattr(self._lib, function)(out, names, codes)
        table = {}
        for i in range(n):
            name = f"{APP_GROUP}.{names[i].decode()}"
            if codes[i] not in types:
                raise ValueError(f"{name}: unknown type code {codes[i]} in the app's tables")
            table[name] = AppVariable(name, types[codes[i]], int(out[i]))
        return table

    @property
    def next_wake_ms(self) -> int:
        """The tick (ms) at which the app's task wakes next."""
        return int(self._next_wake.value)

    def set_estimate(
        self,
        pos_m: Sequence[float],
        vel_world_mps: Sequence[float],
        quat_wxyz: Sequence[float],
        gyro_dps: Sequence[float],
    ) -> None:
        """What ``stateEstimate.*`` and ``gyro.*`` read now: position (m), world velocity
        (m/s), attitude (body -> world, w first), body rates (deg/s)."""
        values = [*pos_m, *vel_world_mps, *quat_wxyz, *gyro_dps]
        if len(values) != 13:
            raise ValueError("need 3 + 3 + 4 + 3 estimate entries")
        for i, v in enumerate(values):
            self._estimate[i] = float(v)

    def push_packet(self, data: bytes) -> bool:
        """An app-channel packet from the host (False: the app's queue is full)."""
        return bool(self._lib.cfo_host_push_packet(bytes(data), len(data)))

    def run(self, tick_ms: int) -> CommanderSetpoint | None:
        """Let the app run up to ``tick_ms``; the last setpoint it gave on the way (None:
        none)."""
        if self._closed:
            raise RuntimeError("the app was shut down")
        self.tick_ms = int(self._lib.cfo_host_run(int(tick_ms)))
        seen = (int(self._setpoints.value), int(self._relaxed.value))
        if seen == self._seen:
            return None
        relaxed = seen[1] != self._seen[1]
        self._seen = seen
        s = self._setpoint
        position = None
        if list(s.mode)[:3] == [MODE_ABS] * 3:
            position = (float(s.position.x), float(s.position.y), float(s.position.z))
        return CommanderSetpoint(position, float(s.attitude.r), float(s.attitude.p),
                                 float(s.attitudeRate.y), float(s.thrust), relaxed)  # fmt: skip

    def close(self) -> None:
        """End the app's task (safe to call twice)."""
        if not self._closed:
            self._closed = True
            self._lib.cfo_host_shutdown()
