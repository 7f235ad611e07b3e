"""What ends a CfOvertake-v0 episode: collision, leaving the bounds, the floor, success.

Contacts are not simulated (the MJCF disables them: any contact ends the episode), so
they are detected here, at the control rate, with MuJoCo's ``mj_geomDistance``
between the collision cylinders, and only when their bounding spheres overlap.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

from cf_overtake.envs.model import SceneIds, mujoco
from cf_overtake.params import CrazyflieParams

__all__ = ["Events", "EventDetector"]


class Events(NamedTuple):
    """The outcome of one env step."""

    separation_m: float
    """Centre-to-centre distance to the obstacle drone (m)."""
    distance_to_target_m: float
    """Distance of the ego centre to the target (m)."""
    is_success: bool
    """Near the target, slowly, for the whole hold (and still there)."""
    success_completed: bool
    """The hold completed on this very step (once per stay: the bonus is paid here)."""
    collision: bool
    """Closer than 3d to the obstacle drone, or touching it."""
    out_of_bounds: bool
    """|p_i| beyond the position bound on some axis."""
    floor_contact: bool
    """Touching (or below) the floor."""


class EventDetector:
    """Checks the events of :class:`Events` and counts the success hold.

    :param model: the compiled scene (``mujoco.MjModel``).
    :param data: its ``mujoco.MjData``.
    :param ids: indices of the scene's elements.
    :param params: nominal drone parameters (safety radius, position bound).
    :param success_radius_m: distance to the target that counts as there (m).
    :param success_speed_mps: speed below which the drone counts as stopped (m/s).
    :param success_hold_steps: how many consecutive steps both must hold.
    """

    def __init__(
        self,
        model: Any,
        data: Any,
        ids: SceneIds,
        params: CrazyflieParams,
        success_radius_m: float,
        success_speed_mps: float,
        success_hold_steps: int,
    ) -> None:
        self._model, self._data, self._ids = model, data, ids
        self._safety_radius_m = params.safety_radius_m
        self._bound_m = params.position_bound_m
        self._success_radius_m = success_radius_m
        self._success_speed_mps = success_speed_mps
        self._success_hold_steps = success_hold_steps
        self._hold = 0

    def reset(self) -> None:
        """Restart the success hold."""
        self._hold = 0

    def _touching(self, geom: int, other: int) -> bool:
        mujoco.mj_kinematics(self._model, self._data)  # geom poses of the current qpos
        return mujoco.mj_geomDistance(self._model, self._data, geom, other, 1.0, None) <= 0.0

    def detect(self, state: list[float], obstacle_pos: Any, target_m: Any) -> Events:
        """Events of the true ego 13-state ``state`` (a list of floats), the obstacle
        position and the target (m)."""
        ids = self._ids
        x, y, z = state[0], state[1], state[2]
        separation = math.dist((x, y, z), obstacle_pos)
        collision = separation < self._safety_radius_m or (
            separation < ids.contact_check_distance_m
            and self._touching(ids.ego_geom, ids.obstacle_geom)
        )
        out_of_bounds = max(abs(x), abs(y), abs(z)) > self._bound_m
        floor_contact = z <= 0.0 or (
            z < ids.floor_check_height_m and self._touching(ids.ego_geom, ids.floor_geom)
        )
        distance = math.dist((x, y, z), target_m)
        if (
            distance < self._success_radius_m
            and math.hypot(state[7], state[8], state[9]) < self._success_speed_mps
        ):
            self._hold += 1
        else:
            self._hold = 0
        return Events(
            separation,
            distance,
            self._hold >= self._success_hold_steps,
            self._hold == self._success_hold_steps,
            collision,
            out_of_bounds,
            floor_contact,
        )
