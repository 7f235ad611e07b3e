"""Unit quaternions, one convention: q = (qw, qx, qy, qz), scalar first, body -> world.

Every function works on NumPy arrays and on CasADi symbols alike, so the dynamics
are written once and the numeric helpers used by the env, the MPC policy and the
hardware wrapper are the very same code.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

__all__ = [
    "rotation_matrix",
    "multiply",
    "conjugate",
    "normalize",
    "from_euler",
    "to_euler",
    "from_axis_angle",
    "rotate",
    "IDENTITY",
]

IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])
"""The identity rotation (qw, qx, qy, qz)."""

_CASADI_TYPES = (ca.SX, ca.MX, ca.DM)


def _is_symbolic(*xs: Any) -> bool:
    return any(isinstance(x, _CASADI_TYPES) for x in xs)


def _column(items: list[Any], symbolic: bool) -> Any:
    return ca.vertcat(*items) if symbolic else np.array(items, dtype=float)


def rotation_matrix(q: Any) -> Any:
    """Rotation matrix S(q) mapping body-frame vectors to the world frame (3x3, -).

    Entry (1,3) is 2(qx qz + qw qy): the report prints 2(qw qy + qy qz), a typo.
    """
    qw, qx, qy, qz = q[0], q[1], q[2], q[3]
    rows = [
        [1 - 2 * (qy**2 + qz**2), 2 * (qx * qy - qw * qz), 2 * (qx * qz + qw * qy)],
        [2 * (qx * qy + qw * qz), 1 - 2 * (qx**2 + qz**2), 2 * (qy * qz - qw * qx)],
        [2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx), 1 - 2 * (qx**2 + qy**2)],
    ]
    if _is_symbolic(q):
        return ca.vertcat(*[ca.horzcat(*r) for r in rows])
    return np.array(rows, dtype=float)


def multiply(p: Any, q: Any) -> Any:
    """Hamilton product p ⊗ q (4,)."""
    pw, px, py, pz = p[0], p[1], p[2], p[3]
    qw, qx, qy, qz = q[0], q[1], q[2], q[3]
    items = [
        pw * qw - px * qx - py * qy - pz * qz,
        pw * qx + px * qw + py * qz - pz * qy,
        pw * qy - px * qz + py * qw + pz * qx,
        pw * qz + px * qy - py * qx + pz * qw,
    ]
    return _column(items, _is_symbolic(p, q))


def conjugate(q: Any) -> Any:
    """The inverse rotation of a unit quaternion (4,)."""
    return _column([q[0], -q[1], -q[2], -q[3]], _is_symbolic(q))


def normalize(q: np.ndarray) -> np.ndarray:
    """q / |q| with the scalar part made non-negative (4,); raises on a zero quaternion."""
    q = np.asarray(q, dtype=float)
    n = float(np.linalg.norm(q))
    if not np.isfinite(n) or n < 1e-9:
        raise ValueError(f"cannot normalise quaternion {q}: norm {n}")
    q = q / n
    return -q if q[0] < 0 else q


def from_axis_angle(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    """Rotation of angle_rad (rad) about axis (any non-zero length) (4,)."""
    axis = np.asarray(axis, dtype=float)
    axis = axis / np.linalg.norm(axis)
    half = 0.5 * angle_rad
    return np.concatenate([[np.cos(half)], np.sin(half) * axis])


def from_euler(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """Quaternion of intrinsic Z-Y-X Euler angles (yaw, then pitch, then roll), rad (4,)."""
    cr, sr = np.cos(roll_rad / 2), np.sin(roll_rad / 2)
    cp, sp = np.cos(pitch_rad / 2), np.sin(pitch_rad / 2)
    cy, sy = np.cos(yaw_rad / 2), np.sin(yaw_rad / 2)
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


def to_euler(q: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw (rad) of q, the inverse of :func:`from_euler` (3,)."""
    qw, qx, qy, qz = np.asarray(q, dtype=float)
    roll = np.arctan2(2 * (qw * qx + qy * qz), 1 - 2 * (qx**2 + qy**2))
    pitch = np.arcsin(np.clip(2 * (qw * qy - qx * qz), -1.0, 1.0))
    yaw = np.arctan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy**2 + qz**2))
    return np.array([roll, pitch, yaw])


def rotate(q: Any, v: Any) -> Any:
    """S(q) v: a body-frame vector expressed in the world frame (3,)."""
    return rotation_matrix(q) @ v
