"""The drones' collision shapes agree with the keep-out: a contact implies a centre
distance below 3d, and propeller disks that overlap are a contact."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cf_overtake import quaternion as quat
from cf_overtake.envs import model as scene
from cf_overtake.envs.cf_overtake_env import CfOvertakeEnv
from cf_overtake.params import COLLISION_HALF_HEIGHT_M, DEFAULT_PARAMS, PROP_RADIUS_M

P = DEFAULT_PARAMS
mujoco = scene.mujoco
PROP_TIP_M = 0.046 + 0.0225  # centre to propeller tip of a Crazyflie 2.1 (m)


def _yaw(angle_rad: float) -> np.ndarray:
    return np.array([math.cos(angle_rad / 2), 0.0, 0.0, math.sin(angle_rad / 2)])


def _distance(model, data, ids, offset_m: np.ndarray, ego_quat: np.ndarray) -> float:
    """Signed distance of the two collision shapes, the obstacle at ego + offset (m)."""
    data.qpos[0:3] = (0.0, 0.0, 0.5)
    data.qpos[3:7] = ego_quat
    data.mocap_pos[ids.obstacle_mocap] = data.qpos[0:3] + offset_m
    mujoco.mj_kinematics(model, data)
    return mujoco.mj_geomDistance(model, data, ids.ego_geom, ids.obstacle_geom, 1.0, None)


def test_collision_shape_is_the_propeller_tip_radius_from_params() -> None:
    model, ids = scene.load_scene(P)
    assert PROP_RADIUS_M == 0.0225 and P.extent_radius_m == pytest.approx(PROP_TIP_M)
    for geom in (ids.ego_geom, ids.obstacle_geom):
        assert model.geom_type[geom] == mujoco.mjtGeom.mjGEOM_CYLINDER
        np.testing.assert_allclose(model.geom_size[geom][:2], (PROP_TIP_M, COLLISION_HALF_HEIGHT_M))
    # a contact in any attitude needs the bounding spheres to overlap: inside 3d
    assert ids.contact_check_distance_m < P.safety_radius_m


@pytest.mark.parametrize("direction_deg", [0.0, 30.0, 45.0, 90.0, 135.0])
def test_side_by_side_at_3d_plus_1mm_never_touch_in_any_yaw_or_attitude(
    direction_deg: float,
) -> None:
    model, ids = scene.load_scene(P)
    data = mujoco.MjData(model)
    a = math.radians(direction_deg)
    offset = (P.safety_radius_m + 0.001) * np.array([math.cos(a), math.sin(a), 0.0])
    rng = np.random.default_rng(int(direction_deg))
    attitudes = [_yaw(y) for y in np.linspace(0.0, math.pi, 13)]
    attitudes += [quat.normalize(rng.normal(size=4)) for _ in range(50)]  # tilted too
    for q in attitudes:
        assert _distance(model, data, ids, offset, q) > 0.0


@pytest.mark.parametrize("yaw_deg", [0.0, 20.0, 45.0, 70.0])
def test_side_by_side_closer_than_two_prop_tips_touch(yaw_deg: float) -> None:
    model, ids = scene.load_scene(P)
    data = mujoco.MjData(model)
    for direction_deg in (0.0, 45.0, 100.0):
        a = math.radians(direction_deg)
        offset = (2 * PROP_TIP_M - 0.0005) * np.array([math.cos(a), math.sin(a), 0.0])
        assert _distance(model, data, ids, offset, _yaw(math.radians(yaw_deg))) <= 0.0


def test_env_reports_no_collision_just_outside_3d_at_45_deg() -> None:
    env = CfOvertakeEnv()
    side = (P.safety_radius_m + 0.001) / math.sqrt(2)
    env.reset(seed=0, options={"obstacle_start_m": (side, side, 0.5), "start_m": (0, 0, 0.5)})
    _, _, terminated, _, info = env.step(env.hover_action)
    assert info["separation_m"] > P.safety_radius_m
    assert not terminated and not info["collision"]
