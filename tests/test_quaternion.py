"""Quaternion helpers against known rotations."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from cf_overtake import quaternion as quat


def test_rotation_matrix_of_known_rotations() -> None:
    rz90 = quat.from_axis_angle([0, 0, 1], np.pi / 2)
    np.testing.assert_allclose(quat.rotation_matrix(rz90) @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    rx90 = quat.from_axis_angle([1, 0, 0], np.pi / 2)
    np.testing.assert_allclose(quat.rotation_matrix(rx90) @ [0, 1, 0], [0, 0, 1], atol=1e-12)
    ry90 = quat.from_axis_angle([0, 1, 0], np.pi / 2)
    np.testing.assert_allclose(quat.rotation_matrix(ry90) @ [0, 0, 1], [1, 0, 0], atol=1e-12)


def test_rotation_matrix_entry_13_is_the_corrected_one() -> None:
    """S[0, 2] = 2 (qx qz + qw qy): the report's 2 (qw qy + qy qz) is a typo."""
    q = quat.normalize(np.array([0.7, 0.2, -0.4, 0.5]))
    qw, qx, qy, qz = q
    assert quat.rotation_matrix(q)[0, 2] == pytest.approx(2 * (qx * qz + qw * qy))


def test_rotation_matrix_is_orthonormal_and_matches_rodrigues() -> None:
    rng = np.random.default_rng(0)
    for _ in range(10):
        axis = rng.normal(size=3)
        angle = rng.uniform(-np.pi, np.pi)
        S = quat.rotation_matrix(quat.from_axis_angle(axis, angle))
        k = axis / np.linalg.norm(axis)
        K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        rodrigues = np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K
        np.testing.assert_allclose(S, rodrigues, atol=1e-12)
        np.testing.assert_allclose(S @ S.T, np.eye(3), atol=1e-12)


def test_product_composes_rotations() -> None:
    rng = np.random.default_rng(1)
    p, q = quat.normalize(rng.normal(size=4)), quat.normalize(rng.normal(size=4))
    np.testing.assert_allclose(
        quat.rotation_matrix(quat.multiply(p, q)),
        quat.rotation_matrix(p) @ quat.rotation_matrix(q),
        atol=1e-12,
    )
    np.testing.assert_allclose(quat.multiply(q, quat.conjugate(q)), quat.IDENTITY, atol=1e-12)


def test_euler_round_trip_and_convention() -> None:
    for rpy in [(0.3, -0.2, 1.1), (-0.5, 0.4, -2.0)]:
        np.testing.assert_allclose(quat.to_euler(quat.from_euler(*rpy)), rpy, atol=1e-12)
    # Positive roll rotates body y towards world z (right-hand rule about x).
    S = quat.rotation_matrix(quat.from_euler(0.5, 0, 0))
    assert (S @ [0, 1, 0])[2] > 0


def test_symbolic_and_numeric_versions_agree() -> None:
    q_sym = ca.SX.sym("q", 4)
    S_fun = ca.Function("S", [q_sym], [quat.rotation_matrix(q_sym)])
    q = quat.normalize(np.array([0.9, -0.1, 0.3, 0.2]))
    np.testing.assert_allclose(np.asarray(S_fun(q)), quat.rotation_matrix(q), atol=1e-15)


def test_normalize_rejects_zero() -> None:
    with pytest.raises(ValueError, match="normalise"):
        quat.normalize(np.zeros(4))
