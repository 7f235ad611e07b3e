"""What the single and the batched CfOvertake-v0 do alike around the physics: the info
of a step (one world or n, the keys the single env's docstring lists)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from cf_overtake.envs.core import Worlds
from cf_overtake.envs.events import Events

__all__ = ["INFO_KEYS", "step_info"]

INFO_KEYS = (
    "ego_state",
    "obstacle_pos",
    "obstacle_vel",
    "target_pos",
    "rotor_rpm",
    "time_s",
    "separation_m",
    "distance_to_target_m",
    "is_success",
    "collision",
    "out_of_bounds",
    "floor_contact",
)
"""The keys of :func:`step_info` besides the reward terms, in its order."""


def step_info(
    state: Any,
    obstacle_pos: np.ndarray,
    obstacle_vel: np.ndarray,
    target_m: np.ndarray,
    rotor_rpm: Any,
    time_s: Worlds,
    events: Events,
    terms: Mapping[str, Worlds],
) -> dict[str, Any]:
    """The ``info`` of a step (or, with :meth:`Events.at_start` and no terms, of a reset).

    :param state: the true ego 13-state (13 floats, or ``(n, 13)``).
    :param obstacle_pos: the other drone's position, world (m) (3,) or (n, 3).
    :param obstacle_vel: its velocity, world (m/s) (3,) or (n, 3).
    :param target_m: the target (m) (3,) or (n, 3); copied.
    :param rotor_rpm: the mean rotor speeds applied over the step (RPM) (4,) or (n, 4).
    :param time_s: simulated time since the reset (s).
    :param events: the step's events.
    :param terms: the reward terms (:data:`~cf_overtake.envs.rewards.REWARD_KEYS`).
    """
    return {
        "ego_state": np.asarray(state),
        "obstacle_pos": obstacle_pos,
        "obstacle_vel": obstacle_vel,
        "target_pos": np.array(target_m),
        "rotor_rpm": np.asarray(rotor_rpm),
        "time_s": time_s,
        "separation_m": events.separation_m,
        "distance_to_target_m": events.distance_to_target_m,
        "is_success": events.is_success,
        "collision": events.collision,
        "out_of_bounds": events.out_of_bounds,
        "floor_contact": events.floor_contact,
        **terms,
    }
