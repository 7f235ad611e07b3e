"""What ends a CfOvertake-v0 episode: collision, leaving the bounds, the floor, success.

Contacts are not simulated (the MJCF disables them: any contact ends the episode), so
they are detected here, at the control rate, with MuJoCo's ``mj_geomDistance``
between the collision cylinders, and only when their bounding spheres overlap.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np

from cf_overtake.envs.core import Worlds, columns, norm3
from cf_overtake.envs.model import SceneIds, mujoco
from cf_overtake.params import CrazyflieParams

__all__ = ["Events", "EventDetector"]


class Events(NamedTuple):
    """The outcome of one env step: floats and bools for one world, ``(n,)`` arrays
    for n."""

    separation_m: Worlds
    """Centre-to-centre distance to the obstacle drone (m)."""
    distance_to_target_m: Worlds
    """Distance of the ego centre to the target (m)."""
    is_success: Any
    """Near the target, slowly, for the whole hold (and still there)."""
    success_completed: Any
    """The hold completed on this very step (once per stay: the bonus is paid here)."""
    collision: Any
    """Closer than 3d to the obstacle drone, or touching it."""
    out_of_bounds: Any
    """|p_i| beyond the position bound on some axis."""
    floor_contact: Any
    """Touching (or below) the floor."""

    @classmethod
    def at_start(cls, separation_m: Worlds, distance_to_target_m: Worlds) -> Events:
        """The events of an episode's start: the distances, nothing happened."""
        none: Any = (
            np.zeros(len(separation_m), dtype=bool)
            if isinstance(separation_m, np.ndarray)
            else False
        )
        return cls(separation_m, distance_to_target_m, none, none, none, none, none)


def distances(state: Any, obstacle_pos: Any, target_m: Any) -> tuple[Worlds, Worlds]:
    """Centre distances of the ego to the obstacle drone and to the target (m), of one
    world (13-state, 3, 3) or n (``(n, 13)``, ``(n, 3)``, ``(n, 3)``)."""
    return _distances(columns(state), obstacle_pos, target_m)


def _distances(s: Any, obstacle_pos: Any, target_m: Any) -> tuple[Worlds, Worlds]:
    x, y, z = s[0], s[1], s[2]
    ox, oy, oz = columns(obstacle_pos)
    tx, ty, tz = columns(target_m)
    return norm3(x - ox, y - oy, z - oz), norm3(x - tx, y - ty, z - tz)


class EventDetector:
    """Checks the events of :class:`Events` and counts the success hold, for one world
    or for n.

    :param model: the compiled scene (``mujoco.MjModel``).
    :param data: the ``mujoco.MjData`` the contact checks run on.
    :param ids: indices of the scene's elements.
    :param params: nominal drone parameters (safety radius, position bound).
    :param success_radius_m: distance to the target that counts as there (m).
    :param success_speed_mps: speed below which the drone counts as stopped (m/s).
    :param success_hold_steps: how many consecutive steps both must hold.
    :param num_worlds: None: one world, whose pose ``data`` holds (:meth:`detect` takes
        floats); n: n worlds (:meth:`detect` takes ``(n, ...)`` arrays).
    :param load_world: with ``num_worlds``, puts world i's pose (qpos, mocap) into
        ``data`` before its contact check.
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
        *,
        num_worlds: int | None = None,
        load_world: Callable[[int], None] | None = None,
    ) -> None:
        if (num_worlds is None) != (load_world is None):
            raise ValueError("num_worlds and load_world go together (n worlds) or not at all")
        self._model, self._data, self._ids = model, data, ids
        self._safety_radius_m = params.safety_radius_m
        self._bound_m = params.position_bound_m
        self._success_radius_m = success_radius_m
        self._success_speed_mps = success_speed_mps
        self._success_hold_steps = success_hold_steps
        self._load_world = load_world
        self._hold: Any = 0 if num_worlds is None else np.zeros(num_worlds, dtype=np.int64)

    def reset(self, worlds: np.ndarray | None = None) -> None:
        """Restart the success hold (of the worlds ``worlds``, with n worlds)."""
        if worlds is None:
            self._hold = 0
        else:
            self._hold[worlds] = 0

    def _touching(self, geom: int, other: int) -> bool:
        mujoco.mj_kinematics(self._model, self._data)  # geom poses of the current qpos
        return mujoco.mj_geomDistance(self._model, self._data, geom, other, 1.0, None) <= 0.0

    def touches_obstacle(self) -> bool:
        """Whether the ego's collision shape touches the other drone's, in the pose
        ``data`` holds (the check :meth:`detect` makes where the centres do not decide)."""
        return self._touching(self._ids.ego_geom, self._ids.obstacle_geom)

    def touches_floor(self) -> bool:
        """Whether the ego's collision shape touches the floor, in ``data``'s pose."""
        return self._touching(self._ids.ego_geom, self._ids.floor_geom)

    def _contacts_of_worlds(
        self,
        separation: np.ndarray,
        z: np.ndarray,
        collision: np.ndarray,
        floor_contact: np.ndarray,
    ) -> None:
        """Add the shapes' contacts to ``collision`` and ``floor_contact`` (n worlds, in
        place), checked only where the bounding spheres overlap and the centres alone
        did not decide (:meth:`detect` does the same for one world)."""
        ids = self._ids
        near_obstacle = (separation < ids.contact_check_distance_m) & ~collision
        near_floor = (z < ids.floor_check_height_m) & ~floor_contact
        for i in np.flatnonzero(near_obstacle | near_floor):
            self._load_world(int(i))  # type: ignore[misc]
            if near_obstacle[i]:
                collision[i] = self.touches_obstacle()
            if near_floor[i]:
                floor_contact[i] = self.touches_floor()

    def detect(self, state: Any, obstacle_pos: Any, target_m: Any) -> Events:
        """Events of the true ego 13-state ``state`` (floats, or ``(n, 13)``), the
        obstacle position and the target (m) (3 floats, or ``(n, 3)``)."""
        s = columns(state)
        x, y, z = s[0], s[1], s[2]
        separation, distance = _distances(s, obstacle_pos, target_m)
        bound = self._bound_m
        out_of_bounds = (abs(x) > bound) | (abs(y) > bound) | (abs(z) > bound)
        collision = separation < self._safety_radius_m
        floor_contact = z <= 0.0
        near_target = distance < self._success_radius_m
        if self._load_world is not None:
            self._contacts_of_worlds(separation, z, collision, floor_contact)
            holding = near_target & (norm3(s[7], s[8], s[9]) < self._success_speed_mps)
        else:  # one world: a shape check only where the centres do not decide
            ids = self._ids
            if not collision and separation < ids.contact_check_distance_m:
                collision = self.touches_obstacle()
            if not floor_contact and z < ids.floor_check_height_m:
                floor_contact = self.touches_floor()
            holding = near_target and norm3(s[7], s[8], s[9]) < self._success_speed_mps
        self._hold = (self._hold + 1) * holding  # bools multiply as 1 / 0
        return Events(
            separation,
            distance,
            self._hold >= self._success_hold_steps,
            self._hold == self._success_hold_steps,
            collision,
            out_of_bounds,
            floor_contact,
        )
