"""How CfOvertake-v0 episodes end, and what the realism options and control modes do."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cf_overtake import quaternion as quat
from cf_overtake.envs.actions import AttitudeCommand, attitude_to_action, rpm_to_action
from cf_overtake.envs.cf_overtake_env import CfOvertakeEnv
from cf_overtake.envs.observation import OBS_PREV_ACTION, build_observation
from cf_overtake.params import DEFAULT_PARAMS

P = DEFAULT_PARAMS
FAR_OBSTACLE = {"obstacle_start_m": (-1.0, -1.0, 1.0)}


def _run(env: CfOvertakeEnv, action: np.ndarray, steps: int = 200) -> tuple[int, bool, dict]:
    for k in range(1, steps + 1):
        _, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            return k, terminated, info
    return steps, False, info


def test_an_obstacle_flying_into_the_ego_is_a_collision() -> None:
    env = CfOvertakeEnv()
    start = (0.0, 0.0, 0.5)
    env.reset(
        seed=0,
        options={
            "start_m": start,
            "obstacle_start_m": (0.4, 0.0, 0.5),
            "obstacle_velocity_mps": (-0.5, 0.0, 0.0),
            "obstacle_duration_s": 2.0,
        },
    )
    k, terminated, info = _run(env, env.hover_action)
    assert terminated and info["collision"]
    assert info["separation_m"] < P.safety_radius_m
    assert k * 0.02 == pytest.approx((0.4 - P.safety_radius_m) / 0.5, abs=0.021)
    assert info["reward_collision"] == -100.0


def test_leaving_the_position_bounds_ends_the_episode() -> None:
    env = CfOvertakeEnv()
    env.reset(seed=0, options={"start_m": (0.0, 0.0, 1.45), **FAR_OBSTACLE})
    k, terminated, info = _run(env, np.ones(4, dtype=np.float32))
    assert terminated and info["out_of_bounds"] and not info["collision"]
    assert info["ego_state"][2] > P.position_bound_m and k < 10
    assert info["reward_crash"] == -100.0


def test_touching_the_floor_ends_the_episode() -> None:
    env = CfOvertakeEnv()
    env.reset(seed=0, options={"start_m": (0.0, 0.0, 0.2), **FAR_OBSTACLE})
    k, terminated, info = _run(env, -np.ones(4, dtype=np.float32))
    assert terminated and info["floor_contact"]
    assert -0.05 < info["ego_state"][2] < 0.02
    assert k * 0.02 == pytest.approx(math.sqrt(2 * 0.19 / 9.81), abs=0.03)


def test_success_needs_the_hold_and_pays_the_bonus() -> None:
    env = CfOvertakeEnv()
    env.reset(seed=0, options={"start_m": (0.97, 1.0, 1.0)})  # 3 cm from the target
    k, terminated, info = _run(env, env.hover_action)
    assert terminated and info["is_success"]
    assert k == 10  # success_hold_s = 0.2 s at 50 Hz
    assert info["reward_success"] == 100.0
    env = CfOvertakeEnv(terminate_on_success=False)
    env.reset(seed=0, options={"start_m": (0.97, 1.0, 1.0)})
    bonus, successes = 0.0, 0
    for _ in range(30):
        _, _, terminated, _, info = env.step(env.hover_action)
        assert not terminated
        bonus += info["reward_success"]
        successes += info["is_success"]
    assert bonus == 100.0 and successes == 21  # paid once, success held from step 10


def test_action_delay_applies_actions_late() -> None:
    env = CfOvertakeEnv(action_delay_steps=2)
    obs, _ = env.reset(seed=0)
    up = rpm_to_action(np.full(4, P.hover_rpm + 1000.0), P)
    rpms = []
    for k in range(4):
        obs, _, _, _, info = env.step(up if k == 0 else env.hover_action)
        rpms.append(info["rotor_rpm"][0])
        if k == 0:
            np.testing.assert_array_equal(obs[OBS_PREV_ACTION], up)  # what the agent sent
    np.testing.assert_allclose(rpms, [P.hover_rpm, P.hover_rpm, P.hover_rpm + 1000, P.hover_rpm])


def test_observation_delay_shows_old_states() -> None:
    env = CfOvertakeEnv(scenario="overtake", observation_delay_steps=2)
    env.reset(seed=0)
    up = rpm_to_action(np.full(4, P.hover_rpm + 500.0), P)
    infos, observations = [], []
    for _ in range(6):
        obs, _, _, _, info = env.step(up)
        infos.append(info)
        observations.append(obs)
    for k in range(2, 6):
        old = infos[k - 2]
        expected = build_observation(
            old["ego_state"], old["target_pos"], old["obstacle_pos"], old["obstacle_vel"], up
        )
        np.testing.assert_array_equal(observations[k], expected)


def test_observation_noise_has_the_requested_size() -> None:
    env = CfOvertakeEnv(obs_noise_std=0.01)
    env.reset(seed=0)
    errors = []
    for _ in range(50):
        obs, _, _, _, info = env.step(env.hover_action)
        errors.append(obs[0:3] - info["ego_state"][0:3])
        assert np.linalg.norm(obs[6:10]) == pytest.approx(1.0, abs=1e-5)
    assert np.std(errors) == pytest.approx(0.01, rel=0.3)


def test_attitude_mode_hovers_with_the_onboard_pid() -> None:
    env = CfOvertakeEnv(control="attitude")
    env.reset(seed=0)
    start = np.array(env.scenario.start_m)
    for _ in range(100):
        _, _, terminated, _, info = env.step(env.hover_action)
        assert not terminated
    assert np.linalg.norm(info["ego_state"][0:3] - start) < 0.01
    np.testing.assert_allclose(info["rotor_rpm"], P.hover_rpm, rtol=1e-3)


@pytest.mark.parametrize("motor_time_constant_s", [0.0, 0.03])
def test_attitude_setpoints_follow_the_right_hand_convention(motor_time_constant_s: float) -> None:
    # positive roll lowers the right side (-> -y), positive pitch lowers the nose (-> +x),
    # positive yaw rate turns counter-clockwise seen from above
    command = AttitudeCommand(math.radians(6), math.radians(-6), math.radians(60), P.weight_n)
    env = CfOvertakeEnv(control="attitude", motor_time_constant_s=motor_time_constant_s)
    env.reset(seed=0)
    for _ in range(50):  # 1 s
        _, _, terminated, _, info = env.step(attitude_to_action(command, P))
        assert not terminated
    roll, pitch, yaw = quat.to_euler(info["ego_state"][3:7])
    assert roll == pytest.approx(math.radians(6), abs=math.radians(1.5))
    assert pitch == pytest.approx(math.radians(-6), abs=math.radians(1.5))
    assert yaw == pytest.approx(math.radians(60), abs=math.radians(12))
    assert np.all(np.abs(info["ego_state"][10:13]) < 3.0)  # no oscillation


def test_attitude_mode_zero_thrust_stops_the_motors() -> None:
    env = CfOvertakeEnv(control="attitude")
    env.reset(seed=0)
    _, _, _, _, info = env.step(attitude_to_action(AttitudeCommand(0, 0, 0, 0.0), P))
    np.testing.assert_array_equal(info["rotor_rpm"], 0.0)
    assert info["ego_state"][9] == pytest.approx(-9.81 * 0.02, rel=1e-6)
