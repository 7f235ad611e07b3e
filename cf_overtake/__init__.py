"""cf-overtake: real-time optimal overtaking with a Crazyflie 2.1.

Importing the package registers the Gymnasium environment ``CfOvertake-v0``.
"""

from cf_overtake.envs.registration import register_envs
from cf_overtake.params import DEFAULT_PARAMS, CrazyflieParams

register_envs()

__all__ = ["CrazyflieParams", "DEFAULT_PARAMS"]
__version__ = "0.1.0"
