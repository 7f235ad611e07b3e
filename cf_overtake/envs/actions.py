"""The two action spaces of CfOvertake-v0 and their maps to physical commands.

Every action is a ``Box(-1, 1, (4,), float32)``.

``rotor_speeds`` (default): a_i -> Omega_i = (a_i + 1) / 2 * U_max (RPM), rotors M1..M4.

``attitude``: the command set of the Crazyflie's ``send_setpoint``, in our frames:

===== ======================= ================================== ====
index meaning                 map from a in [-1, 1]              unit
===== ======================= ================================== ====
0     roll setpoint           a * MAX_TILT_RAD                   rad
1     pitch setpoint          a * MAX_TILT_RAD                   rad
2     yaw-rate setpoint       a * MAX_YAW_RATE_RADPS             rad/s
3     collective thrust       (a + 1) / 2 * params.thrust_max_n  N
===== ======================= ================================== ====

Roll and pitch are intrinsic Z-Y-X Euler angles (:func:`cf_overtake.quaternion.to_euler`),
positive by the right-hand rule about body x (forward) and y (left): positive roll
lowers the right side, positive pitch lowers the nose (and accelerates forward). The
firmware's legacy pitch and yaw-rate signs are the hardware layer's business.

The module also holds the other physical maps every layer shares, one function each
(with its inverse, pinned by ``tests/test_physical_maps.py``):

- :func:`action_to_rpm` / :func:`rpm_to_action`, and :func:`rpm_per_action_unit`;
- :func:`thrust_to_motor_command` / :func:`motor_command_to_thrust`: collective thrust
  (N) <-> the firmware's per-motor thrust command (docs/crazyflie.md §4), exact floats
  (the wire's rounded, clipped integer is ``hardware.conversions.thrust_to_command``);
- :func:`world_to_heading` / :func:`heading_to_world`: a horizontal world vector in the
  yaw-rotated frame (forward, left), where pitch tilts along forward and roll along left.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from cf_overtake.params import DEFAULT_FIRMWARE, CrazyflieParams, FirmwareParams

__all__ = [
    "ControlMode",
    "AttitudeCommand",
    "MAX_TILT_RAD",
    "MAX_YAW_RATE_RADPS",
    "action_to_rpm",
    "rpm_to_action",
    "rpm_per_action_unit",
    "thrust_to_motor_command",
    "motor_command_to_thrust",
    "world_to_heading",
    "heading_to_world",
    "action_to_attitude",
    "attitude_to_action",
    "check_action",
    "setpoint_steps_deg",
]

MAX_TILT_RAD = math.radians(30.0)
"""Roll / pitch setpoint at |a| = 1 (rad)."""

MAX_YAW_RATE_RADPS = math.radians(200.0)
"""Yaw-rate setpoint at |a| = 1 (rad/s): the firmware's limit."""


class ControlMode(StrEnum):
    """What the four action components command."""

    ROTOR_SPEEDS = "rotor_speeds"
    ATTITUDE = "attitude"


@dataclass(frozen=True)
class AttitudeCommand:
    """One ``send_setpoint``-like command, SI units, right-hand body frame (FLU).

    :param roll_rad: roll setpoint (rad).
    :param pitch_rad: pitch setpoint (rad).
    :param yaw_rate_radps: yaw-rate setpoint (rad/s).
    :param thrust_n: collective thrust (N).
    """

    roll_rad: float
    pitch_rad: float
    yaw_rate_radps: float
    thrust_n: float


_ACTION_TOLERANCE = 1.0 + 1e-6


def _finite(name: str, values: np.ndarray) -> np.ndarray:
    # The sum of floats is finite iff every one is (inf - inf is NaN): one cheap test.
    if not math.isfinite(sum(values.ravel().tolist())):
        raise ValueError(f"{name} must be finite, got {values!r}")
    return values


def check_action(action: np.ndarray) -> np.ndarray:
    """A float64 copy (4,) of ``action`` if it lies in Box(-1, 1, (4,)), else ``ValueError``.

    A tolerance of 1e-6 absorbs float32 rounding; the result is clipped to [-1, 1].
    """
    a = np.array(action, dtype=np.float64)
    if a.shape == (4,):
        x0, x1, x2, x3 = a.tolist()
        # Scalar comparisons: ~10x faster than NumPy reductions on 4 numbers; NaN fails them.
        if -1.0 <= x0 <= 1.0 and -1.0 <= x1 <= 1.0 and -1.0 <= x2 <= 1.0 and -1.0 <= x3 <= 1.0:
            return a
        if all(-_ACTION_TOLERANCE <= x <= _ACTION_TOLERANCE for x in (x0, x1, x2, x3)):
            return np.clip(a, -1.0, 1.0)
    else:
        raise ValueError(f"action must have shape (4,), got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"action contains NaN or inf: {a!r}; actions must be finite in [-1, 1]")
    raise ValueError(
        f"action {a!r} is outside the action space Box(-1, 1, (4,)); clip or rescale it"
    )


def action_to_rpm(action: np.ndarray, params: CrazyflieParams) -> np.ndarray:
    """Rotor speeds Omega_i = (a_i + 1) / 2 * U_max (RPM) (4,)."""
    a = _finite("rotor-speed action", np.asarray(action, dtype=np.float64))
    return (a + 1.0) * rpm_per_action_unit(params)


def rpm_to_action(rpm: np.ndarray, params: CrazyflieParams) -> np.ndarray:
    """The inverse of :func:`action_to_rpm`: a_i = 2 Omega_i / U_max - 1 (float32, 4)."""
    omega = _finite("rotor speeds", np.asarray(rpm, dtype=np.float64))
    return (2.0 * omega / params.rpm_max - 1.0).astype(np.float32)


def rpm_per_action_unit(params: CrazyflieParams) -> float:
    """Rotor speed per unit of the rotor-speed action, U_max / 2 (RPM): turns an action
    difference (e.g. an RMS action error) into RPM."""
    return 0.5 * params.rpm_max


def thrust_to_motor_command(thrust_n: float, firmware: FirmwareParams = DEFAULT_FIRMWARE) -> float:
    """The firmware's per-motor thrust command (-, float, not rounded or clipped) that
    makes a collective thrust (N): cmd = T / (4 motor_thrust_max_n) * thrust_cmd_max.

    The legacy power distribution gives each motor the collective command plus its share
    of the attitude outputs, and the motor driver makes ``cmd / thrust_cmd_max *
    motor_thrust_max_n`` newtons per motor (docs/crazyflie.md §4).
    """
    return thrust_n * firmware.thrust_cmd_max / (4.0 * firmware.motor_thrust_max_n)


def motor_command_to_thrust(
    command: float | np.ndarray, firmware: FirmwareParams = DEFAULT_FIRMWARE
) -> float | np.ndarray:
    """The inverse of :func:`thrust_to_motor_command`: the collective thrust (N) of four
    motors at ``command``; per motor, divide by 4 (no dead band or clipping here)."""
    return 4.0 * firmware.motor_thrust_max_n * command / firmware.thrust_cmd_max


def world_to_heading(x_world: float, y_world: float, yaw_rad: float) -> tuple[float, float]:
    """A horizontal world vector in the yaw-rotated frame: (forward, left).

    Pitch (positive nose down) tilts the thrust towards +forward and roll (positive
    right side down) towards -left, so a horizontal acceleration a maps to pitch ~
    forward(a) / g and roll ~ -left(a) / g.
    """
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return c * x_world + s * y_world, -s * x_world + c * y_world


def heading_to_world(forward: float, left: float, yaw_rad: float) -> tuple[float, float]:
    """The inverse of :func:`world_to_heading`: (x, y) in the world frame."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return c * forward - s * left, s * forward + c * left


def action_to_attitude(action: np.ndarray, params: CrazyflieParams) -> AttitudeCommand:
    """The attitude command of a normalised action (see the module table)."""
    a = _finite("attitude action", np.asarray(action, dtype=np.float64))
    if a.shape != (4,):
        raise ValueError(f"attitude action must have shape (4,), got {a.shape}")
    return AttitudeCommand(
        roll_rad=float(a[0]) * MAX_TILT_RAD,
        pitch_rad=float(a[1]) * MAX_TILT_RAD,
        yaw_rate_radps=float(a[2]) * MAX_YAW_RATE_RADPS,
        thrust_n=(float(a[3]) + 1.0) * 0.5 * params.thrust_max_n,
    )


def attitude_to_action(command: AttitudeCommand, params: CrazyflieParams) -> np.ndarray:
    """The normalised action of an attitude command (float32, 4); not clipped."""
    a = np.array(
        [
            command.roll_rad / MAX_TILT_RAD,
            command.pitch_rad / MAX_TILT_RAD,
            command.yaw_rate_radps / MAX_YAW_RATE_RADPS,
            2.0 * command.thrust_n / params.thrust_max_n - 1.0,
        ]
    )
    return _finite("attitude command", a).astype(np.float32)


def setpoint_steps_deg(roll_pitch_deg: np.ndarray) -> tuple[float, float]:
    """How much roll and pitch setpoints change per control step: the RMS over both
    angles and all steps, and the largest change (deg). Steps with a non-finite
    setpoint are left out; (NaN, NaN) when none remains.

    :param roll_pitch_deg: the setpoints in the order sent (T, 2) (deg).
    """
    steps = np.diff(np.asarray(roll_pitch_deg, dtype=float), axis=0)
    steps = steps[np.all(np.isfinite(steps), axis=1)]
    if not steps.size:
        return math.nan, math.nan
    return float(np.sqrt(np.mean(steps**2))), float(np.abs(steps).max())
