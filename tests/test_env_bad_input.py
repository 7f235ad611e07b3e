"""Bad env arguments and impossible episodes are clear errors; Gymnasium's RecordVideo
wrapper records an episode."""

from __future__ import annotations

import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import cf_overtake  # noqa: F401  (registers the env)
from cf_overtake.envs.cf_overtake_env import CfOvertakeEnv
from cf_overtake.params import DEFAULT_PARAMS

P = DEFAULT_PARAMS


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"collision_penalty": math.nan}, "collision_penalty"),
        ({"crash_penalty": math.inf}, "crash_penalty"),
        ({"success_bonus": "100"}, "success_bonus"),
        ({"terminate_on_success": "no"}, "terminate_on_success"),
    ],
)
def test_bad_reward_and_termination_arguments_are_refused(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        CfOvertakeEnv(**kwargs)


def test_bad_reset_options_are_value_errors_naming_them() -> None:
    env = CfOvertakeEnv()
    with pytest.raises(ValueError, match="name must be a string"):
        env.reset(options={"name": 123})
    with pytest.raises(ValueError, match="jitter_m"):
        env.reset(options={"jitter_m": -0.1})
    with pytest.raises(ValueError, match="jitter_m"):
        env.reset(options={"jitter_m": "big"})
    env.reset(options={"name": "mine"})
    assert env.unwrapped.scenario.name == "mine"


def test_a_start_inside_the_keep_out_is_refused() -> None:
    env = CfOvertakeEnv()
    gap = P.safety_radius_m - 0.01
    with pytest.raises(ValueError, match="keep-out"):
        env.reset(options={"start_m": (0.0, 0.0, 0.5), "obstacle_start_m": (gap, 0.0, 0.5)})
    _, info = env.reset(
        options={"start_m": (0.0, 0.0, 0.5), "obstacle_start_m": (gap + 0.02, 0.0, 0.5)}
    )
    assert info["separation_m"] == pytest.approx(gap + 0.02)  # just outside: accepted


def test_an_obstacle_parked_on_the_target_is_refused() -> None:
    env = CfOvertakeEnv()
    with pytest.raises(ValueError, match="cannot be reached"):
        env.reset(options={"target_m": (1.0, 1.0, 1.0), "obstacle_start_m": (1.0, 1.05, 1.0)})
    with pytest.raises(ValueError, match="cannot be reached"):  # flies there, then hovers
        env.reset(
            options={
                "target_m": (1.0, 1.0, 1.0),
                "obstacle_start_m": (0.0, 1.0, 1.0),
                "obstacle_velocity_mps": (0.1, 0.0, 0.0),
                "obstacle_duration_s": 10.0,
            }
        )


def test_the_named_scenarios_are_not_refused() -> None:
    for name in ("seed", "overtake", "crossing", "random"):
        env = CfOvertakeEnv(scenario=name, start_jitter_m=0.05)
        starts = []
        for seed in range(5):
            obs, info = env.reset(seed=seed)
            assert env.scenario.name == name and env.observation_space.contains(obs)
            assert info["separation_m"] > P.safety_radius_m  # outside the keep-out
            assert not (info["is_success"] or info["collision"] or info["floor_contact"])
            starts.append(info["ego_state"][:3])
        assert len({tuple(s) for s in starts}) == 5  # jittered (or drawn) per seed


def test_gymnasium_record_video_records_an_episode(tmp_path: Path) -> None:
    env = gym.make("CfOvertake-v0", render_mode="rgb_array", width=96, height=64,
                   max_episode_steps=15)  # fmt: skip
    env = gym.wrappers.RecordVideo(env, str(tmp_path / "videos"), episode_trigger=lambda _: True,
                                   disable_logger=True)  # fmt: skip
    env.reset(seed=0)
    hover = env.unwrapped.hover_action
    truncated = terminated = False
    while not (terminated or truncated):
        _, _, terminated, truncated, _ = env.step(hover)
    env.close()
    videos = list((tmp_path / "videos").glob("*.mp4"))
    assert len(videos) == 1 and videos[0].stat().st_size > 1000
    assert np.isfinite(hover).all()
