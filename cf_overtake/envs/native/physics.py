"""``NativePhysics``: N ego drones integrated in compiled C, parameters per world.

The model is the one the MuJoCo scene realises (:mod:`cf_overtake.envs.model`): a free
rigid body with its centre of mass at its origin, four rotor forces ``gain_i * c_i``
along body z at ``(x_i, y_i, 0)`` with reaction torques ``yaw_i * gain_i * c_i`` about
body z, where ``c_i = (Omega_i / U_max)^2`` is the rotor's control (or its first-order
lag), gravity, and an optional world force and torque at the centre of mass. In
attitude mode the onboard PID cascade
(:class:`~cf_overtake.envs.attitude_controller.AttitudeController`) runs at every
substep on each world's own row (gains scaled per world).

Per-world parameters are NumPy arrays (attributes, writable in place; a row per world)
filled from :class:`~cf_overtake.params.CrazyflieParams` by :meth:`NativePhysics.set_params`:

========================= ======= ===============================================
array                     shape   meaning (unit)
========================= ======= ===============================================
``mass_kg``               (N,)    mass (kg)
``inertia_kgm2``          (N, 3)  principal moments Ixx, Iyy, Izz (kg m^2)
``gravity_mps2``          (N, 3)  gravity in the world frame (m/s^2)
``rotor_x_m``             (N, 4)  body x of rotors M1..M4 (m)
``rotor_y_m``             (N, 4)  body y of rotors M1..M4 (m)
``rotor_thrust_max_n``    (N, 4)  each rotor's thrust at U_max: Ct U_max^2 x scale (N)
``rotor_yaw_m``           (N, 4)  reaction torque per unit thrust, spin_i Cd / Ct (m)
``motor_time_constant_s`` (N, 4)  rotor lag tau (s); used when built with a lag
========================= ======= ===============================================

The state is kept in MuJoCo's free-joint coordinates (``qpos``: position, quaternion w
first; ``qvel``: world-frame velocity, body rates), which the Euler integrator needs;
:meth:`NativePhysics.states` and :meth:`NativePhysics.set_state` speak the report's
13-state (body-frame velocity) of :mod:`cf_overtake.dynamics`.
"""

from __future__ import annotations

import math
import os
from enum import StrEnum
from functools import cache
from typing import Any

import numpy as np

from cf_overtake import quaternion as quat
from cf_overtake.envs.actions import ControlMode
from cf_overtake.envs.attitude_controller import (
    AttitudeController,
    controller_userdata,
    scaled_gain_userdata,
)
from cf_overtake.envs.attitude_native import USERDATA_LAYOUT, USERDATA_SIZE
from cf_overtake.envs.native.build import Config, Simulator, view_of
from cf_overtake.params import (
    DEFAULT_FIRMWARE,
    DEFAULT_PARAMS,
    ROTOR_SIGNS_XY,
    ROTOR_SPIN_Z,
    CrazyflieParams,
    FirmwareParams,
)

__all__ = [
    "Integrator",
    "NativePhysics",
    "DEFAULT_MIN_BLOCK",
    "default_threads",
    "integrator_code",
    "mode_code",
]

DEFAULT_MIN_BLOCK = 32
"""Fewest worlds a thread is given. A world's control step costs ~1-3 us; waking a
pooled thread costs ~5-20 us, so below ~2 x 32 worlds one thread is faster."""

_CMD = USERDATA_LAYOUT["COMMAND"][0]
_RPM_SUM = USERDATA_LAYOUT["RPM_SUM"][0]


class Integrator(StrEnum):
    """How a physics substep is integrated."""

    EULER = "euler"
    """MuJoCo's semi-implicit Euler in MuJoCo's coordinates: the scene's own integrator
    (``<option integrator="Euler">``), so the trajectories equal MuJoCo's up to rounding."""
    RK4 = "rk4"
    """Classical RK4 of the report's ODE (:func:`cf_overtake.dynamics.rk4_step`), rotor
    forces held over the substep; the quaternion renormalised after each substep."""


_INTEGRATOR_CODES = {Integrator.EULER: 0, Integrator.RK4: 1}
_MODE_CODES = {ControlMode.ROTOR_SPEEDS: 0, ControlMode.ATTITUDE: 1}


def integrator_code(integrator: Integrator | str) -> int:
    """The C enum of an integrator (ValueError: not an :class:`Integrator`)."""
    return _INTEGRATOR_CODES[Integrator(integrator)]


def mode_code(control: ControlMode | str) -> int:
    """The C enum of a control mode (ValueError: not a :class:`ControlMode`)."""
    return _MODE_CODES[ControlMode(control)]


def default_threads() -> int:
    """One thread per CPU (at least 1)."""
    return max(1, os.cpu_count() or 1)


@cache
def _joint_addresses() -> Any:
    """The scene's ego joint addresses, which :func:`controller_userdata` records (the
    native loop reads the quaternion and rates from its own state, not from them)."""
    from cf_overtake.envs import model as scene

    model, ids = scene.load_scene(DEFAULT_PARAMS, nuserdata=USERDATA_SIZE)
    return model, ids.ego_body


class NativePhysics:
    """``n_worlds`` ego drones stepped together in compiled C on a thread pool.

    :param n_worlds: number of worlds N.
    :param control: ``"rotor_speeds"`` (commands are rotor speeds, RPM) or ``"attitude"``
        (roll rad, pitch rad, yaw rate rad/s, collective thrust N, through the onboard loop).
    :param params: the nominal drone: every world's parameters until :meth:`set_params`;
        its ``rpm_max`` maps rotor speeds to controls, and the attitude loop keeps its
        Ct and U_max (the firmware does not know the randomised drone).
    :param firmware: the attitude loop's gains and thrust constants.
    :param physics_dt_s: the substep (s); the env's 2 ms.
    :param n_substeps: substeps per :meth:`step` (the env's 10: 50 Hz control).
    :param motor_time_constant_s: rotor lag tau (s) of every world; 0: none (no lag state).
    :param integrator: :class:`Integrator` (default Euler, the MuJoCo scene's).
    :param threads: threads of the pool, the caller's included; None: one per CPU.
    :param min_block: fewest worlds per thread (:data:`DEFAULT_MIN_BLOCK`).
    """

    def __init__(
        self,
        n_worlds: int,
        *,
        control: ControlMode | str = ControlMode.ROTOR_SPEEDS,
        params: CrazyflieParams = DEFAULT_PARAMS,
        firmware: FirmwareParams = DEFAULT_FIRMWARE,
        physics_dt_s: float = 0.002,
        n_substeps: int = 10,
        motor_time_constant_s: float = 0.0,
        integrator: Integrator | str = Integrator.EULER,
        threads: int | None = None,
        min_block: int = DEFAULT_MIN_BLOCK,
    ) -> None:
        if not (isinstance(n_worlds, int | np.integer) and n_worlds >= 1):
            raise ValueError(f"n_worlds must be a whole number >= 1, got {n_worlds!r}")
        if not (isinstance(n_substeps, int | np.integer) and n_substeps >= 1):
            raise ValueError(f"n_substeps must be a whole number >= 1, got {n_substeps!r}")
        if not (math.isfinite(physics_dt_s) and physics_dt_s > 0):
            raise ValueError(f"physics_dt_s must be a positive time step (s), got {physics_dt_s!r}")
        if not (math.isfinite(motor_time_constant_s) and motor_time_constant_s >= 0):
            raise ValueError(
                f"motor_time_constant_s must be >= 0 s (0: no lag), got {motor_time_constant_s!r}"
            )
        n = int(n_worlds)
        self.n_worlds = n
        self.control = ControlMode(control)
        self.integrator = Integrator(integrator)
        self.params, self.firmware = params, firmware
        self.physics_dt_s, self.n_substeps = float(physics_dt_s), int(n_substeps)

        self._coords = np.zeros((n, 13))
        self.qpos = self._coords[:, 0:7]
        """(N, 7) position (m), quaternion (w first), in place."""
        self.qvel = self._coords[:, 7:13]
        """(N, 6) world-frame velocity (m/s), body rates (rad/s), in place."""
        self.qpos[:, 3] = 1.0
        self.ctrl = np.zeros((n, 4))
        """(N, 4) rotor controls (Omega / U_max)^2 of the last step (-)."""
        lag = motor_time_constant_s > 0
        self.act = np.zeros((n, 4)) if lag else None
        """(N, 4) the lagged controls (-), or None without a lag."""
        self.external_wrench = np.zeros((n, 6))
        """(N, 6) world force (N) and torque (N m) at the centre of mass, held over a step."""
        self.userdata: np.ndarray | None = None
        """(N, USERDATA_SIZE) attitude loop rows (attitude mode), else None."""

        self.mass_kg = np.zeros(n)
        self.inertia_kgm2 = np.zeros((n, 3))
        self.gravity_mps2 = np.zeros((n, 3))
        self.rotor_x_m = np.zeros((n, 4))
        self.rotor_y_m = np.zeros((n, 4))
        self.rotor_thrust_max_n = np.zeros((n, 4))
        self.rotor_yaw_m = np.zeros((n, 4))
        self.motor_time_constant_s = np.full((n, 4), float(motor_time_constant_s))
        self._rpm = np.zeros((n, 4))
        all_rows = np.arange(n)
        self.set_params(all_rows, params)
        if self.control is ControlMode.ATTITUDE:
            controller = AttitudeController(params, firmware, self.physics_dt_s)
            model, ego = _joint_addresses()
            self._userdata_row = controller_userdata(controller, model, ego)
            self.userdata = np.tile(self._userdata_row, (n, 1))
        hover = np.full(4, params.hover_rpm)
        self.set_state(all_rows, np.tile(_hover_13(), (n, 1)), motor_rpm=hover)

        config = Config(n, mode_code(self.control), integrator_code(self.integrator))
        config.dt = self.physics_dt_s
        views = {
            "time": (None, 1),
            "qpos": (self.qpos, 7),
            "qvel": (self.qvel, 6),
            "ctrl": (self.ctrl, 4),
            "act": (self.act, 4),
            "xfrc": (self.external_wrench, 6),
            "userdata": (self.userdata, USERDATA_SIZE),
            "mass": (self.mass_kg, 1),
            "inertia": (self.inertia_kgm2, 3),
            "gravity": (self.gravity_mps2, 3),
            "rotor_x": (self.rotor_x_m, 4),
            "rotor_y": (self.rotor_y_m, 4),
            "gain": (self.rotor_thrust_max_n, 4),
            "yaw": (self.rotor_yaw_m, 4),
            "tau": (self.motor_time_constant_s, 4),
        }
        for name, (array, size) in views.items():
            setattr(config, name, view_of(array, size, name))
        keep = tuple(a for a, _ in views.values() if a is not None)
        self._sim = Simulator(
            config, keep, threads if threads is not None else default_threads(), min_block
        )

    # ------------------------------------------------------------------ setup
    def set_params(
        self,
        rows: Any,
        params: CrazyflieParams,
        motor_scale: Any = (1.0, 1.0, 1.0, 1.0),
        attitude_gain_scale: float = 1.0,
    ) -> None:
        """Give the worlds ``rows`` the drone ``params`` (mass, inertia, Ct, Cd, arm, g),
        each rotor's strength ``motor_scale`` (4,) (-) and, in attitude mode, PID gains
        times ``attitude_gain_scale`` (-); the attitude loop's state is reset."""
        scale = np.asarray(motor_scale, dtype=np.float64)
        r = params.rotor_offset_m
        self.mass_kg[rows] = params.mass_kg
        self.inertia_kgm2[rows] = params.inertia_kgm2
        self.gravity_mps2[rows] = (0.0, 0.0, -params.gravity_mps2)
        self.rotor_x_m[rows] = [sx * r for sx, _ in ROTOR_SIGNS_XY]
        self.rotor_y_m[rows] = [sy * r for _, sy in ROTOR_SIGNS_XY]
        self.rotor_thrust_max_n[rows] = params.ct_n_per_rpm2 * params.rpm_max**2 * scale
        self.rotor_yaw_m[rows] = [s * params.yaw_torque_per_thrust_m for s in ROTOR_SPIN_Z]
        if self.userdata is not None:
            k = float(attitude_gain_scale)
            row = self._userdata_row if k == 1.0 else scaled_gain_userdata(self._userdata_row, k)
            self.userdata[rows] = row

    def set_state(self, rows: Any, states: np.ndarray, motor_rpm: Any | None = None) -> None:
        """Put the worlds ``rows`` in the report's 13-states ``states`` (p m, q, body
        velocity m/s, body rates rad/s) (len(rows), 13); their motors (lag state) at
        ``motor_rpm`` (RPM, (4,) or (len(rows), 4); None: hover of the nominal drone)."""
        x = np.asarray(states, dtype=np.float64).reshape(-1, 13)
        coords = np.empty_like(x)
        coords[:, 0:7] = x[:, 0:7]
        for k in range(x.shape[0]):
            coords[k, 7:10] = quat.rotate(x[k, 3:7], x[k, 7:10])
        coords[:, 10:13] = x[:, 10:13]
        self._coords[rows] = coords
        if self.act is not None:
            rpm = np.full(4, self.params.hover_rpm) if motor_rpm is None else motor_rpm
            self.act[rows] = np.square(np.asarray(rpm, dtype=np.float64) / self.params.rpm_max)

    # ------------------------------------------------------------------ stepping
    def step(self, commands: np.ndarray) -> np.ndarray:
        """One control step (``n_substeps`` substeps) of every world; its 13-states.

        :param commands: (N, 4): rotor speeds (RPM) in rotor-speed mode; roll (rad),
            pitch (rad), yaw rate (rad/s), collective thrust (N) in attitude mode.
        :returns: :meth:`states` after the step (N, 13).
        """
        c = np.asarray(commands, dtype=np.float64)
        if c.shape != (self.n_worlds, 4):
            raise ValueError(f"commands must have shape ({self.n_worlds}, 4), got {c.shape}")
        if self.control is ControlMode.ROTOR_SPEEDS:
            u = c / self.params.rpm_max
            np.multiply(u, u, out=self.ctrl)
            self._sim.step(self.n_substeps)
            self._rpm[:] = c
        else:
            ud = self.userdata
            assert ud is not None
            ud[:, _CMD : _CMD + 4] = c
            ud[:, _RPM_SUM : _RPM_SUM + 4] = 0.0
            self._sim.step(self.n_substeps)
            np.divide(ud[:, _RPM_SUM : _RPM_SUM + 4], self.n_substeps, out=self._rpm)
        return self.states()

    @property
    def rotor_rpm(self) -> np.ndarray:
        """(N, 4) mean rotor speeds over the last step (RPM): the commanded ones in
        rotor-speed mode, the attitude loop's in attitude mode."""
        return self._rpm.copy()

    @property
    def threads_used(self) -> int:
        """Threads a step runs on (fewer than the pool when the worlds are few)."""
        return self._sim.threads_used

    def states(self) -> np.ndarray:
        """(N, 13) the report's states: p (m), q with qw >= 0, body velocity (m/s), body
        rates (rad/s)."""
        out = np.empty((self.n_worlds, 13))
        out[:, 0:7] = self.qpos
        out[out[:, 3] < 0.0, 3:7] *= -1.0
        out[:, 7:10] = _rotate_inverse(self.qpos[:, 3:7], self.qvel[:, 0:3])
        out[:, 10:13] = self.qvel[:, 3:6]
        return out

    def close(self) -> None:
        """Stop the thread pool."""
        self._sim.close()


def _hover_13() -> np.ndarray:
    x = np.zeros(13)
    x[3] = 1.0
    return x


def _rotate_inverse(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """S(q)^T v for rows of unit quaternions q (N, 4) and vectors v (N, 3)."""
    w, x, y, z = q.T
    vx, vy, vz = v.T
    return np.stack(
        (
            (1 - 2 * (y * y + z * z)) * vx + 2 * (x * y + w * z) * vy + 2 * (x * z - w * y) * vz,
            2 * (x * y - w * z) * vx + (1 - 2 * (x * x + z * z)) * vy + 2 * (y * z + w * x) * vz,
            2 * (x * z + w * y) * vx + 2 * (y * z - w * x) * vy + (1 - 2 * (x * x + y * y)) * vz,
        ),
        axis=1,
    )
