"""Reward of CfOvertake-v0: the negative of the report's stage cost (1), normalised,
plus a success bonus and collision / crash penalties.

Stage cost (1): L = ||zeta - zeta_trg||_Q^2 + ||u - u_hov||_R^2 with the report's
Q = diag(120, 100, 100, 1e-3, 1e-3, 1e-3, 1, 1, 1, 1, 1e-5, 1e-5, 1e-5) and
R = 0.8 I read **per kRPM^2** (docs/mpc.md §2: on raw RPM it keeps the drone from moving).
The Q entries follow the state order (p, q, v, omega), so the weight 1 falls on qz
and the velocity weights, as printed. zeta_trg = (p_trg, 1, 0, 0, 0, 0, ..., 0).

Each part of L is divided by :data:`COST_NORMALISER`, the position cost at the start
of the ``seed`` scenario (245), so the reward is about -1 per step there and 0 at the
target. The terms (all in ``info``) sum to the reward:

================== ===================================================================
reward_position    -(p - p_trg)^T Q_p (p - p_trg) / 245
reward_attitude    -(q - q_trg)^T Q_q (q - q_trg) / 245   (q with qw >= 0)
reward_velocity    -v^T Q_v v / 245                       (body frame)
reward_rate        -omega^T Q_w omega / 245
reward_control     -0.8 |u - u_hov|^2 / 245               (u in kRPM)
reward_success     +success_bonus on the step the success hold completes
reward_collision   -collision_penalty on a collision with the other drone
reward_crash       -crash_penalty on leaving the position bounds or touching the floor
================== ===================================================================
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from cf_overtake.envs.core import Worlds, columns, positive_w

__all__ = [
    "STAGE_Q",
    "STAGE_R_PER_KRPM2",
    "COST_NORMALISER",
    "REWARD_KEYS",
    "RewardConfig",
    "stage_cost_terms",
    "reward_terms",
]

STAGE_Q = np.array([120.0, 100.0, 100.0, 1e-3, 1e-3, 1e-3, 1.0, 1.0, 1.0, 1.0, 1e-5, 1e-5, 1e-5])
"""The report's Q (section III) on (p, q, v, omega)."""
STAGE_Q.flags.writeable = False

STAGE_R_PER_KRPM2 = 0.8
"""The report's R = 0.8 I, read per kRPM^2 of rotor-speed deviation from hover."""

COST_NORMALISER = float(STAGE_Q[0:3] @ np.square((1.0, 1.0, 0.5)))
"""Position cost of the seed start (0, 0, 0.5) -> (1, 1, 1): 245."""

REWARD_KEYS = (
    "reward_position",
    "reward_attitude",
    "reward_velocity",
    "reward_rate",
    "reward_control",
    "reward_success",
    "reward_collision",
    "reward_crash",
)

_Q = tuple(STAGE_Q.tolist())


@dataclass(frozen=True)
class RewardConfig:
    """Event rewards (dimensionless, in units of the normalised stage cost).

    :param success_bonus: added once, when the success hold completes.
    :param collision_penalty: subtracted on a collision with the other drone.
    :param crash_penalty: subtracted on leaving the bounds or touching the floor. Both
        penalties exceed the cost of a typical flight to the target (~50-100), so ending
        an episode early never pays.
    """

    success_bonus: float = 100.0
    collision_penalty: float = 100.0
    crash_penalty: float = 100.0

    def __post_init__(self) -> None:
        for name in ("success_bonus", "collision_penalty", "crash_penalty"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"{name} must be a number, got {value!r}")
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(
                    f"{name} must be a finite number >= 0 (a bonus or penalty size), got {value!r}"
                )
            object.__setattr__(self, name, float(value))


def stage_cost_terms(
    ego_state: Any, target_m: Any, rotor_rpm: Any, hover_rpm: float
) -> tuple[Worlds, Worlds, Worlds, Worlds, Worlds]:
    """The report's stage cost (1) split into position, attitude, velocity, rate and
    control, of one world (floats) or of n (``(n,)`` arrays, from ``(n, ...)`` inputs).

    :param ego_state: the 13-state (p m, q, v body m/s, omega rad/s) (13,) or (n, 13).
    :param target_m: target position (m) (3,) or (n, 3).
    :param rotor_rpm: rotor speeds applied (RPM) (4,) or (n, 4).
    :param hover_rpm: u_hov (RPM).
    """
    # Per-world values (cf_overtake.envs.core): plain floats for one world, several times
    # faster than NumPy on 13 numbers, and this runs every step.
    px, py, pz, qw, qx, qy, qz, vx, vy, vz, wx, wy, wz = columns(ego_state)
    tx, ty, tz = columns(target_m)
    qw, qx, qy, qz = positive_w(qw, qx, qy, qz)
    q = _Q
    position = q[0] * (px - tx) ** 2 + q[1] * (py - ty) ** 2 + q[2] * (pz - tz) ** 2
    attitude = q[3] * (qw - 1.0) ** 2 + q[4] * qx * qx + q[5] * qy * qy + q[6] * qz * qz
    velocity = q[7] * vx * vx + q[8] * vy * vy + q[9] * vz * vz
    rate = q[10] * wx * wx + q[11] * wy * wy + q[12] * wz * wz
    u0, u1, u2, u3 = columns(rotor_rpm)
    d0, d1, d2, d3 = (
        (u0 - hover_rpm) * 1e-3,
        (u1 - hover_rpm) * 1e-3,
        (u2 - hover_rpm) * 1e-3,
        (u3 - hover_rpm) * 1e-3,
    )
    control = STAGE_R_PER_KRPM2 * (d0 * d0 + d1 * d1 + d2 * d2 + d3 * d3)
    return position, attitude, velocity, rate, control


def reward_terms(
    ego_state: Any,
    target_m: Any,
    rotor_rpm: Any,
    hover_rpm: float,
    *,
    success: bool | np.ndarray,
    collision: bool | np.ndarray,
    crash: bool | np.ndarray,
    config: RewardConfig,
) -> dict[str, Worlds]:
    """Every reward term of the module table, keyed by :data:`REWARD_KEYS`: floats for
    one world, ``(n,)`` arrays for n (the events then ``(n,)`` bool arrays)."""
    costs = stage_cost_terms(ego_state, target_m, rotor_rpm, hover_rpm)
    scale = -1.0 / COST_NORMALISER
    # an event counts 1 when it happened, 0 when not (bools multiply as 1 / 0)
    return {
        "reward_position": costs[0] * scale,
        "reward_attitude": costs[1] * scale,
        "reward_velocity": costs[2] * scale,
        "reward_rate": costs[3] * scale,
        "reward_control": costs[4] * scale,
        "reward_success": config.success_bonus * success,
        "reward_collision": 0.0 - config.collision_penalty * collision,
        "reward_crash": 0.0 - config.crash_penalty * crash,
    }
