"""The attitude-controlled drone model of the MPC against the env's onboard-like PID."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

import cf_overtake  # noqa: F401
from cf_overtake import quaternion as quat
from cf_overtake.envs.actions import AttitudeCommand, attitude_to_action
from cf_overtake.mpc.attitude_model import (
    attitude_rk4_step,
    attitude_state_from_full,
    attitude_time_constant_s,
)
from cf_overtake.params import DEFAULT_PARAMS as P


def test_hover_is_an_equilibrium_of_the_attitude_model() -> None:
    F = attitude_rk4_step(P, 0.02)
    z = np.r_[0.2, -0.1, 0.5, np.zeros(6)]
    z_next = np.asarray(F(z, [0, 0, 0, P.weight_n], np.zeros(3))).ravel()
    np.testing.assert_allclose(z_next, z, atol=1e-12)


def test_tilt_accelerates_the_right_way() -> None:
    """Positive pitch (nose down) accelerates along +x, positive roll along -y."""
    F = attitude_rk4_step(P, 0.02)
    z = np.r_[np.zeros(6), 0.1, 0.1, 0.0]
    w = [0.1, 0.1, 0.0, P.weight_n / np.cos(0.1) ** 2]
    v = np.asarray(F(z, w, np.zeros(3))).ravel()[3:6]
    assert v[0] > 0 and v[1] < 0 and abs(v[2]) < 1e-3


def test_attitude_step_response_matches_the_simulated_pid() -> None:
    """The first-order reading tau = 1/kp follows the env's cascaded PID within 0.02 rad
    over a 0.1 rad roll and pitch step."""
    env = gym.make("CfOvertake-v0", control="attitude")
    env.reset(seed=0)
    cmd = AttitudeCommand(0.1, -0.1, 0.0, P.weight_n / (np.cos(0.1) ** 2))
    action = attitude_to_action(cmd, P)
    F = attitude_rk4_step(P, 0.02)
    z = np.r_[0.0, 0.0, 0.5, np.zeros(6)]
    w = [cmd.roll_rad, cmd.pitch_rad, 0.0, cmd.thrust_n]
    for _ in range(25):
        *_, info = env.step(action)
        z = np.asarray(F(z, w, np.zeros(3))).ravel()
        measured = quat.to_euler(info["ego_state"][3:7])
        np.testing.assert_allclose(z[6:8], measured[:2], atol=0.02)
    assert 0.1 < attitude_time_constant_s() < 0.2


def test_state_conversion_from_the_full_state() -> None:
    x = np.zeros(13)
    x[3:7] = quat.from_euler(0.1, -0.2, 0.3)
    x[7:10] = [0.2, 0.0, 0.0]
    z = attitude_state_from_full(x)
    np.testing.assert_allclose(z[6:9], [0.1, -0.2, 0.3], atol=1e-12)
    np.testing.assert_allclose(z[3:6], quat.rotate(x[3:7], x[7:10]))
