"""Stable-Baselines3 PPO trains on CfOvertake-v0 (a smoke test: it runs, not it learns)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

import cf_overtake  # noqa: F401  (registers CfOvertake-v0)


def test_sb3_ppo_runs_a_few_thousand_steps() -> None:
    import torch
    from stable_baselines3 import PPO

    torch.set_num_threads(1)  # 2 threads spin-wait on 2-core machines (docs/software.md §2)
    env = gym.make("CfOvertake-v0", scenario="random")
    model = PPO(
        "MlpPolicy",
        env,
        n_steps=512,
        batch_size=128,
        n_epochs=2,
        policy_kwargs={"net_arch": [32, 32]},
        seed=0,
        device="cpu",
    )
    model.learn(total_timesteps=3072)  # its wall time: scripts/benchmark.py, not a test
    assert model.num_timesteps >= 3072
    obs, _ = env.reset(seed=1)
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.contains(action.astype(np.float32))
    env.close()
