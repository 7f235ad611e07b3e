"""The batched CfOvertake-v0 against the single env: world i, seeded seed + i and given
the same actions, reproduces the single env's trajectory (autoresets included)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import VectorEnv

import cf_overtake  # noqa: F401  (registers the env)
from cf_overtake.envs import attitude_native
from cf_overtake.envs.registration import ENV_ID
from cf_overtake.envs.vector_env import CfOvertakeVectorEnv

needs_compiler = pytest.mark.skipif(
    attitude_native.native_callback() is None, reason="no C compiler for the compiled controller"
)
TOL = 1e-9


def _actions(hover: np.ndarray, steps: int, num_envs: int, std: float, seed: int = 0):
    rng = np.random.default_rng(seed)
    noise = rng.normal(0.0, std, (steps, num_envs, 4))
    return np.clip(hover + noise, -1.0, 1.0).astype(np.float32)


def _compare(kwargs: dict, num_envs: int, steps: int, worlds: tuple[int, ...], std: float):
    """Run both; return how many single-env episodes ended (to check autoresets ran)."""
    venv = gym.make_vec(
        ENV_ID, num_envs=num_envs, vectorization_mode="vector_entry_point", **kwargs
    )
    assert isinstance(venv, VectorEnv)
    obs, _ = venv.reset(seed=7)
    actions = _actions(venv.unwrapped.hover_action, steps, num_envs, std)
    batched = [venv.step(a) for a in actions]
    endings = 0
    for i in worlds:
        env = gym.make(ENV_ID, **kwargs)
        o, _ = env.reset(seed=7 + i)
        np.testing.assert_allclose(o, obs[i], rtol=0, atol=TOL)
        restart = False
        for k, a in enumerate(actions):
            vo, vr, vte, vtr, vinfo = batched[k]
            if restart:  # NextStep autoreset: this step resets the world
                o, _ = env.reset()
                r, te, tr = 0.0, False, False
                restart = False
            else:
                o, r, te, tr, info = env.step(a[i])
                np.testing.assert_allclose(vinfo["ego_state"][i], info["ego_state"], atol=TOL)
                np.testing.assert_allclose(vinfo["rotor_rpm"][i], info["rotor_rpm"], atol=1e-6)
                for key in ("collision", "is_success", "out_of_bounds", "floor_contact"):
                    assert vinfo[key][i] == info[key], key
                if te or tr:
                    restart, endings = True, endings + 1
            np.testing.assert_allclose(vo[i], o, rtol=0, atol=TOL)
            assert vr[i] == pytest.approx(r, abs=TOL)
            assert (vte[i], vtr[i]) == (te, tr)
    venv.close()
    return endings


@pytest.mark.parametrize(
    "control", ["rotor_speeds", pytest.param("attitude", marks=needs_compiler)]
)
def test_each_world_reproduces_the_single_env(control: str) -> None:
    endings = _compare(
        {"control": control, "scenario": "random", "max_episode_steps": 60},
        num_envs=5,
        steps=150,
        worlds=(0, 2, 4),
        std=0.05,
    )
    assert endings >= 3  # autoresets (time limit or crash) were compared too


@needs_compiler
def test_each_world_reproduces_the_single_env_with_realism() -> None:
    kwargs = {
        "control": "attitude",
        "scenario": "overtake",
        "start_jitter_m": 0.05,
        "randomize": {"mass": 0.1, "inertia": 0.1, "ct": 0.05, "cd": 0.1},
        "motor_time_constant_s": 0.02,
        "action_delay_steps": 2,
        "observation_delay_steps": 1,
        "obs_noise_std": 0.01,
        "max_episode_steps": 40,
    }
    assert _compare(kwargs, num_envs=3, steps=90, worlds=(0, 2), std=0.1) >= 2


def test_randomised_worlds_differ_and_collisions_end_episodes() -> None:
    venv = CfOvertakeVectorEnv(4, randomize={"mass": 0.2})
    venv.reset(seed=0)
    masses = venv.batch.expand("body_mass")[:, 1]
    assert len(set(masses.tolist())) == 4
    # a world flown into the obstacle: the seed scenario's obstacle sits at (0.5, 0.5, 0.5)
    venv.batch.bind("qpos")[1, 0:3] = (0.45, 0.5, 0.5)
    _, reward, terminated, _, info = venv.step(np.tile(venv.hover_action, (4, 1)))
    assert terminated.tolist() == [False, True, False, False]
    assert info["collision"][1] and info["reward_collision"][1] == -100.0
    terms = sum(info[k] for k in info if k.startswith("reward_") and not k.startswith("_"))
    np.testing.assert_allclose(terms, reward, atol=1e-12)


def test_only_the_world_whose_shape_touches_the_floor_ends() -> None:
    # z > 0 everywhere: the centres alone decide nothing; the collision cylinder (half
    # height 5 mm) of world 1 reaches below the floor, world 2's stays 1 mm above it
    venv = CfOvertakeVectorEnv(3)
    venv.reset(seed=0)
    venv.batch.bind("qpos")[1:3, 2] = (0.004, 0.006)
    _, _, terminated, _, info = venv.step(np.tile(venv.hover_action, (3, 1)))
    assert (info["ego_state"][:, 2] > 0.0).all()
    assert info["floor_contact"].tolist() == terminated.tolist() == [False, True, False]
    assert info["reward_crash"].tolist() == [0.0, -100.0, 0.0]


def test_same_step_autoreset_returns_the_final_observation() -> None:
    venv = CfOvertakeVectorEnv(2, autoreset_mode="SameStep", max_episode_steps=3)
    first, _ = venv.reset(seed=1)
    hover = np.tile(venv.hover_action, (2, 1))
    for _ in range(2):
        _, _, _, truncated, info = venv.step(hover)
        assert not truncated.any() and "final_obs" not in info
    obs, _, terminated, truncated, info = venv.step(hover)
    assert truncated.all() and not terminated.any()
    np.testing.assert_array_equal(obs, first)  # reset at once, same start
    assert not np.array_equal(info["final_obs"], first)  # the last observation (3 steps in)


def test_bad_actions_raise() -> None:
    venv = CfOvertakeVectorEnv(2)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        venv.step(np.zeros((3, 4)))
    with pytest.raises(ValueError, match="outside the action space"):
        venv.step(np.full((2, 4), 1.5))
    with pytest.raises(ValueError, match="finite"):
        venv.step(np.full((2, 4), np.nan))
    with pytest.raises(ValueError, match="reset option"):
        venv.reset(options={"nope": 1})


@pytest.mark.slow
def test_sb3_ppo_trains_on_the_batched_env() -> None:
    import torch
    from stable_baselines3 import PPO

    torch.set_num_threads(1)
    from stable_baselines3.common.env_checker import check_env  # noqa: F401

    from cf_overtake.envs.sb3_vec_env import make_sb3_vec_env

    venv = make_sb3_vec_env(8, scenario="random", max_episode_steps=20)
    venv.seed(0)
    model = PPO("MlpPolicy", venv, n_steps=32, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=512)
    assert model.num_timesteps >= 512
    obs = venv.reset()
    action, _ = model.predict(obs, deterministic=True)
    obs, reward, done, infos = venv.step(action)
    assert obs.shape == (8, 26) and reward.shape == (8,) and len(infos) == 8
    assert all("is_success" in i for i in infos)


def test_sb3_adapter_passes_terminal_observations() -> None:
    from cf_overtake.envs.sb3_vec_env import make_sb3_vec_env

    venv = make_sb3_vec_env(3, max_episode_steps=2)
    venv.seed(5)
    venv.reset()
    hover = np.tile(venv.env.hover_action, (3, 1))
    venv.step(hover)
    _, _, done, infos = venv.step(hover)
    assert done.all()
    assert all(i["TimeLimit.truncated"] and i["terminal_observation"].shape == (26,) for i in infos)
