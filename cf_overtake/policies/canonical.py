"""The student's canonical frame: the observation seen from the ego, turned to its heading.

The drone's dynamics do not change under a translation of the world or a rotation
about the vertical, and neither does the expert's action (rotor speeds, and the
attitude setpoints of ``send_setpoint``, are body / heading-frame quantities). A student
that reads the raw observation has to learn that symmetry from data, and with one
start/target pair it learns a trajectory instead. These features remove it: the origin
is the ego, x is the ego's heading (the body x axis projected on the horizontal), z is
up, and every world vector and the attitude are expressed in that frame. The heading
frame is smooth everywhere but for a drone pitched by 90 deg, and in it the map from a
position error to a tilt is nearly linear (the frame of the target's direction would
make it a trigonometric function of the relative yaw, and jump at the target).

The few features that do break the symmetry come last: the distances to the floor, the
ceiling and the four walls of the position bounds, clipped to :data:`WALL_RANGE_M`
(they are constant in the middle of the room).

===== ============================================================= =====
index feature (heading frame: x forward, y left, z up; origin ego)  unit
===== ============================================================= =====
0-2   target minus ego position                                      m
3-5   body z axis (the thrust direction)                             -
6-7   body x axis, x and z components (its y component is 0)         -
8-10  ego linear velocity, body frame (as observed)                  m/s
11-13 ego body rates (as observed)                                   rad/s
14-16 obstacle minus ego position                                    m
17-19 obstacle minus ego velocity                                    m/s
20-23 previous action (normalised, as observed)                      -
24-29 distance to floor, ceiling, walls +x, -x, +y, -y, in [0, 1]    m
===== ============================================================= =====

Three implementations, tested against each other: plain floats for one observation
(:func:`canonical_features` / :func:`canonical_feature_list`, ~2 us), NumPy for a batch
(:func:`canonical_features_batch`) and torch inside the SB3 policy
(:func:`cf_overtake.policies.student_network.canonical_features_torch`).
"""

from __future__ import annotations

import math

import numpy as np

from cf_overtake.envs.observation import OBS_SIZE
from cf_overtake.params import DEFAULT_PARAMS

__all__ = [
    "CANONICAL_SIZE",
    "SYMMETRY_BREAKING",
    "WALL_RANGE_M",
    "BOUND_M",
    "canonical_features",
    "canonical_feature_list",
    "canonical_features_batch",
]

CANONICAL_SIZE = 30
"""Number of canonical features."""

SYMMETRY_BREAKING = slice(24, 30)
"""The floor / ceiling / wall distances: the features a translation or turn changes."""

WALL_RANGE_M = 1.0
"""Distances to the floor, the ceiling and the walls are clipped to [0, this] (m)."""

BOUND_M = DEFAULT_PARAMS.position_bound_m
"""The walls and the ceiling: |x|, |y|, z <= this (m); the floor is z = 0."""

_EPS = 1e-9


def _clip_wall(d: float) -> float:
    return 0.0 if d < 0.0 else (WALL_RANGE_M if d > WALL_RANGE_M else d)


def canonical_features(obs: np.ndarray) -> np.ndarray:
    """The canonical features (float32, 30) of one CfOvertake-v0 observation (26,).

    Plain-float arithmetic: on a handful of numbers it is several times faster than
    NumPy calls (each costs ~1 us of overhead).
    """
    o = obs.tolist()
    if len(o) != OBS_SIZE:
        raise ValueError(f"observation must have {OBS_SIZE} entries, got {len(o)}")
    return np.array(canonical_feature_list(o), dtype=np.float32)


def canonical_feature_list(o: list[float]) -> list[float]:
    """The canonical features (30 floats) of one observation given as 26 floats (the
    student's batch-1 path writes them straight into its input buffer)."""
    px, py, pz, tx, ty, tz, w, x, y, z = o[0:10]
    # Body axes in the world frame (columns 1 and 3 of S(q)).
    bxx, bxy, bxz = 1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y + w * z), 2.0 * (x * z - w * y)
    bzx, bzy, bzz = 2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y)
    h = math.hypot(bxx, bxy)
    c, s = (bxx / h, bxy / h) if h > _EPS else (1.0, 0.0)
    ox, oy, oz, ux, uy, uz = o[16:22]
    b = BOUND_M
    features = [
        c * tx + s * ty, c * ty - s * tx, tz,
        c * bzx + s * bzy, c * bzy - s * bzx, bzz,
        h, bxz,
        *o[10:16],
        c * ox + s * oy, c * oy - s * ox, oz,
        c * ux + s * uy, c * uy - s * ux, uz,
        *o[22:26],
        _clip_wall(pz), _clip_wall(b - pz),
        _clip_wall(b - px), _clip_wall(b + px), _clip_wall(b - py), _clip_wall(b + py),
    ]  # fmt: skip
    return features


def canonical_features_batch(obs: np.ndarray) -> np.ndarray:
    """The canonical features (n, 30) float32 of observations (n, 26)."""
    o = np.asarray(obs, dtype=np.float64)
    if o.ndim != 2 or o.shape[1] != OBS_SIZE:
        raise ValueError(f"observations must have shape (n, {OBS_SIZE}), got {o.shape}")
    p, t = o[:, 0:3], o[:, 3:6]
    w, x, y, z = o[:, 6], o[:, 7], o[:, 8], o[:, 9]
    bxx, bxy, bxz = 1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y + w * z), 2.0 * (x * z - w * y)
    bzx, bzy, bzz = 2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y)
    h = np.hypot(bxx, bxy)
    ok = h > _EPS
    safe_h = np.where(ok, h, 1.0)
    c, s = np.where(ok, bxx / safe_h, 1.0), np.where(ok, bxy / safe_h, 0.0)

    def turn(vx: np.ndarray, vy: np.ndarray, vz: np.ndarray) -> list[np.ndarray]:
        return [c * vx + s * vy, c * vy - s * vx, vz]

    walls = np.stack(
        [p[:, 2], BOUND_M - p[:, 2], BOUND_M - p[:, 0], BOUND_M + p[:, 0],
         BOUND_M - p[:, 1], BOUND_M + p[:, 1]], axis=1,
    )  # fmt: skip
    columns = [
        *turn(t[:, 0], t[:, 1], t[:, 2]),
        *turn(bzx, bzy, bzz),
        h,
        bxz,
    ]
    out = np.column_stack(
        [
            *columns,
            o[:, 10:16],
            *turn(o[:, 16], o[:, 17], o[:, 18]),
            *turn(o[:, 19], o[:, 20], o[:, 21]),
            o[:, 22:26],
            np.clip(walls, 0.0, WALL_RANGE_M),
        ]
    )
    return out.astype(np.float32)
