"""The drone as its onboard attitude controller presents it: the model of the MPC for
the ``attitude`` control mode (``send_setpoint`` on the real Crazyflie).

A rotor-speed plan cannot be flown through an attitude controller: the plan rotates the
drone in one 20 ms step (it has the rotor torques at its disposal), the onboard PID
needs ~0.15 s to follow a new attitude, and the loop that results is unstable (measured
in CfOvertake-v0: every seed episode left the bounds). This model puts that lag in the
plan instead.

State z = (p world (m), v world (m/s), roll, pitch, yaw (rad)) in R^9; control
w = (roll setpoint (rad), pitch setpoint (rad), yaw-rate setpoint (rad/s), collective
thrust (N)):

    p_dot = v
    v_dot = R(roll, pitch, yaw) e_z T / m - g e_z (+ d)
    roll_dot = (roll_sp - roll) / tau,  pitch_dot = (pitch_sp - pitch) / tau
    yaw_dot = yaw_rate_sp

tau = 1 / kp of the firmware's attitude loop (its rate loop is ~10x faster), a
first-order reading of the cascade that a test checks against the simulated PID.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from cf_overtake import quaternion as quat
from cf_overtake.dynamics import POS, QUAT, VEL
from cf_overtake.params import DEFAULT_FIRMWARE, CrazyflieParams, FirmwareParams

__all__ = [
    "ATT_NX",
    "ATT_NU",
    "ATT_POS",
    "ATT_VEL",
    "ATT_EULER",
    "attitude_time_constant_s",
    "attitude_state_derivative",
    "attitude_rk4_step",
    "attitude_state_from_full",
]

ATT_NX = 9
ATT_NU = 4
ATT_POS = slice(0, 3)
ATT_VEL = slice(3, 6)
ATT_EULER = slice(6, 9)


def attitude_time_constant_s(firmware: FirmwareParams = DEFAULT_FIRMWARE) -> float:
    """Time constant of the attitude loop, 1 / kp (kp in 1/s on degrees) (s)."""
    return 1.0 / firmware.attitude_kp[0]


def _euler_rotation(roll: ca.SX, pitch: ca.SX, yaw: ca.SX) -> ca.SX:
    """R = Rz(yaw) Ry(pitch) Rx(roll), the convention of :func:`quaternion.from_euler`."""
    cr, sr = ca.cos(roll), ca.sin(roll)
    cp, sp = ca.cos(pitch), ca.sin(pitch)
    cy, sy = ca.cos(yaw), ca.sin(yaw)
    return ca.vertcat(
        ca.horzcat(cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr),
        ca.horzcat(sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr),
        ca.horzcat(-sp, cp * sr, cp * cr),
    )


def attitude_state_derivative(
    z: ca.SX, w: ca.SX, d: ca.SX, params: CrazyflieParams, tau_s: float
) -> ca.SX:
    """z_dot of the module's model (9,)."""
    roll, pitch, yaw = z[6], z[7], z[8]
    thrust_world = _euler_rotation(roll, pitch, yaw) @ ca.vertcat(0, 0, w[3] / params.mass_kg)
    v_dot = thrust_world - ca.vertcat(0, 0, params.gravity_mps2) + d
    return ca.vertcat(z[3:6], v_dot, (w[0] - roll) / tau_s, (w[1] - pitch) / tau_s, w[2])


def attitude_rk4_step(
    params: CrazyflieParams,
    dt_s: float,
    firmware: FirmwareParams = DEFAULT_FIRMWARE,
) -> ca.Function:
    """RK4 step ``F(z, w, d) -> z(t + dt_s)`` of the attitude-controlled drone."""
    if not (dt_s > 0 and math.isfinite(dt_s)):
        raise ValueError(f"dt_s must be a positive time step in seconds, got {dt_s!r}")
    tau = attitude_time_constant_s(firmware)
    z, w, d = ca.SX.sym("z", ATT_NX), ca.SX.sym("w", ATT_NU), ca.SX.sym("d", 3)
    zs = ca.SX.sym("zs", ATT_NX)
    f = ca.Function("f_att", [zs, w, d], [attitude_state_derivative(zs, w, d, params, tau)])
    k1 = f(z, w, d)
    k2 = f(z + dt_s / 2 * k1, w, d)
    k3 = f(z + dt_s / 2 * k2, w, d)
    k4 = f(z + dt_s * k3, w, d)
    z_next = z + dt_s / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("F_att", [z, w, d], [z_next], ["z", "w", "d"], ["z_next"])


def attitude_state_from_full(state: np.ndarray) -> np.ndarray:
    """z (9,) from the 13-state zeta (p, q, body v, omega)."""
    q = quat.normalize(state[QUAT])
    return np.concatenate([state[POS], quat.rotate(q, state[VEL]), quat.to_euler(q)])
