"""The airframe's symmetries, checked against the physics: the canonical features of the
physically transformed observation, and the model stepped with the relabelled controls."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cf_overtake import quaternion as quat
from cf_overtake.dynamics import rk4_step
from cf_overtake.envs.observation import build_observation
from cf_overtake.mpc.attitude_model import attitude_rk4_step
from cf_overtake.params import DEFAULT_PARAMS
from cf_overtake.policies.canonical import canonical_features
from cf_overtake.policies.symmetry import (
    SYMMETRIES,
    augment,
    transform_actions,
    transform_features,
)

M = np.diag((1.0, -1.0, 1.0))  # the world's mirror, y -> -y
RZ = np.diag((-1.0, -1.0, 1.0))  # the world turned by 180 deg about z
QZ = np.array((0.0, 0.0, 0.0, 1.0))  # 180 deg about z


def _state(rng: np.random.Generator) -> np.ndarray:
    q = quat.from_euler(*rng.uniform(-0.4, 0.4, 2), rng.uniform(-0.3, 0.3))
    return np.concatenate((rng.uniform((-1, -1, 0.3), (1, 1, 1.3)), q,
                           rng.uniform(-0.3, 0.3, 3), rng.uniform(-1, 1, 3)))  # fmt: skip


def _physical(zeta: np.ndarray, element: str) -> np.ndarray:
    """The 13-state of the transformed situation, built from rotations of the world."""
    p, q, v, w = zeta[0:3], zeta[3:7], zeta[7:10], zeta[10:13]
    if element == "mirror":
        q2 = np.array((q[0], -q[1], q[2], -q[3]))  # M R M
        return np.concatenate((M @ p, q2, (v[0], -v[1], v[2]), (-w[0], w[1], -w[2])))
    if element == "turn":  # Rz(pi) R Rz(pi): the world turned, the drone turned back
        q2 = np.asarray(quat.multiply(quat.multiply(QZ, q), QZ)).ravel()
        return np.concatenate((RZ @ p, q2, (-v[0], -v[1], v[2]), (-w[0], -w[1], w[2])))
    return _physical(_physical(zeta, "mirror"), "turn")


def _world(vector: np.ndarray, element: str) -> np.ndarray:
    return {"mirror": M, "turn": RZ, "mirror_turn": RZ @ M}[element] @ vector


@pytest.mark.parametrize("element", SYMMETRIES)
@pytest.mark.parametrize("control", ["rotor_speeds", "attitude"])
def test_feature_map_is_the_canonical_frame_of_the_transformed_world(
    element: str, control: str
) -> None:
    rng = np.random.default_rng(0)
    for _ in range(100):
        zeta = _state(rng)
        target, o_pos, o_vel = (
            rng.uniform(-1.2, 1.2, 3),
            rng.uniform(-1.2, 1.2, 3),
            rng.uniform(-0.2, 0.2, 3),
        )
        target[2], o_pos[2] = abs(target[2]) + 0.2, abs(o_pos[2]) + 0.2
        prev = rng.uniform(-1, 1, 4).astype(np.float32)
        obs = build_observation(zeta, target, o_pos, o_vel, prev)
        moved = build_observation(
            _physical(zeta, element), _world(target, element), _world(o_pos, element),
            _world(o_vel, element), transform_actions(prev, element, control),
        )  # fmt: skip
        expected = canonical_features(moved)
        got = transform_features(canonical_features(obs), element, control)
        np.testing.assert_allclose(got, expected, atol=3e-6)


@pytest.mark.parametrize("element", SYMMETRIES)
def test_relabelled_rotors_fly_the_transformed_drone(element: str) -> None:
    """F(T zeta, P u) = T F(zeta, u): the rotor permutation and the spin pattern agree
    with the model's force and moment maps."""
    step = rk4_step(DEFAULT_PARAMS, 0.02)
    rng = np.random.default_rng(1)
    hover = DEFAULT_PARAMS.hover_rpm
    for _ in range(20):
        zeta = _state(rng)
        a = rng.uniform(-0.3, 0.3, 4).astype(np.float32) + (2 * hover / DEFAULT_PARAMS.rpm_max - 1)
        u = (a.astype(float) + 1.0) * 0.5 * DEFAULT_PARAMS.rpm_max
        u2 = (transform_actions(a, element).astype(float) + 1.0) * 0.5 * DEFAULT_PARAMS.rpm_max
        next_then_moved = _physical(np.asarray(step(zeta, u)).ravel(), element)
        moved_then_next = np.asarray(step(_physical(zeta, element), u2)).ravel()
        # the quaternion's sign is free: compare rotations
        for x in (next_then_moved, moved_then_next):
            x[3:7] *= np.sign(x[3]) if x[3] != 0 else 1.0
        np.testing.assert_allclose(moved_then_next, next_then_moved, atol=1e-9)


@pytest.mark.parametrize("element", SYMMETRIES)
def test_relabelled_setpoints_fly_the_transformed_attitude_model(element: str) -> None:
    """The attitude model (p, v world, roll, pitch, yaw) stepped with the transformed
    setpoints is the transformed step."""
    step = attitude_rk4_step(DEFAULT_PARAMS, 0.02)
    rng = np.random.default_rng(2)
    tilt, yaw_rate = 0.35, 1.0  # the action's scales only need to be symmetric about 0
    thrust = DEFAULT_PARAMS.mass_kg * 9.81
    for _ in range(20):
        z = np.concatenate((rng.uniform(-1, 1, 3), rng.uniform(-0.3, 0.3, 3),
                            rng.uniform(-0.3, 0.3, 3)))  # fmt: skip
        a = rng.uniform(-1, 1, 4).astype(np.float32)
        a2 = transform_actions(a, element, "attitude")

        def w(act: np.ndarray) -> np.ndarray:
            return np.array(
                (act[0] * tilt, act[1] * tilt, act[2] * yaw_rate, thrust * (1 + 0.1 * act[3]))
            )

        def move(s: np.ndarray) -> np.ndarray:
            euler = s[6:9]
            if element == "mirror":
                euler = (-euler[0], euler[1], -euler[2])
            elif element == "turn":
                euler = (-euler[0], -euler[1], euler[2])
            else:
                euler = (euler[0], -euler[1], -euler[2])
            return np.concatenate((_world(s[0:3], element), _world(s[3:6], element), euler))

        d = np.zeros(3)
        np.testing.assert_allclose(
            np.asarray(step(move(z), w(a2), d)).ravel(),
            move(np.asarray(step(z, w(a), d)).ravel()),
            atol=1e-9,
        )


def test_augment_stacks_the_group_and_twice_is_identity() -> None:
    rng = np.random.default_rng(3)
    f = rng.normal(size=(7, 30)).astype(np.float32)
    a = rng.uniform(-1, 1, (7, 4)).astype(np.float32)
    big_f, big_a = augment(f, a, "rotor_speeds")
    assert big_f.shape == (28, 30) and big_a.shape == (28, 4)
    np.testing.assert_array_equal(big_f[:7], f)
    for element in SYMMETRIES:
        np.testing.assert_array_equal(
            transform_features(transform_features(f, element), element), f
        )
        np.testing.assert_array_equal(transform_actions(transform_actions(a, element), element), a)
    with pytest.raises(ValueError, match="mirror"):
        transform_actions(a, "flip")


def test_the_yaw_free_hover_is_its_own_image() -> None:
    """Level hover at equal rotor speeds: every symmetry maps it to itself."""
    state = np.concatenate(((0.0, 0.0, 1.0), (1.0, 0.0, 0.0, 0.0), np.zeros(6)))
    a = np.full(4, 2 * DEFAULT_PARAMS.hover_rpm / DEFAULT_PARAMS.rpm_max - 1, np.float32)
    obs = build_observation(
        state, np.array((0.0, 0.0, 1.0)), np.array((0.0, 0.0, 0.3)), np.zeros(3), a
    )
    f = canonical_features(obs)
    for element in SYMMETRIES:
        np.testing.assert_allclose(transform_features(f, element), f, atol=1e-7)
        np.testing.assert_array_equal(transform_actions(a, element), a)
    assert math.isclose(float(f[0]), 0.0, abs_tol=1e-7)
