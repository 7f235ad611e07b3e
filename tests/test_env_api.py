"""CfOvertake-v0 meets the Gymnasium and SB3 API contracts and rejects bad input clearly."""

from __future__ import annotations

import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest

import cf_overtake  # noqa: F401  (registers CfOvertake-v0)
from cf_overtake.envs import ENV_ID, CfOvertakeEnv, register_envs
from cf_overtake.envs.core_episode import INFO_KEYS
from cf_overtake.envs.observation import OBS_SIZE
from cf_overtake.envs.rendering import write_episode_video
from cf_overtake.envs.rewards import REWARD_KEYS


@pytest.mark.parametrize("control", ["rotor_speeds", "attitude"])
def test_gymnasium_check_env_passes_with_render_check(control: str) -> None:
    from gymnasium.utils.env_checker import check_env
    from gymnasium.utils.passive_env_checker import env_render_passive_checker

    env = gym.make(ENV_ID, control=control, render_mode="rgb_array")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any checker warning is a failure
        # The render check would open a "human" window (tests/test_rendering_human.py
        # checks that mode under a virtual display); rgb_array is checked here.
        check_env(env.unwrapped, skip_render_check=True)
        env_render_passive_checker(env.unwrapped)
    env.close()


def test_sb3_check_env_passes() -> None:
    from stable_baselines3.common.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(CfOvertakeEnv(), warn=True)


def test_registration_is_idempotent_and_sets_the_time_limit() -> None:
    register_envs()
    register_envs()
    env = gym.make(ENV_ID)
    assert env.spec is not None and env.spec.max_episode_steps == 500
    assert isinstance(env.unwrapped, CfOvertakeEnv)
    env.close()


def test_module_prefixed_id_works_without_prior_import() -> None:
    code = (
        "import gymnasium as gym; env = gym.make('cf_overtake:CfOvertake-v0'); "
        "obs, _ = env.reset(seed=0); print(obs.shape)"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    )
    assert result.stdout.strip() == f"({OBS_SIZE},)"


def _rollout(seed: int, **kwargs) -> tuple[list[np.ndarray], list[float]]:
    env = gym.make(ENV_ID, **kwargs)
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    observations, rewards = [obs], []
    for _ in range(40):
        obs, reward, terminated, truncated, _ = env.step(env.action_space.sample() * 0.05)
        observations.append(obs)
        rewards.append(reward)
        if terminated or truncated:
            break
    env.close()
    return observations, rewards


def test_same_seed_gives_identical_trajectories() -> None:
    realism = dict(
        scenario="random",
        obs_noise_std=0.01,
        randomize={"mass": 0.1, "ct": 0.05},
        start_jitter_m=0.05,
        action_delay_steps=1,
        observation_delay_steps=1,
    )
    obs_a, rew_a = _rollout(7, **realism)
    obs_b, rew_b = _rollout(7, **realism)
    obs_c, _ = _rollout(8, **realism)
    assert len(obs_a) == len(obs_b)
    for a, b in zip(obs_a, obs_b, strict=True):
        np.testing.assert_array_equal(a, b)
    assert rew_a == rew_b
    assert not np.array_equal(obs_a[0], obs_c[0])


def test_info_carries_truth_and_reward_terms_that_sum_to_the_reward() -> None:
    env = CfOvertakeEnv(scenario="overtake")
    _, info = env.reset(seed=0)
    assert set(info) >= set(INFO_KEYS)
    rng = np.random.default_rng(0)
    for _ in range(30):
        action = np.clip(env.hover_action + rng.normal(0, 0.02, 4), -1, 1)
        _, reward, terminated, _, info = env.step(action)
        assert set(INFO_KEYS) | set(REWARD_KEYS) <= set(info)
        assert reward == pytest.approx(sum(info[k] for k in REWARD_KEYS), abs=1e-12)
        assert info["ego_state"].shape == (13,)
        assert info["separation_m"] == pytest.approx(
            np.linalg.norm(info["ego_state"][:3] - info["obstacle_pos"])
        )
        if terminated:
            break
    assert env.time_s == pytest.approx(info["time_s"])
    pos, vel = env.scenario.obstacle_state(env.time_s)
    np.testing.assert_allclose(info["obstacle_pos"], pos)
    np.testing.assert_allclose(info["obstacle_vel"], vel)


@pytest.mark.parametrize(
    ("action", "message"),
    [
        ([np.nan, 0.0, 0.0, 0.0], "NaN or inf"),
        ([np.inf, 0.0, 0.0, 0.0], "NaN or inf"),
        ([1.5, 0.0, 0.0, 0.0], "outside the action space"),
        ([0.0, 0.0, 0.0], "shape"),
    ],
)
def test_bad_actions_raise_a_clear_error_and_leave_the_state_finite(
    action: list[float], message: str
) -> None:
    env = CfOvertakeEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        env.step(np.array(action))
    _, _, _, _, info = env.step(env.hover_action)
    assert np.all(np.isfinite(info["ego_state"]))


def test_bad_configuration_raises_a_clear_error() -> None:
    with pytest.raises(ValueError, match="overtake"):
        CfOvertakeEnv(scenario="nope")
    with pytest.raises(ValueError, match="attitude"):
        CfOvertakeEnv(control="thrust")
    with pytest.raises(ValueError, match="whole multiple"):
        CfOvertakeEnv(physics_dt_s=0.003)
    with pytest.raises(ValueError, match="rgb_array"):
        CfOvertakeEnv(render_mode="depth_array")
    with pytest.raises(ValueError, match="mass"):
        CfOvertakeEnv(randomize={"weight": 0.1})
    with pytest.raises(ValueError, match="control steps"):
        CfOvertakeEnv(action_delay_steps=-1)
    env = CfOvertakeEnv()
    with pytest.raises(ValueError, match="start_m"):
        env.reset(options={"starting_point": (0, 0, 1)})
    with pytest.raises(ValueError, match="z > 0"):
        env.reset(options={"target_m": (0.0, 0.0, -1.0)})


def test_render_returns_small_rgb_frames_and_video_is_written(tmp_path) -> None:
    env = CfOvertakeEnv(scenario="crossing", render_mode="rgb_array", width=160, height=128)
    env.reset(seed=0)
    frames = [env.render()]
    for _ in range(4):
        env.step(env.hover_action)
        frames.append(env.render())
    env.close()
    assert frames[0].shape == (128, 160, 3) and frames[0].dtype == np.uint8
    assert frames[0].std() > 5  # not a blank image
    assert not np.array_equal(frames[0], frames[-1])  # the obstacle moved
    path = write_episode_video(frames, tmp_path / "episode.mp4", fps=env.metadata["render_fps"])
    assert path.stat().st_size > 1000
    with pytest.raises(ValueError, match="no frames"):
        write_episode_video([], tmp_path / "empty.mp4")


def test_async_vector_env_runs() -> None:
    envs = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="async")
    obs, _ = envs.reset(seed=0)
    assert obs.shape == (2, OBS_SIZE)
    for _ in range(5):
        obs, reward, _, _, info = envs.step(envs.action_space.sample() * 0.0 + 0.39)
    assert reward.shape == (2,) and np.all(np.isfinite(obs))
    assert "ego_state" in info
    envs.close()


def test_benchmark_report_has_its_keys(tmp_path) -> None:
    from cf_overtake.envs.benchmark import format_table, run_env_benchmark

    report = run_env_benchmark(
        duration_s=0.1, worlds=(1, 64), ppo_worlds=16, json_path=tmp_path / "env.json"
    )
    for key in ("single_steps_per_s", "vector_steps_per_s", "real_time_factor"):
        assert report[key] > 0
    assert report["real_time_factor"] == pytest.approx(report["single_steps_per_s"] * 0.02)
    assert "steps/s" in format_table(report)
    assert (tmp_path / "env.json").stat().st_size > 0
    for backend in ("mujoco", "native"):
        assert set(report["batched_steps_per_s"][backend]["rotor_speeds"]) >= {"1", "64"}
        assert report["ppo_steps_per_s"][backend] > 0
