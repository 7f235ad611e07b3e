"""``EnvKernel``: the batched env's step around the physics, compiled (``cf_env.c``).

The C is the compiled form of the env core that :mod:`cf_overtake.envs.core`,
:mod:`~cf_overtake.envs.events`, :mod:`~cf_overtake.envs.rewards` and
:mod:`~cf_overtake.envs.observation` define (they stay the reference, used by the single
env): per world, the action delay ring and the action map before the physics; the
step counter, the obstacle's path, the ego state, the geometric events, the reward
terms, the observation and the episode's end after it. tests/test_env_kernel.py pins it
to those functions on random states; tests/test_vector_env.py pins world i of the
batched env to the single env.

The kernel owns the worlds' per-episode arrays (attributes, used in place: the env
writes them at a reset) and the step's outputs (``obs``, ``info``, ``flags``, ``near``),
which every step overwrites: callers copy what they hand out. The state rows it reads
and writes (qpos, qvel, ctrl, userdata, the rotor gains, the obstacle's mocap) are
strided views of the physics' own arrays (``mujoco.batch.Batch``'s or
:class:`~cf_overtake.envs.native.NativeBatch`'s).
"""

from __future__ import annotations

import ctypes
from enum import IntEnum
from typing import Any

import numpy as np

from cf_overtake.envs.actions import ControlMode
from cf_overtake.envs.attitude_native import USERDATA_SIZE
from cf_overtake.envs.native.build import View, load_library, view_of
from cf_overtake.envs.native.physics import mode_code
from cf_overtake.envs.native.step_layout import FLAG_SIZE, INFO_SIZE
from cf_overtake.envs.observation import OBS_HIGH, OBS_LOW, OBS_SIZE
from cf_overtake.envs.rewards import COST_NORMALISER, STAGE_Q, STAGE_R_PER_KRPM2

__all__ = ["EnvKernel", "Phase", "BadActionsError"]

_c_double, _c_int, _c_long = ctypes.c_double, ctypes.c_int, ctypes.c_long
_c_void_p = ctypes.c_void_p
_DOUBLES = (
    "control_dt", "rpm_max", "hover_rpm", "thrust_max_n", "max_tilt", "max_yaw_rate",
    "safety_radius", "bound", "contact_check", "floor_check", "success_radius",
    "success_speed", "ego_radius", "ego_half_height", "floor_band", "success_bonus",
    "collision_penalty", "crash_penalty", "cost_scale", "r_per_krpm2", "action_tolerance",
)  # fmt: skip
_ARRAYS = (
    "actions", "late", "ring", "delay", "applied", "prev_action", "sag_per_s", "gain0",
    "target", "obstacle_start", "obstacle_velocity", "obstacle_duration", "steps", "hold",
    "obs", "info", "flags", "near",
)  # fmt: skip
_VIEWS = ("qpos", "qvel", "ctrl", "userdata", "gain", "obstacle_mocap")


class Phase(IntEnum):
    """What a :meth:`EnvKernel.step` call does (``cf_env.c``'s CFE_*)."""

    ALL = 0
    """Before the physics, the native physics, after it."""
    BEFORE = 1
    """Before another engine's physics."""
    AFTER = 2
    """After it."""


class BadActionsError(ValueError):
    """An action is not finite, or outside the action space (the C checked)."""


class StepConfig(ctypes.Structure):
    """``cfe_config`` of ``cf_env.c``."""

    _fields_ = [
        ("n_worlds", _c_int),
        ("mode", _c_int),
        ("n_substeps", _c_int),
        ("ring_size", _c_int),
        ("hold_steps", _c_int),
        ("terminate_on_success", _c_int),
        ("has_sag", _c_int),
        ("max_episode_steps", _c_long),
        *((name, _c_double) for name in _DOUBLES),
        ("q", _c_double * 13),
        ("obs_high", ctypes.c_float * OBS_SIZE),
        ("obs_low", ctypes.c_float * OBS_SIZE),
        *((name, _c_void_p) for name in _ARRAYS),
        *((name, View) for name in _VIEWS),
    ]


def _library() -> Any:
    lib = load_library()
    if not hasattr(lib, "_cfe_ready"):
        lib.cfe_step.restype = ctypes.c_longlong
        lib.cfe_step.argtypes = (_c_void_p, ctypes.POINTER(StepConfig), _c_int, _c_int)
        lib.cfe_finish.restype = None
        lib.cfe_finish.argtypes = (ctypes.POINTER(StepConfig), _c_long)
        lib.cfe_observe.restype = None
        lib.cfe_observe.argtypes = (ctypes.POINTER(StepConfig), _c_void_p, _c_long)
        lib.cfe_config_size.restype = _c_int
        if lib.cfe_config_size() != ctypes.sizeof(StepConfig):
            from cf_overtake.envs.native.build import NativeBuildError

            raise NativeBuildError("cf_env.c's cfe_config does not match env_step.StepConfig")
        lib._cfe_ready = True
    return lib


class EnvKernel:
    """The compiled env step of ``n_worlds`` worlds.

    :param n_worlds: worlds N.
    :param control: the control mode.
    :param n_substeps: physics substeps per control step.
    :param ring_size: the action ring's slots (the longest action delay + 1).
    :param settings: the scalars of ``cfe_config`` by name (``control_dt``, ``rpm_max``,
        ``hover_rpm``, ``thrust_max_n``, ``max_tilt``, ``max_yaw_rate``, ``safety_radius``,
        ``bound``, ``contact_check``, ``floor_check``, ``success_radius``,
        ``success_speed``, ``ego_radius``, ``ego_half_height``, ``floor_band`` (the ego's
        collision cylinder and the band of its lowest point's height, m, where MuJoCo
        decides a floor contact: inf for always), ``success_bonus``,
        ``collision_penalty``, ``crash_penalty``, ``action_tolerance``, ``hold_steps``,
        ``terminate_on_success``, ``max_episode_steps``, ``has_sag``).
    :param views: the state rows by name: ``qpos`` (N, 7), ``qvel`` (N, 6), ``ctrl``
        (N, 4), ``userdata`` (attitude mode), ``gain`` (N, 4: the rotor gains, with
        ``has_sag``), ``obstacle_mocap`` (N, 3); strided views, used in place.
    :param simulator: the native physics' :class:`~cf_overtake.envs.native.build.Simulator`
        (:attr:`Phase.ALL` steps it, on its thread pool), or None (another engine).
    """

    def __init__(
        self,
        n_worlds: int,
        control: ControlMode,
        n_substeps: int,
        ring_size: int,
        settings: dict[str, Any],
        views: dict[str, np.ndarray | None],
        simulator: Any | None = None,
    ) -> None:
        n = int(n_worlds)
        self.n_worlds = n
        self.actions = np.zeros((n, 4))
        """(N, 4) the step's actions (written by the caller, clipped by the C)."""
        self.late = np.zeros(n, dtype=np.uint8)
        """(N,) 1 where this step's command is late (with ``late=True``)."""
        self.ring = np.zeros((ring_size, n, 4))
        self.delay = np.zeros(n, dtype=np.int64)
        self.applied = np.zeros((n, 4))
        self.prev_action = np.zeros((n, 4))
        self.sag_per_s = np.zeros(n)
        self.gain0 = np.zeros((n, 4))
        self.target = np.zeros((n, 3))
        self.obstacle_start = np.zeros((n, 3))
        self.obstacle_velocity = np.zeros((n, 3))
        self.obstacle_duration = np.zeros(n)
        self.steps = np.zeros(n, dtype=np.int64)
        self.hold = np.zeros(n, dtype=np.int64)
        self.obs = np.zeros((n, OBS_SIZE), dtype=np.float32)
        """(N, 26) the observations of the last call."""
        self.info = np.zeros((INFO_SIZE, n))
        """(INFO_SIZE, N) the float results (step_layout.INFO_COLUMNS)."""
        self.flags = np.zeros((FLAG_SIZE, n), dtype=np.bool_)
        """(FLAG_SIZE, N) the boolean results (step_layout.FLAG_ROWS)."""
        self.near = np.zeros(n, dtype=np.uint8)
        """(N,) the worlds whose shapes may touch (step_layout.NEAR bits)."""

        c = StepConfig()
        c.n_worlds, c.mode, c.n_substeps, c.ring_size = n, mode_code(control), n_substeps, ring_size
        for name in ("hold_steps", "terminate_on_success", "max_episode_steps", "has_sag"):
            setattr(c, name, int(settings[name]))
        for name in _DOUBLES:
            if name not in ("cost_scale", "r_per_krpm2"):
                setattr(c, name, float(settings[name]))
        c.cost_scale = -1.0 / COST_NORMALISER
        c.r_per_krpm2 = STAGE_R_PER_KRPM2
        c.q[:] = STAGE_Q.tolist()
        c.obs_high[:] = OBS_HIGH.tolist()
        c.obs_low[:] = OBS_LOW.tolist()
        for name in _ARRAYS:
            if name != "late":
                setattr(c, name, getattr(self, name).ctypes.data)
        sizes = {"qpos": 7, "qvel": 6, "ctrl": 4, "userdata": USERDATA_SIZE, "gain": 4,
                 "obstacle_mocap": 3}  # fmt: skip
        for name in _VIEWS:
            setattr(c, name, view_of(views.get(name), sizes[name], name))
        self._config = c
        self._ref = ctypes.byref(c)
        self._late_address = self.late.ctypes.data
        self._keep = tuple(v for v in views.values() if v is not None)
        self._lib = _library()
        self._simulator = simulator
        self._step = self._lib.cfe_step
        self._phase_all = simulator is not None

    def set_late(self, late: bool) -> None:
        """Whether the next steps read :attr:`late` (a late command per world) or not."""
        self._config.late = self._late_address if late else None

    def step(self, head: int, phase: Phase) -> tuple[int, int]:
        """One control step of every world, the action ring at slot ``head``.

        :returns: (worlds ended, worlds flagged near) (0, 0 for :attr:`Phase.BEFORE`).
        :raises BadActionsError: an action not finite or outside [-1, 1] (nothing changed).
        """
        handle = self._simulator._handle if phase is Phase.ALL else None
        code = self._step(handle, self._ref, head, phase)
        if code < 0:
            raise BadActionsError("not finite" if code == -1 else "outside the action space")
        return code >> 32, code & 0xFFFFFFFF

    def finish(self, world: int) -> None:
        """Re-derive world ``world``'s event rewards and end from its flags (after a
        contact check changed them)."""
        self._lib.cfe_finish(self._ref, world)

    def observe(self, worlds: np.ndarray) -> None:
        """The outputs of the worlds ``worlds`` as an episode's start reports them (their
        state, the obstacle at their time, hover rotor speeds, no events, no reward)."""
        rows = np.ascontiguousarray(worlds, dtype=np.int64)
        self._lib.cfe_observe(self._ref, rows.ctypes.data, len(rows))
