"""Per-world arithmetic shared by the single and the batched CfOvertake-v0.

The env core (rewards, events, observation, the ego state) is written once, over
*per-world values*: a component of one world is a Python ``float``; of n worlds, an
``(n,)`` array. The same expression serves both: the single env passes floats (plain
float arithmetic is several times faster than NumPy on one world, and it runs every
step), the batched env passes the columns of its ``(n, k)`` arrays (world i is row i).

:func:`columns` turns what a caller holds (a state vector of one world, or an ``(n, k)``
array of n worlds) into per-world values; :func:`stack` turns them back. The few
operations whose spelling differs between floats and arrays (a norm, a sign flip) are
here, each with both spellings.

No MuJoCo, Gymnasium or torch: only NumPy.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, TypeAlias

import numpy as np

__all__ = [
    "Worlds",
    "columns",
    "stack",
    "is_batch",
    "norm3",
    "positive_w",
    "rotate_scalars",
    "ego_state",
]

Worlds: TypeAlias = "float | np.ndarray"
"""A per-world value: a float (one world) or an (n,) array (n worlds)."""


def is_batch(values: Any) -> bool:
    """Whether ``values`` holds n worlds (an ``(n, k)`` array) rather than one."""
    return isinstance(values, np.ndarray) and values.ndim == 2


def columns(values: Any) -> Sequence[Any]:
    """The k components of ``values`` as per-world values.

    :param values: one world's k values (a sequence or a ``(k,)`` array: k floats back)
        or n worlds' (an ``(n, k)`` array: its k columns, ``(n,)`` views, back).
    """
    if isinstance(values, np.ndarray):
        return values.T if values.ndim == 2 else values.tolist()
    return values


def stack(values: Sequence[Any]) -> Any:
    """The inverse of :func:`columns`: k floats as a list, k ``(n,)`` arrays as ``(n, k)``."""
    if isinstance(values[0], np.ndarray):
        return np.stack(values, axis=1)
    return values if isinstance(values, list) else list(values)


def norm3(x: Worlds, y: Worlds, z: Worlds) -> Worlds:
    """|(x, y, z)| per world (``math.hypot`` on floats, as ``math.dist``)."""
    if isinstance(x, np.ndarray):
        return np.sqrt(x * x + y * y + z * z)
    return math.hypot(x, y, z)


def positive_w(w: Worlds, x: Worlds, y: Worlds, z: Worlds) -> tuple[Worlds, Worlds, Worlds, Worlds]:
    """The quaternion (w, x, y, z) with w >= 0 (the same rotation), per world."""
    if isinstance(w, np.ndarray):
        sign = np.where(w < 0.0, -1.0, 1.0)
        return w * sign, x * sign, y * sign, z * sign
    if w < 0.0:
        return -w, -x, -y, -z
    return w, x, y, z


def rotate_scalars(
    w: Worlds, x: Worlds, y: Worlds, z: Worlds, a: Worlds, b: Worlds, c: Worlds
) -> list[Worlds]:
    """S(q) v for q = (w, x, y, z), v = (a, b, c): v + 2w (u x v) + 2u x (u x v)."""
    tx, ty, tz = 2.0 * (y * c - z * b), 2.0 * (z * a - x * c), 2.0 * (x * b - y * a)
    return [
        a + w * tx + (y * tz - z * ty),
        b + w * ty + (z * tx - x * tz),
        c + w * tz + (x * ty - y * tx),
    ]


def ego_state(qpos: Any, qvel: Any) -> Any:
    """The ego 13-state (p m, q with qw >= 0, body velocity m/s, body rates rad/s) of
    MuJoCo's free joint (world linear velocity, body angular velocity).

    :param qpos: the free joint's (p, q): 7 values, or ``(n, 7)`` for n worlds.
    :param qvel: its (v world, omega body): 6 values, or ``(n, 6)``.
    :returns: 13 floats (a list), or ``(n, 13)``.
    """
    px, py, pz, qw, qx, qy, qz = columns(qpos)
    vx, vy, vz, wx, wy, wz = columns(qvel)
    qw, qx, qy, qz = positive_w(qw, qx, qy, qz)
    bx, by, bz = rotate_scalars(qw, -qx, -qy, -qz, vx, vy, vz)
    state = [px, py, pz, qw, qx, qy, qz, bx, by, bz, wx, wy, wz]
    return np.stack(state, axis=1) if isinstance(px, np.ndarray) else state
