"""Host-side controllers of the flight that are not the policy.

- :class:`HoverController`: a position PID that flies take-off, the hand-over hover and
  landing with attitude setpoints, the same way on the radio and in the simulator.
- :func:`predict_attitude_command`: how a rotor-speed control (RPM) becomes an attitude
  setpoint: predict one step with the model (:func:`cf_overtake.dynamics.rk4_step`) and
  read the attitude (led by the predicted rates over the onboard loop's gain), the yaw
  rate and the collective thrust.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from cf_overtake import quaternion as quat
from cf_overtake.dynamics import QUAT, RATE, VEL
from cf_overtake.envs.actions import AttitudeCommand, world_to_heading
from cf_overtake.params import DEFAULT_FIRMWARE, DEFAULT_PARAMS, CrazyflieParams, FirmwareParams

__all__ = ["HoverController", "predict_attitude_command", "plan_attitude_command", "level_hover"]


def level_hover(thrust_n: float) -> AttitudeCommand:
    """Level attitude, no yaw rate, the given thrust (N): what a stale estimate gets."""
    return AttitudeCommand(0.0, 0.0, 0.0, thrust_n)


@dataclass
class HoverController:
    """Position PID -> attitude command, for take-off, hover and landing.

    Acceleration wanted: ``a = a_ref + kp (p_ref - p) + kd (v_ref - v) + ki int(p_ref - p)``
    (world frame, m/s^2), clipped; thrust and tilt then follow from ``m (a + g e_z)``.

    :param params: mass and gravity.
    :param kp_per_s2: position gain (1/s^2), horizontal and vertical.
    :param kd_per_s: velocity gain (1/s).
    :param ki_per_s3: integral gain (1/s^3); horizontally it absorbs a tilt bias;
        vertically 0: the thrust observer below learns the thrust error (an integral
        wound up in the climb fought it for seconds).
    :param max_tilt_rad: tilt limit (rad).
    :param max_accel_mps2: limit on each component of the wanted acceleration (m/s^2).
    :param yaw_gain_per_s: yaw-rate command per rad of yaw error (1/s); yaw held at 0.
    :param integral_limit_m_s: limit of each integral component (m s).
    :param thrust_observer_gain: gain L of the vertical disturbance observer (-, per
        tick); its time constant is dt / L (0.02 / 0.05 = 0.4 s).
    :param airborne_m: the observer learns only this far above the first height it
        saw (m): on the floor the ground carries what the thrust does not.

    **Hover thrust.** A drone heavier than ``params`` (a deck, a bigger battery) or
    with weaker motors needs more thrust than the model's weight; the integral alone
    learns it slowly (its pole with these gains is at ~0.3 rad/s, and with the old
    0.3 m s limit a 10 % heavier drone hovered 8.5 cm low for ever). An observer
    learns it in flight instead: it predicts the vertical velocity one tick ahead from
    the thrust sent, ``vz + dt (T cos(tilt) / m - g + d)``, and moves the unknown
    vertical acceleration ``d`` by ``L (vz_measured - vz_predicted) / dt``. The
    command then asks for ``m (g + a - d)``; :meth:`hover_thrust_n` = ``m (g - d)``.
    """

    params: CrazyflieParams = DEFAULT_PARAMS
    kp_per_s2: tuple[float, float, float] = (4.0, 4.0, 6.0)
    kd_per_s: tuple[float, float, float] = (3.0, 3.0, 4.0)
    ki_per_s3: tuple[float, float, float] = (0.5, 0.5, 0.0)
    max_tilt_rad: float = math.radians(15.0)
    max_accel_mps2: float = 3.0
    yaw_gain_per_s: float = 1.0
    integral_limit_m_s: float = 0.3
    thrust_observer_gain: float = 0.05
    airborne_m: float = 0.03

    def __post_init__(self) -> None:
        self._integral = np.zeros(3)
        self._disturbance_mps2 = 0.0
        self._floor_z: float | None = None
        self._previous: tuple[float, float] | None = None  # (vz m/s, T cos / m m/s^2)

    def reset(self) -> None:
        """Forget the integral (the learnt hover thrust stays: it is the drone's)."""
        self._integral = np.zeros(3)
        self._previous = None

    def _observe(
        self, state: np.ndarray, rotation: np.ndarray, velocity_world: np.ndarray, dt_s: float
    ) -> None:
        z, vz = float(state[2]), float(velocity_world[2])
        if self._floor_z is None:
            self._floor_z = z
        if self._previous is not None and z > self._floor_z + self.airborne_m:
            vz_before, accel_before = self._previous
            g = self.params.gravity_mps2
            predicted = vz_before + dt_s * (accel_before - g + self._disturbance_mps2)
            self._disturbance_mps2 += self.thrust_observer_gain * (vz - predicted) / dt_s
            self._disturbance_mps2 = float(np.clip(self._disturbance_mps2, -0.4 * g, 0.4 * g))
        self._pending_vz = vz
        self._tilt_cos = float(rotation[2, 2])

    def hover_thrust_n(self) -> float:
        """The thrust (N) that holds this drone level in a hover, as the observer (and
        the integral) learnt it: m (g - d + ki_z int_z); the model's weight before any
        flight."""
        g = self.params.gravity_mps2
        learnt = self.ki_per_s3[2] * float(self._integral[2]) - self._disturbance_mps2
        return self.params.mass_kg * (g + learnt)

    def command(
        self,
        state: np.ndarray,
        position_ref_m: np.ndarray,
        velocity_ref_mps: np.ndarray | None = None,
        dt_s: float = 0.02,
        accel_ref_mps2: np.ndarray | None = None,
    ) -> AttitudeCommand:
        """The attitude command that drives state (13,) towards the reference (m, m/s, m/s^2)."""
        q = state[QUAT]
        rotation = quat.rotation_matrix(q)
        velocity_world = rotation @ state[VEL]
        error = np.asarray(position_ref_m, dtype=float) - state[:3]
        v_ref = np.zeros(3) if velocity_ref_mps is None else np.asarray(velocity_ref_mps)
        self._observe(state, rotation, velocity_world, dt_s)
        lim = self.integral_limit_m_s
        self._integral = np.clip(self._integral + error * dt_s, -lim, lim)
        accel = (
            (np.zeros(3) if accel_ref_mps2 is None else np.asarray(accel_ref_mps2))
            + np.asarray(self.kp_per_s2) * error
            + np.asarray(self.kd_per_s) * (v_ref - velocity_world)
            + np.asarray(self.ki_per_s3) * self._integral
        )
        accel = np.clip(accel, -self.max_accel_mps2, self.max_accel_mps2)
        g = self.params.gravity_mps2
        accel[2] = max(accel[2], -0.7 * g)  # never ask for free fall
        yaw = float(quat.to_euler(q)[2])
        ax_heading, ay_heading = world_to_heading(accel[0], accel[1], yaw)
        vertical = g + accel[2]
        # Body z in world for R = Rz Ry Rx: (sin(pitch) cos(roll), -sin(roll), cos cos).
        pitch = math.atan2(ax_heading, vertical)
        roll = math.atan2(-ay_heading * math.cos(pitch), vertical)
        tilt = self.max_tilt_rad
        pitch, roll = float(np.clip(pitch, -tilt, tilt)), float(np.clip(roll, -tilt, tilt))
        vertical -= self._disturbance_mps2
        thrust = self.params.mass_kg * vertical / (math.cos(roll) * math.cos(pitch))
        self._previous = (self._pending_vz, thrust * self._tilt_cos / self.params.mass_kg)
        return AttitudeCommand(roll, pitch, -self.yaw_gain_per_s * yaw, thrust)


def _euler_rates(roll: float, pitch: float, rates: np.ndarray) -> np.ndarray:
    """Z-Y-X Euler angle rates (roll, pitch, yaw)_dot of body rates (p, q, r) (rad/s)."""
    p, q, r = (float(v) for v in rates)
    sr, cr = math.sin(roll), math.cos(roll)
    return np.array(
        [
            p + (q * sr + r * cr) * math.tan(pitch),
            q * cr - r * sr,
            (q * sr + r * cr) / math.cos(pitch),
        ]
    )


def predict_attitude_command(
    state: np.ndarray,
    rotor_speeds_rpm: np.ndarray,
    step: ca.Function,
    params: CrazyflieParams = DEFAULT_PARAMS,
    firmware: FirmwareParams = DEFAULT_FIRMWARE,
) -> AttitudeCommand:
    """The attitude setpoint of a rotor-speed control: one model step ahead.

    The model predicts the state after one step under the rotor speeds; its attitude,
    rates and the rotors' collective thrust give the setpoint. The onboard attitude
    loop turns an angle error into a rate setpoint, ``rate_sp = kp (angle_sp - angle)``
    (firmware ``attitude_pid_controller.c``, kp = ``attitude_kp`` in 1/s), so the
    angle setpoint that makes the drone turn at the predicted Euler rate is
    ``angle_next + rate_next / kp``: without that lead the setpoint is only where the
    drone already nearly is, and the attitude lags the plan by the loop's 1/kp.

    :param state: current estimate (13,).
    :param rotor_speeds_rpm: Omega_1..4 (RPM), held over the step.
    :param step: ``F(zeta, u) -> zeta_next``, e.g. ``dynamics.rk4_step(params, dt_s)``.
    :returns: roll, pitch setpoints (rad), the predicted Euler yaw rate (rad/s) and the
        rotors' collective thrust Ct sum(Omega^2) (N).
    """
    u = np.clip(np.asarray(rotor_speeds_rpm, dtype=float), 0.0, params.rpm_max)
    predicted = np.asarray(step(np.asarray(state, dtype=float), u)).ravel()
    roll, pitch, _ = quat.to_euler(quat.normalize(predicted[QUAT]))
    euler_rates = _euler_rates(roll, pitch, predicted[RATE])
    kp_roll, kp_pitch, _ = firmware.attitude_kp
    thrust = params.ct_n_per_rpm2 * float(np.sum(u**2))
    return AttitudeCommand(
        float(roll + euler_rates[0] / kp_roll),
        float(pitch + euler_rates[1] / kp_pitch),
        float(euler_rates[2]),
        thrust,
    )


def plan_attitude_command(
    plan_states: np.ndarray,
    plan_controls_rpm: np.ndarray,
    start: int = 0,
    lookahead: int = 4,
    params: CrazyflieParams = DEFAULT_PARAMS,
) -> AttitudeCommand | None:
    """The setpoint of a plan: its attitude ``lookahead`` stages after ``start``.

    The onboard PID reaches an attitude setpoint with a lag (the attitude loop's
    1 / kp = 0.17 s) and the setpoint arrives a link latency late, so the plan's
    attitude a few stages ahead is the one to ask for now; the yaw rate is the plan's
    Euler yaw rate there and the thrust the mean collective thrust Ct sum(Omega^2) of
    the controls in between.

    :param plan_states: predicted states (N+1, 13), stage 0 = the plan's start.
    :param plan_controls_rpm: predicted rotor speeds (N, 4) (RPM).
    :param start: the stage that is "now" (> 0 for an older plan, after an overrun).
    :param lookahead: stages ahead of start (-); 4 = 80 ms at 50 Hz.
    :returns: the command, or None if the plan has no control left at ``start``.
    """
    states = np.asarray(plan_states, dtype=float)
    controls = np.asarray(plan_controls_rpm, dtype=float)
    if not 0 <= start < len(controls):
        return None
    k = min(start + max(lookahead, 1), len(states) - 1)
    roll, pitch, _ = quat.to_euler(quat.normalize(states[k][QUAT]))
    yaw_rate = _euler_rates(roll, pitch, states[k][RATE])[2]
    u = np.clip(controls[start : max(k, start + 1)], 0.0, params.rpm_max)
    thrust = params.ct_n_per_rpm2 * float(np.mean(np.sum(u**2, axis=1)))
    return AttitudeCommand(float(roll), float(pitch), float(yaw_rate), thrust)
