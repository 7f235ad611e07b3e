"""Every unit and sign conversion between the model and the Crazyflie's wire, in one place.

Two directions, each one tested function (plus its exact inverse for the simulator):

- **Uplink.** :func:`attitude_to_setpoint` turns an attitude command of the model
  (roll, pitch in rad, yaw rate in rad/s, collective thrust in N, right-handed body
  frame x forward, y left, z up) into the arguments of cflib's
  ``Commander.send_setpoint(roll_deg, pitch_deg, yawrate_deg_s, thrust)``.
  :func:`setpoint_to_attitude` is what the firmware makes of those arguments.
- **Downlink.** :func:`decode_state_estimate` turns one ``stateEstimateZ`` log packet
  into the model's 13-state; :func:`encode_state_estimate` is what the firmware's
  ``stabilizer.c`` (``compressState``) puts into it.

Sign conventions (cflib 0.1.34 ``crazyflie/commander.py``; firmware
``src/modules/src/crtp_commander_rpyt.c``, ``controller/controller_pid.c``,
``kalman_core/kalman_core.c``, ``stabilizer.c``):

- *roll*: right-handed about body x on both sides: no change.
- *pitch*: cflib sends ``-pitch`` on the wire; the firmware's Euler pitch is the
  "legacy CF2" one, ``state.attitude.pitch = -pitch`` (kalman_core.c, nose up
  positive), and the PID drives that legacy pitch to the wire value. The two negations
  cancel: the argument of ``send_setpoint`` is the right-handed pitch (positive = nose
  down = accelerate towards +x). We pass it unchanged and let cflib negate it.
- *yaw rate*: the firmware negates the legacy yaw-rate input (current
  ``crtp_commander_rpyt.c``: ``setpoint->attitudeRate.yaw = -values->yaw``; older
  firmware did it in ``controller_pid.c``: ``attitudeDesired.yaw -= ...``), and cflib
  does not: a right-handed (counter-clockwise from above) yaw rate r is sent as -r.
- *thrust*: :func:`thrust_to_command`, below.
- *stateEstimateZ*: position int16 mm, velocity int16 mm/s in the **world** frame,
  quaternion compressed (``quatcompress``, order x, y, z, w, body -> world, not the
  legacy convention), rates int16 mrad/s from the gyro with ``ratePitch = -gyro.y``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from cflib.crazyflie.log import LogTocElement
from cflib.utils.encoding import compress_quaternion, decompress_quaternion

from cf_overtake import quaternion as quat
from cf_overtake.envs.actions import motor_command_to_thrust, thrust_to_motor_command
from cf_overtake.params import DEFAULT_FIRMWARE, FirmwareParams

__all__ = [
    "AttitudeSetpoint",
    "STATE_ESTIMATE_GROUP",
    "STATE_ESTIMATE_VARIABLES",
    "BATTERY_VARIABLE",
    "thrust_to_command",
    "command_to_thrust",
    "attitude_to_setpoint",
    "setpoint_to_attitude",
    "encode_state_estimate",
    "decode_state_estimate",
    "log_block_size_bytes",
    "ZERO_SETPOINT",
]

STATE_ESTIMATE_GROUP = "stateEstimateZ"
STATE_ESTIMATE_VARIABLES: tuple[tuple[str, str], ...] = (
    ("stateEstimateZ.x", "int16_t"),  # mm, world
    ("stateEstimateZ.y", "int16_t"),
    ("stateEstimateZ.z", "int16_t"),
    ("stateEstimateZ.vx", "int16_t"),  # mm/s, world
    ("stateEstimateZ.vy", "int16_t"),
    ("stateEstimateZ.vz", "int16_t"),
    ("stateEstimateZ.quat", "uint32_t"),  # quatcompress(x, y, z, w)
    ("stateEstimateZ.rateRoll", "int16_t"),  # mrad/s, gyro.x
    ("stateEstimateZ.ratePitch", "int16_t"),  # mrad/s, -gyro.y
    ("stateEstimateZ.rateYaw", "int16_t"),  # mrad/s, gyro.z
)
"""The one log block of the state: (name, type), 22 bytes."""

BATTERY_VARIABLE: tuple[str, str] = ("pm.vbat", "float")
"""Battery voltage (V), logged in its own block."""

_INT16_MIN, _INT16_MAX = -32768, 32767


@dataclass(frozen=True)
class AttitudeSetpoint:
    """The arguments of ``Commander.send_setpoint``, in cflib's units and signs.

    :param roll_deg: roll angle (deg).
    :param pitch_deg: pitch angle (deg), before cflib's wire negation.
    :param yaw_rate_dps: yaw rate (deg/s), in the firmware's legacy (negated) sense.
    :param thrust: thrust command, integer 0..65535 (-).
    """

    roll_deg: float
    pitch_deg: float
    yaw_rate_dps: float
    thrust: int

    def as_args(self) -> tuple[float, float, float, int]:
        """``(roll, pitch, yawrate, thrust)`` in the order of ``send_setpoint``."""
        return (self.roll_deg, self.pitch_deg, self.yaw_rate_dps, self.thrust)


ZERO_SETPOINT = AttitudeSetpoint(0.0, 0.0, 0.0, 0)
"""The setpoint that unlocks the thrust (firmware: thrust stays locked until one 0)."""


def thrust_to_command(thrust_n: float, firmware: FirmwareParams = DEFAULT_FIRMWARE) -> int:
    """Collective thrust (N) -> the firmware's thrust command (integer, 0..thrust_cmd_clip).

    The firmware's legacy power distribution (``power_distribution_quadrotor.c``,
    ``powerDistributionLegacy``) gives each motor the command ``thrust +- roll/2 +-
    pitch/2 +- yaw``, so the collective command is shared equally by the four motors; the
    motor driver compensates the battery voltage so that one motor's thrust is
    ``cmd / 65535 * motor_thrust_max_n`` (docs/crazyflie.md §4: 0.12 N for a CF2.1 with standard
    propellers in current firmware). Hence::

        cmd = thrust_n / (4 * motor_thrust_max_n) * thrust_cmd_max

    rounded and clipped to what the firmware accepts (it clips at thrust_cmd_clip).

    :param thrust_n: collective thrust of the four rotors (N); negative counts as 0.
    :param firmware: where ``motor_thrust_max_n`` comes from (the one parameter).
    """
    if not math.isfinite(thrust_n):
        raise ValueError(f"thrust must be a finite number of newtons, got {thrust_n!r}")
    cmd = thrust_to_motor_command(thrust_n, firmware)
    return int(min(max(round(cmd), 0), firmware.thrust_cmd_clip))


def command_to_thrust(thrust_cmd: int, firmware: FirmwareParams = DEFAULT_FIRMWARE) -> float:
    """The collective thrust (N) the firmware produces for a thrust command (-).

    The inverse of :func:`thrust_to_command`, with the firmware's own rules
    (``crtp_commander_rpyt.c``): commands below thrust_cmd_min_active are 0, commands
    above thrust_cmd_clip are clipped.
    """
    cmd = int(thrust_cmd)
    if cmd < firmware.thrust_cmd_min_active:
        return 0.0
    cmd = min(cmd, firmware.thrust_cmd_clip)
    return float(motor_command_to_thrust(cmd, firmware))


def attitude_to_setpoint(
    roll_rad: float,
    pitch_rad: float,
    yaw_rate_radps: float,
    thrust_n: float,
    firmware: FirmwareParams = DEFAULT_FIRMWARE,
) -> AttitudeSetpoint:
    """The model's attitude command -> the arguments of ``Commander.send_setpoint``.

    :param roll_rad: roll, right-handed about body x (rad).
    :param pitch_rad: pitch, right-handed about body y (rad); positive = nose down.
    :param yaw_rate_radps: yaw rate, right-handed about z (rad/s); positive = CCW from above.
    :param thrust_n: collective thrust (N).
    """
    for name, value in (("roll", roll_rad), ("pitch", pitch_rad), ("yaw rate", yaw_rate_radps)):
        if not math.isfinite(value):
            raise ValueError(f"{name} must be finite, got {value!r}")
    return AttitudeSetpoint(
        roll_deg=math.degrees(roll_rad),
        pitch_deg=math.degrees(pitch_rad),  # cflib negates it on the wire: see module doc
        yaw_rate_dps=-math.degrees(yaw_rate_radps),  # the firmware negates it
        thrust=thrust_to_command(thrust_n, firmware),
    )


def setpoint_to_attitude(
    setpoint: AttitudeSetpoint, firmware: FirmwareParams = DEFAULT_FIRMWARE
) -> tuple[float, float, float, float]:
    """What the firmware does with a setpoint: (roll rad, pitch rad, yaw rate rad/s, thrust N).

    Right-handed body-frame angles and rate, the exact inverse of
    :func:`attitude_to_setpoint` (up to the thrust command's rounding and clipping).
    """
    return (
        math.radians(setpoint.roll_deg),
        math.radians(setpoint.pitch_deg),
        -math.radians(setpoint.yaw_rate_dps),
        command_to_thrust(setpoint.thrust, firmware),
    )


def _to_int16(value: float) -> int:
    # C's float -> int16_t conversion truncates; saturate instead of overflowing.
    return int(min(max(math.trunc(value), _INT16_MIN), _INT16_MAX))


def encode_state_estimate(state: np.ndarray) -> dict[str, int]:
    """The firmware's ``stateEstimateZ`` packet of a model state (for the simulator).

    :param state: (13,) model state: position (m), quaternion (w, x, y, z), **body**
        velocity (m/s), body rates (rad/s).
    :returns: log variable name -> integer value, as ``LogConfig`` delivers them.
    """
    x = np.asarray(state, dtype=float)
    if x.shape != (13,):
        raise ValueError(f"state must have shape (13,), got {x.shape}")
    q = quat.normalize(x[3:7])
    v_world = quat.rotation_matrix(q) @ x[7:10]
    w = x[10:13]
    g = STATE_ESTIMATE_GROUP
    return {
        f"{g}.x": _to_int16(x[0] * 1000.0),
        f"{g}.y": _to_int16(x[1] * 1000.0),
        f"{g}.z": _to_int16(x[2] * 1000.0),
        f"{g}.vx": _to_int16(v_world[0] * 1000.0),
        f"{g}.vy": _to_int16(v_world[1] * 1000.0),
        f"{g}.vz": _to_int16(v_world[2] * 1000.0),
        f"{g}.quat": int(compress_quaternion([q[1], q[2], q[3], q[0]])),
        f"{g}.rateRoll": _to_int16(w[0] * 1000.0),
        f"{g}.ratePitch": _to_int16(-w[1] * 1000.0),  # firmware: -gyro.y
        f"{g}.rateYaw": _to_int16(w[2] * 1000.0),
    }


def decode_state_estimate(data: Mapping[str, int]) -> np.ndarray:
    """One ``stateEstimateZ`` packet -> the model's (13,) state.

    mm -> m, world velocity mm/s -> body velocity m/s (S(q)^T v), the compressed
    quaternion through cflib's ``decompress_quaternion`` (x, y, z, w -> w, x, y, z),
    mrad/s -> rad/s with the pitch-rate sign undone.

    :param data: log variable name -> value, as ``LogConfig.data_received_cb`` gives it.
    """
    g = STATE_ESTIMATE_GROUP
    try:
        xyzw = decompress_quaternion(int(data[f"{g}.quat"]))
        q = quat.normalize(np.array([xyzw[3], xyzw[0], xyzw[1], xyzw[2]]))
        p = np.array([data[f"{g}.x"], data[f"{g}.y"], data[f"{g}.z"]], dtype=float) / 1000.0
        v_world = np.array([data[f"{g}.vx"], data[f"{g}.vy"], data[f"{g}.vz"]], dtype=float)
        rates = np.array(
            [data[f"{g}.rateRoll"], -data[f"{g}.ratePitch"], data[f"{g}.rateYaw"]], dtype=float
        )
    except KeyError as missing:
        raise ValueError(f"stateEstimateZ packet lacks {missing}; got {sorted(data)}") from None
    v_body = quat.rotation_matrix(q).T @ (v_world / 1000.0)
    return np.concatenate([p, q, v_body, rates / 1000.0])


def log_block_size_bytes(variables: tuple[tuple[str, str], ...]) -> int:
    """Payload size of a log block of (name, type) variables (bytes); at most LogConfig.MAX_LEN."""
    return sum(
        LogTocElement.get_size_from_id(LogTocElement.get_id_from_cstring(t)) for _, t in variables
    )
