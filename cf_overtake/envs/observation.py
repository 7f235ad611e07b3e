"""The observation of CfOvertake-v0: one pure function, shared by the single and the
batched env (n worlds at once), the hardware wrapper and the policies, so they can never
disagree on the layout.

===== ===================================================== ======= ======= =====
index meaning                                               min     max     unit
===== ===================================================== ======= ======= =====
0-2   ego position p (world)                                -2      2       m
3-5   target minus ego position, p_trg - p (world)          -4      4       m
6-9   ego attitude quaternion (qw, qx, qy, qz), qw >= 0     -1      1       -
10-12 ego linear velocity, **body** frame                   -20     20      m/s
13-15 ego body rates                                        -100    100     rad/s
16-18 obstacle position minus ego position (world)          -4      4       m
19-21 obstacle velocity minus ego velocity (world)          -25     25      m/s
22-25 previous action (normalised)                          -1      1       -
===== ===================================================== ======= ======= =====

Values beyond the bounds are clipped (a drone that far out has already left the
position bounds or tumbled). ``float32``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cf_overtake.envs.core import columns, is_batch, positive_w, rotate_scalars

__all__ = [
    "OBS_SIZE",
    "OBS_LOW",
    "OBS_HIGH",
    "OBS_POS",
    "OBS_TARGET_REL",
    "OBS_QUAT",
    "OBS_VEL",
    "OBS_RATE",
    "OBS_OBST_REL_POS",
    "OBS_OBST_REL_VEL",
    "OBS_PREV_ACTION",
    "build_observation",
    "split_observation",
    "body_to_world",
    "rotate_scalars",
]

OBS_SIZE = 26
OBS_POS = slice(0, 3)
OBS_TARGET_REL = slice(3, 6)
OBS_QUAT = slice(6, 10)
OBS_VEL = slice(10, 13)
OBS_RATE = slice(13, 16)
OBS_OBST_REL_POS = slice(16, 19)
OBS_OBST_REL_VEL = slice(19, 22)
OBS_PREV_ACTION = slice(22, 26)

_BOUNDS = (
    (OBS_POS, 2.0),
    (OBS_TARGET_REL, 4.0),
    (OBS_QUAT, 1.0),
    (OBS_VEL, 20.0),
    (OBS_RATE, 100.0),
    (OBS_OBST_REL_POS, 4.0),
    (OBS_OBST_REL_VEL, 25.0),
    (OBS_PREV_ACTION, 1.0),
)
OBS_HIGH = np.zeros(OBS_SIZE, dtype=np.float32)
for _slice, _bound in _BOUNDS:
    OBS_HIGH[_slice] = _bound
del _slice, _bound
OBS_LOW = -OBS_HIGH
OBS_HIGH.flags.writeable = False
OBS_LOW.flags.writeable = False


def _floats(values: Any) -> list[float]:
    if isinstance(values, np.ndarray):
        return values.tolist()
    return values if isinstance(values, list) else list(values)


def body_to_world(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """S(q) v for a unit quaternion q = (qw, qx, qy, qz) (3,).

    The rotation of :func:`cf_overtake.quaternion.rotate`, written out in scalars because
    it runs every env step.
    """
    w, x, y, z = _floats(q)
    return np.array(rotate_scalars(w, x, y, z, *_floats(v)))


def build_observation(
    ego_state: Any,
    target_m: Any,
    obstacle_pos_m: Any,
    obstacle_vel_mps: Any,
    prev_action: Any,
) -> np.ndarray:
    """The observation vector (float32, 26) of the module table, or the ``(n, 26)``
    observations of n worlds (every argument with a leading axis n).

    :param ego_state: (p world m, q (w, x, y, z) body->world, v body m/s, omega body rad/s)
        (13,) or (n, 13).
    :param target_m: target position, world (m) (3,) or (n, 3).
    :param obstacle_pos_m: obstacle position, world (m) (3,) or (n, 3).
    :param obstacle_vel_mps: obstacle velocity, world (m/s) (3,) or (n, 3).
    :param prev_action: the last action sent, normalised to [-1, 1] (4,) or (n, 4).
    """
    s = columns(ego_state)  # per-world values (:mod:`cf_overtake.envs.core`)
    if len(s) != 13:
        raise ValueError(f"ego_state must have 13 entries (p, q, v, omega), got {len(s)}")
    px, py, pz = s[0], s[1], s[2]
    qw, qx, qy, qz = positive_w(s[3], s[4], s[5], s[6])
    tx, ty, tz = columns(target_m)
    ox, oy, oz = columns(obstacle_pos_m)
    vx, vy, vz = columns(obstacle_vel_mps)
    ex, ey, ez = rotate_scalars(qw, qx, qy, qz, s[7], s[8], s[9])
    values = [px, py, pz, tx - px, ty - py, tz - pz, qw, qx, qy, qz]
    values.extend(s[7:13])
    values += [ox - px, oy - py, oz - pz, vx - ex, vy - ey, vz - ez]
    values.extend(columns(prev_action))
    if len(values) != OBS_SIZE:
        raise ValueError(f"prev_action must have 4 entries, got {len(values) - OBS_SIZE + 4}")
    if is_batch(ego_state):
        obs = np.empty((len(px), OBS_SIZE), dtype=np.float32)
        for k, value in enumerate(values):
            obs[:, k] = value
    else:
        obs = np.array(values, dtype=np.float32)
    np.minimum(obs, OBS_HIGH, out=obs)
    return np.maximum(obs, OBS_LOW, out=obs)


def split_observation(obs: np.ndarray) -> dict[str, np.ndarray]:
    """The inverse of :func:`build_observation` (float64 arrays).

    :returns: ``ego_state`` (13,), ``target`` (3, world m), ``obstacle_pos`` (3, world m),
        ``obstacle_vel`` (3, world m/s), ``prev_action`` (4,).
    """
    o = np.asarray(obs, dtype=np.float64)
    if o.shape != (OBS_SIZE,):
        raise ValueError(f"observation must have shape ({OBS_SIZE},), got {o.shape}")
    p = o[OBS_POS]
    ego_state = np.concatenate((p, o[OBS_QUAT], o[OBS_VEL], o[OBS_RATE]))
    v_world = body_to_world(o[OBS_QUAT], o[OBS_VEL])
    return {
        "ego_state": ego_state,
        "target": p + o[OBS_TARGET_REL],
        "obstacle_pos": p + o[OBS_OBST_REL_POS],
        "obstacle_vel": o[OBS_OBST_REL_VEL] + v_world,
        "prev_action": o[OBS_PREV_ACTION].copy(),
    }
