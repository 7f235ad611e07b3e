"""The ego drone a few control steps ahead, one model per control mode: what the safety
filter (:mod:`cf_overtake.policies.safety_filter`) judges a candidate action by.

Both predictors step a model state under a normalised action (the env's action space)
and a constant world-frame acceleration disturbance ``d`` (m/s^2, the MPC expert's
offset-free estimate), and turn a predicted state back into the 13-state zeta (p world
m, q body->world, v body m/s, omega body rad/s) that a predicted observation is built
from.

:class:`RotorSpeedPredictor` (``control="rotor_speeds"``)
    the report's model, :func:`cf_overtake.dynamics.rk4_step`, on zeta itself.

:class:`AttitudePredictor` (``control="attitude"``)
    the attitude MPC's own model, :func:`cf_overtake.mpc.attitude_model.attitude_rk4_step`:
    z = (p, v world, roll, pitch, yaw), the onboard attitude loop read as a first-order
    lag with the firmware's time constant 1 / kp (0.167 s), collective thrust along the
    body z axis. Chosen over the env's own cascade (the compiled PID emulation plus the
    rotor model, :mod:`cf_overtake.envs.attitude_controller`) because

    - it is the model the expert's disturbance estimate is fitted to (the estimate is the
      residual of this model over the last step): with that estimate the lag model
      predicts as well as the cascade. Measured against CfOvertake-v0 (attitude mode,
      one step of action delay, mass +-10 %, the shipped attitude student flying with
      the expert in the shadow, ``mixed`` seeds 800-805, 1623 predictions of 11 steps):
      position error after 11 steps (0.22 s) median 0.3 mm, 95th percentile 5.3 mm,
      largest 14.4 mm; the cascade stepped at 500 Hz on the rotor model (its PID
      integrals reset, since the filter does not see the drone's) 4.9 mm and 11.1 mm;
      without the estimate the lag model is off by 13 mm (the mass error);
    - it costs ~45 us per step, the cascade (ten PID and rotor-model substeps per
      control step in Python) ~1.5 ms: 16 ms per prediction, most of a 20 ms step;
    - it needs no controller state the filter cannot see (the PID integrals, the D-term
      filter, the integrated yaw setpoint).

    ``tests/test_safety_filter.py`` pins that error (95th percentile and largest, after
    the whole prediction) against the env.

    Body rates are not a state of the lag model; a predicted state's rates are the
    Euler-angle rates of the lag under the setpoint that led to it, mapped to the body
    frame (ZYX kinematics), continuous with the drone's (its rates do not jump with a
    new setpoint).
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from cf_overtake import quaternion as quat
from cf_overtake.dynamics import POS, QUAT, rk4_step
from cf_overtake.envs.actions import (
    AttitudeCommand,
    ControlMode,
    action_to_attitude,
    action_to_rpm,
    attitude_to_action,
    rpm_to_action,
)
from cf_overtake.mpc.attitude_model import (
    ATT_EULER,
    ATT_POS,
    ATT_VEL,
    attitude_rk4_step,
    attitude_state_from_full,
    attitude_time_constant_s,
)
from cf_overtake.params import DEFAULT_FIRMWARE, CrazyflieParams, FirmwareParams

__all__ = ["StatePredictor", "RotorSpeedPredictor", "AttitudePredictor", "predictor_for"]


class StatePredictor(Protocol):
    """One control mode's model of the ego drone, as the safety filter uses it."""

    hover_action: np.ndarray
    """The normalised action (float32, 4) that holds the nominal drone in hover."""

    def start(self, ego_state: np.ndarray) -> np.ndarray:
        """The model state of an observed zeta (13,)."""

    def step(self, x: np.ndarray, action: np.ndarray, d_mps2: np.ndarray) -> np.ndarray:
        """The model state one control step after ``x`` under ``action`` (finite, 4)
        and the disturbance ``d_mps2`` (3,) (m/s^2)."""

    def position(self, x: np.ndarray) -> np.ndarray:
        """World position (3,) (m)."""

    def body_velocity_and_rates(
        self, x: np.ndarray, action: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Body-frame velocity (m/s) and body rates (rad/s) of ``x``, reached under
        ``action`` (the one applied over the step that led to it)."""

    def ego_state(self, x: np.ndarray, action: np.ndarray) -> np.ndarray:
        """The zeta (13,) of ``x`` (reached under ``action``) for an observation."""

    def envelope(self, x: np.ndarray, action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The velocity (m/s) and the rates (rad/s) of ``x`` that the expert's OCP bounds
        (constraint (6)), each in the frame it bounds them in; rates empty when it bounds
        none."""


class RotorSpeedPredictor:
    """The report's rotor-speed model (:func:`cf_overtake.dynamics.rk4_step`).

    :param params: the nominal drone (m, J, Ct, Cd, U_max).
    :param dt_s: the control period (s).
    """

    def __init__(self, params: CrazyflieParams, dt_s: float) -> None:
        self._params = params
        self._step = rk4_step(params, dt_s, with_disturbance=True)
        self.hover_action = rpm_to_action(np.full(4, params.hover_rpm), params)

    def start(self, ego_state: np.ndarray) -> np.ndarray:
        """zeta itself, its quaternion normalised."""
        x = np.array(ego_state, dtype=np.float64)
        x[QUAT] = quat.normalize(x[QUAT])
        return x

    def step(self, x: np.ndarray, action: np.ndarray, d_mps2: np.ndarray) -> np.ndarray:
        """RK4 over one control step under the action's rotor speeds."""
        return np.asarray(self._step(x, action_to_rpm(action, self._params), d_mps2)).ravel()

    def position(self, x: np.ndarray) -> np.ndarray:
        """p (m)."""
        return x[POS]

    def body_velocity_and_rates(
        self, x: np.ndarray, action: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """zeta's own v and omega."""
        return x[7:10], x[10:13]

    def ego_state(self, x: np.ndarray, action: np.ndarray) -> np.ndarray:
        """zeta, quaternion normalised."""
        return self.start(x)

    def envelope(self, x: np.ndarray, action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Body velocity and body rates: the rotor-speed OCP bounds both."""
        return x[7:10], x[10:13]


class AttitudePredictor:
    """The attitude-controlled drone as the attitude MPC models it (module docstring).

    :param params: the nominal drone (mass, thrust range).
    :param dt_s: the control period (s).
    :param firmware: the onboard attitude loop's gains (the lag's time constant).
    """

    def __init__(
        self, params: CrazyflieParams, dt_s: float, firmware: FirmwareParams = DEFAULT_FIRMWARE
    ) -> None:
        self._params = params
        self._step = attitude_rk4_step(params, dt_s, firmware)
        self.tau_s = attitude_time_constant_s(firmware)
        hover = AttitudeCommand(0.0, 0.0, 0.0, params.mass_kg * params.gravity_mps2)
        self.hover_action = attitude_to_action(hover, params)

    def _setpoint(self, action: np.ndarray) -> np.ndarray:
        c = action_to_attitude(action, self._params)
        return np.array((c.roll_rad, c.pitch_rad, c.yaw_rate_radps, c.thrust_n))

    def start(self, ego_state: np.ndarray) -> np.ndarray:
        """z = (p, v world, roll, pitch, yaw) of zeta."""
        return attitude_state_from_full(np.asarray(ego_state, dtype=np.float64))

    def step(self, x: np.ndarray, action: np.ndarray, d_mps2: np.ndarray) -> np.ndarray:
        """RK4 of the lag model over one control step under the action's setpoints."""
        return np.asarray(self._step(x, self._setpoint(action), d_mps2)).ravel()

    def position(self, x: np.ndarray) -> np.ndarray:
        """p (m)."""
        return x[ATT_POS]

    def _rotation_and_rates(
        self, x: np.ndarray, action: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        roll, pitch, yaw = (float(v) for v in x[ATT_EULER])
        w = self._setpoint(action)
        roll_dot = (w[0] - roll) / self.tau_s
        pitch_dot = (w[1] - pitch) / self.tau_s
        yaw_dot = w[2]
        cr, sr = math.cos(roll), math.sin(roll)
        cp, sp = math.cos(pitch), math.sin(pitch)
        rates = np.array(
            (
                roll_dot - sp * yaw_dot,
                cr * pitch_dot + sr * cp * yaw_dot,
                -sr * pitch_dot + cr * cp * yaw_dot,
            )
        )
        q = quat.from_euler(roll, pitch, yaw)
        return q, quat.rotation_matrix(q).T @ x[ATT_VEL], rates

    def body_velocity_and_rates(
        self, x: np.ndarray, action: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """The world velocity turned into the body frame; the lag's rates (docstring)."""
        _, v_body, rates = self._rotation_and_rates(x, action)
        return v_body, rates

    def ego_state(self, x: np.ndarray, action: np.ndarray) -> np.ndarray:
        """zeta: p, the quaternion of the Euler angles, body v, body rates."""
        q, v_body, rates = self._rotation_and_rates(x, action)
        return np.concatenate((x[ATT_POS], q, v_body, rates))

    def envelope(self, x: np.ndarray, action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World velocity, no rates: the attitude OCP bounds the world velocity (soft) and
        no rate (the onboard loop turns the drone at up to ~2 rad/s in flights that reach
        the target: checking the rotor model's rate envelope here fired on 4 % of the
        attitude student's steps, none of them a danger)."""
        return x[ATT_VEL], _NO_RATES


_NO_RATES = np.empty(0)
_NO_RATES.flags.writeable = False


def predictor_for(
    control: ControlMode | str,
    params: CrazyflieParams,
    dt_s: float,
    firmware: FirmwareParams = DEFAULT_FIRMWARE,
) -> StatePredictor:
    """The predictor of a control mode.

    :raises ValueError: an unknown control mode (the known ones listed).
    """
    try:
        mode = ControlMode(control)
    except ValueError:
        raise ValueError(
            f"unknown control mode {control!r}; choose from {[m.value for m in ControlMode]}"
        ) from None
    match mode:
        case ControlMode.ROTOR_SPEEDS:
            return RotorSpeedPredictor(params, dt_s)
        case ControlMode.ATTITUDE:
            return AttitudePredictor(params, dt_s, firmware)
        case _:  # pragma: no cover - every ControlMode is matched above
            raise ValueError(f"no predictor for control mode {mode!r}")
