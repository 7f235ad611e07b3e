"""The 13-state quadrotor ODE of the report (section II), typos corrected (docs/model.md).

State zeta = (p, q, v, omega) in R^13:

====== ======== ====================================== =====
index  symbol   meaning                                unit
====== ======== ====================================== =====
0-2    p        position, world frame (ENU)            m
3-6    q        attitude quaternion (qw, qx, qy, qz)   -
7-9    v        linear velocity, **body** frame        m/s
10-12  omega    body angular rates                     rad/s
====== ======== ====================================== =====

Control u = (Omega_1..Omega_4), rotor speeds in RPM, rotors numbered as in
:mod:`cf_overtake.params` (M1 front-right, then clockwise seen from above).

Written once with CasADi symbols; the numeric plant, the MPC and the tests call the
same named :class:`casadi.Function` objects. This module knows nothing of MuJoCo,
Gymnasium or torch.
"""

from __future__ import annotations

import math
from typing import Any

import casadi as ca
import numpy as np

from cf_overtake import quaternion as quat
from cf_overtake.params import DEFAULT_PARAMS, CrazyflieParams

__all__ = [
    "NX",
    "NU",
    "POS",
    "QUAT",
    "VEL",
    "RATE",
    "body_wrench",
    "state_derivative",
    "continuous_dynamics",
    "rk4_step",
    "hover_state",
    "hover_control",
]

NX = 13
NU = 4
POS = slice(0, 3)
QUAT = slice(3, 7)
VEL = slice(7, 10)
RATE = slice(10, 13)


def body_wrench(u: Any, params: CrazyflieParams) -> tuple[Any, Any]:
    """Body-frame force F (N) and moment M (N m) of rotor speeds u (RPM), docs/model.md §4."""
    ct, cd = params.ct_n_per_rpm2, params.cd_nm_per_rpm2
    w1, w2, w3, w4 = (u[i] ** 2 for i in range(4))
    lever = params.arm_m * ct / math.sqrt(2.0)
    thrust = ct * (w1 + w2 + w3 + w4)
    mx = lever * (-w1 - w2 + w3 + w4)
    my = lever * (-w1 + w2 + w3 - w4)
    mz = cd * (-w1 + w2 - w3 + w4)
    if isinstance(u, ca.SX | ca.MX | ca.DM):
        return ca.vertcat(0, 0, thrust), ca.vertcat(mx, my, mz)
    return np.array([0.0, 0.0, thrust]), np.array([mx, my, mz])


def state_derivative(
    x: Any, u: Any, params: CrazyflieParams, accel_disturbance: Any | None = None
) -> Any:
    """zeta_dot = f(zeta, u), a CasADi expression (13,).

    p_dot = S(q) v;  q_dot = 1/2 q ⊗ (0, omega);
    v_dot = F/m - S(q)^T g e_z - omega x v (+ S(q)^T d);  omega_dot = J^-1 (M - omega x J omega).

    :param accel_disturbance: optional constant world-frame acceleration d (m/s^2) (3,),
        what an offset-free MPC estimates (e.g. a heavier drone: d_z < 0). None: the
        report's model.
    """
    q = x[QUAT]
    v = x[VEL]
    w = x[RATE]
    S = quat.rotation_matrix(q)
    force, moment = body_wrench(u, params)
    J = ca.diag(ca.vertcat(*params.inertia_kgm2))
    J_inv = ca.diag(ca.vertcat(*(1.0 / i for i in params.inertia_kgm2)))
    gravity_world = ca.vertcat(0, 0, params.gravity_mps2)

    p_dot = S @ v
    q_dot = 0.5 * quat.multiply(q, ca.vertcat(0, w))
    v_dot = force / params.mass_kg - S.T @ gravity_world - ca.cross(w, v)
    if accel_disturbance is not None:
        v_dot = v_dot + S.T @ accel_disturbance
    w_dot = J_inv @ (moment - ca.cross(w, J @ w))
    return ca.vertcat(p_dot, q_dot, v_dot, w_dot)


def continuous_dynamics(params: CrazyflieParams = DEFAULT_PARAMS) -> ca.Function:
    """The ODE as ``f(zeta[13], u[4] RPM) -> zeta_dot[13]``."""
    x = ca.SX.sym("zeta", NX)
    u = ca.SX.sym("u", NU)
    return ca.Function("f", [x, u], [state_derivative(x, u, params)], ["zeta", "u"], ["zeta_dot"])


def rk4_step(
    params: CrazyflieParams = DEFAULT_PARAMS,
    dt_s: float = 0.02,
    substeps: int = 1,
    *,
    with_disturbance: bool = False,
) -> ca.Function:
    """The explicit RK4 step ``F(zeta, u) -> zeta(t + dt_s)`` with u held constant.

    :param dt_s: step length tau_s (s); the report's 20 ms by default.
    :param substeps: RK4 stages of dt_s / substeps each (a finer reference integration).
    :param with_disturbance: ``F(zeta, u, d)`` with a constant world-frame acceleration
        disturbance d (m/s^2) (see :func:`state_derivative`).
    """
    if not (dt_s > 0 and math.isfinite(dt_s)):
        raise ValueError(f"dt_s must be a positive time step in seconds, got {dt_s!r}")
    if substeps < 1:
        raise ValueError(f"substeps must be >= 1, got {substeps!r}")
    x0 = ca.SX.sym("zeta", NX)
    u = ca.SX.sym("u", NU)
    d = ca.SX.sym("d", 3)
    xs = ca.SX.sym("xs", NX)
    f = ca.Function("f", [xs, u, d], [state_derivative(xs, u, params, d)])
    h = dt_s / substeps
    x = x0
    for _ in range(substeps):
        k1 = f(x, u, d)
        k2 = f(x + h / 2 * k1, u, d)
        k3 = f(x + h / 2 * k2, u, d)
        k4 = f(x + h * k3, u, d)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    if with_disturbance:
        return ca.Function("F", [x0, u, d], [x], ["zeta", "u", "d"], ["zeta_next"])
    x = ca.substitute(x, d, ca.DM.zeros(3))
    return ca.Function("F", [x0, u], [x], ["zeta", "u"], ["zeta_next"])


def hover_state(position_m: Any = (0.0, 0.0, 0.5)) -> np.ndarray:
    """Level, motionless state at position_m (m) (13,)."""
    x = np.zeros(NX)
    x[POS] = np.asarray(position_m, dtype=float)
    x[QUAT] = quat.IDENTITY
    return x


def hover_control(params: CrazyflieParams = DEFAULT_PARAMS) -> np.ndarray:
    """All four rotors at the hover speed (RPM) (4,)."""
    return np.full(NU, params.hover_rpm)
