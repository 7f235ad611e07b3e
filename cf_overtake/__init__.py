"""cf-overtake: real-time optimal overtaking with a Crazyflie 2.1.

Importing the package registers the Gymnasium environment ``CfOvertake-v0``.
"""

from cf_overtake.envs.registration import register_envs
from cf_overtake.params import DEFAULT_PARAMS, CrazyflieParams

register_envs()


def load_policy(name_or_path: str, env: object = None, **overrides: object) -> object:
    """A policy by name (``"mpc"``, ``"nn"``) or path, for ``env`` (the env itself or a
    dict of its keyword arguments; ``"nn"`` picks the student of its control mode).

    See :func:`cf_overtake.policies.registry.load_policy`.
    """
    from cf_overtake.policies.registry import load_policy as _load

    return _load(name_or_path, env, **overrides)


__all__ = ["CrazyflieParams", "DEFAULT_PARAMS", "load_policy"]
__version__ = "0.1.0"
