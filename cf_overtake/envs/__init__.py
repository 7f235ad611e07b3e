"""The Gymnasium environment CfOvertake-v0 and its parts.

``CfOvertakeEnv`` is imported lazily, so ``import cf_overtake`` (which registers the
env) does not load MuJoCo; modules such as :mod:`cf_overtake.envs.observation` stay
importable without it.
"""

from __future__ import annotations

from typing import Any

from cf_overtake.envs.registration import ENV_ID, register_envs

__all__ = ["CfOvertakeEnv", "ENV_ID", "register_envs"]


def __getattr__(name: str) -> Any:
    if name == "CfOvertakeEnv":
        from cf_overtake.envs.cf_overtake_env import CfOvertakeEnv

        return CfOvertakeEnv
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
