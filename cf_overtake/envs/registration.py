"""Registration of CfOvertake-v0 with Gymnasium (imports gymnasium only, not MuJoCo)."""

from __future__ import annotations

import gymnasium as gym

__all__ = ["ENV_ID", "ENTRY_POINT", "VECTOR_ENTRY_POINT", "MAX_EPISODE_STEPS", "register_envs"]

ENV_ID = "CfOvertake-v0"
ENTRY_POINT = "cf_overtake.envs.cf_overtake_env:CfOvertakeEnv"
VECTOR_ENTRY_POINT = "cf_overtake.envs.vector_env:CfOvertakeVectorEnv"
"""``gym.make_vec(ENV_ID, num_envs=N, vectorization_mode="vector_entry_point")``: the N
worlds in one batched MuJoCo simulation (:mod:`cf_overtake.envs.vector_env`)."""
MAX_EPISODE_STEPS = 500
"""10 s at the default 50 Hz control rate."""


def register_envs() -> None:
    """Register ``CfOvertake-v0`` (idempotent: a second call does nothing)."""
    if ENV_ID not in gym.registry:
        gym.register(
            id=ENV_ID,
            entry_point=ENTRY_POINT,
            vector_entry_point=VECTOR_ENTRY_POINT,
            max_episode_steps=MAX_EPISODE_STEPS,
        )
