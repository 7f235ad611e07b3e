"""A thin stable-baselines3 ``VecEnv`` over the batched CfOvertake-v0.

SB3 resets a finished world at once and hands the last observation over in
``infos[i]["terminal_observation"]``, with ``infos[i]["TimeLimit.truncated"]`` for a
time-limit end; the batched env does exactly that in its ``SameStep`` autoreset mode,
so this adapter only reshapes the info dict of arrays into SB3's list of dicts::

    from stable_baselines3 import PPO
    from cf_overtake.envs.sb3_vec_env import make_sb3_vec_env

    venv = make_sb3_vec_env(num_envs=64, control="attitude", scenario="random")
    PPO("MlpPolicy", venv).learn(100_000)

Each world's info carries ``is_success`` (SB3's success-rate logging reads it).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvStepReturn

from cf_overtake.envs.vector_env import CfOvertakeVectorEnv

__all__ = ["CfOvertakeSB3VecEnv", "make_sb3_vec_env"]


class CfOvertakeSB3VecEnv(VecEnv):
    """SB3's view of a :class:`~cf_overtake.envs.vector_env.CfOvertakeVectorEnv`.

    :param env: a batched env in ``SameStep`` autoreset mode.
    """

    def __init__(self, env: CfOvertakeVectorEnv) -> None:
        if env.metadata["autoreset_mode"] is not AutoresetMode.SAME_STEP:
            raise ValueError(
                "SB3 needs the batched env in autoreset_mode='SameStep' "
                "(make_sb3_vec_env builds it so)"
            )
        self.env = env
        super().__init__(env.num_envs, env.single_observation_space, env.single_action_space)
        self._actions: np.ndarray | None = None

    def reset(self) -> np.ndarray:
        seeds = None if all(s is None for s in self._seeds) else self._seeds
        if seeds is not None and any(s is None for s in seeds):
            raise ValueError("seed() every world or none")
        options = self._options[0] if self._options[0] else None
        obs, _ = self.env.reset(seed=seeds, options=options)
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_async must come before step_wait")
        obs, reward, terminated, truncated, info = self.env.step(self._actions)
        self._actions = None
        done = terminated | truncated
        success = info["is_success"]
        infos: list[dict[str, Any]] = [{"is_success": bool(s)} for s in success]
        if done.any():
            final_obs = info["final_obs"]
            for i in np.flatnonzero(done):
                infos[i]["terminal_observation"] = final_obs[i]
                infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        return obs, reward.astype(np.float32), done, infos

    def close(self) -> None:
        self.env.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        value = getattr(self.env, attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        raise AttributeError("the batched env's worlds share their attributes; set none")

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **kwargs: Any
    ) -> list[Any]:
        raise AttributeError("the batched env's worlds have no methods of their own")

    def env_is_wrapped(
        self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None
    ) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None] * self.num_envs


def make_sb3_vec_env(num_envs: int, **env_kwargs: Any) -> CfOvertakeSB3VecEnv:
    """``num_envs`` batched CfOvertake-v0 worlds as an SB3 ``VecEnv``.

    :param num_envs: number of worlds.
    :param env_kwargs: :class:`~cf_overtake.envs.vector_env.CfOvertakeVectorEnv`'s and
        the single env's keyword arguments (``control``, ``scenario``, ``num_threads``...).
    """
    env = CfOvertakeVectorEnv(num_envs, autoreset_mode=AutoresetMode.SAME_STEP, **env_kwargs)
    return CfOvertakeSB3VecEnv(env)
