"""The acados OCP of :class:`~cf_overtake.mpc.problem.ProblemData`, in labelled blocks.

The model stays in CasADi (the very RK4 of :mod:`cf_overtake.dynamics`, given to acados
as a discrete dynamics expression); the cost, bounds and solver options below make it
the same NLP the IPOPT back-end solves (docs/mpc.md).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from cf_overtake.dynamics import POS
from cf_overtake.mpc.acados_env import acados_template
from cf_overtake.mpc.problem import ProblemData

__all__ = ["build_ocp", "solver_nx", "N_PARAMS", "STAGE0_OFFSET_M"]

_H_UPPER_M2 = 100.0
"""Upper bound of the squared obstacle distance (m^2): inactive (|p| <= 1.5 m keeps the
distance below ~5.2 m; the ellipsoid's weighted form is no larger), but small, since a
huge bound ruins HPIPM's conditioning (measured: 1e9 made every QP hit its iteration
cap)."""

STAGE0_OFFSET_M = np.array([0.0, 0.0, 1.0])
"""Stage 0's obstacle parameter is the current position plus this: stage 0 is fixed by
(3) and carries no keep-out constraint (this acados applies path constraints there), so
its constraint is placed where it is satisfied and inactive (distance^2 = 1 m^2)."""

N_PARAMS = 6
"""Per-stage parameters: obstacle position (3), acceleration disturbance (3)."""


def solver_nx(problem: ProblemData) -> int:
    """Size of the solver's state: the model's, followed, with the change cost
    (``ProblemData.S``), by the scaled control of the stage before (nu)."""
    return problem.nx + (problem.nu if problem.has_change_cost else 0)


def build_ocp(problem: ProblemData, export_dir: Path) -> Any:
    """The ``AcadosOcp`` of the problem in :mod:`cf_overtake.mpc.problem`.

    :param export_dir: absolute folder; the C code goes to ``export_dir/c_generated_code``.
    """
    at = acados_template()
    cfg, N = problem.config, problem.N
    ocp = at.AcadosOcp()

    # ---- model: x = zeta (and, with the change cost, the control before: du_{k-1}),
    #      u = scaled controls, p = (obstacle position (m), acceleration disturbance
    #      (world, m/s^2))
    NX, NU, NXS = problem.nx, problem.nu, solver_nx(problem)
    change = NXS > NX
    x = ca.SX.sym("x", NXS)
    du = ca.SX.sym("du", NU)
    p = ca.SX.sym("p", N_PARAMS)
    obstacle, disturbance = p[:3], p[3:]
    model = at.AcadosModel()
    model.name = f"cf_overtake_{problem.model.value}"
    model.x, model.u, model.p = x, du, p
    x_next = problem.dynamics(x[:NX], du, disturbance)
    model.disc_dyn_expr = ca.vertcat(x_next, du) if change else x_next
    if cfg.obstacle_avoidance:  # (5): the sphere, or the ellipsoid on its scale
        dist2 = problem.keepout_h(x[POS] - obstacle)
        model.con_h_expr = dist2
        model.con_h_expr_e = dist2
    ocp.model = model
    ocp.parameter_values = np.r_[STAGE0_OFFSET_M, np.zeros(3)]

    # ---- objective: linear least squares on (zeta - zeta_trg, du[, du - du_{k-1}]),
    #      terminal Q_N
    NC = NXS - NX  # change terms
    ny = NX + NU + NC
    ocp.cost.cost_type = "LINEAR_LS"
    ocp.cost.cost_type_e = "LINEAR_LS"
    Vx, Vu = np.zeros((ny, NXS)), np.zeros((ny, NU))
    Vx[:NX, :NX] = np.eye(NX)
    Vu[NX : NX + NU] = np.eye(NU)
    W = np.zeros((ny, ny))
    W[:NX, :NX], W[NX : NX + NU, NX : NX + NU] = problem.Q, problem.R
    if change:
        Vx[NX + NU :, NX:] = -np.eye(NU)
        Vu[NX + NU :] = np.eye(NU)
        W[NX + NU :, NX + NU :] = problem.S
    ocp.cost.Vx, ocp.cost.Vu, ocp.cost.W = Vx, Vu, W
    ocp.cost.yref = np.zeros(ny)
    ocp.cost.Vx_e = np.eye(NX, NXS)
    ocp.cost.W_e = problem.Q_terminal
    ocp.cost.yref_e = np.zeros(NX)

    # ---- constraints: x0 (3), control bounds (7), hard positions and soft v/omega (6)
    con = ocp.constraints
    con.x0 = np.zeros(NXS)
    con.idxbu = np.arange(NU)
    con.lbu, con.ubu = problem.du_min, problem.du_max
    idxbx = np.r_[np.arange(NX)[POS], problem.soft_idx]
    xmax = np.r_[np.full(3, problem.position_max), problem.soft_bound]
    n_soft = len(problem.soft_idx)
    for suffix in ("", "_e"):
        setattr(con, "idxbx" + suffix, idxbx)
        setattr(con, "lbx" + suffix, -xmax)
        setattr(con, "ubx" + suffix, xmax)
        setattr(con, "idxsbx" + suffix, np.arange(3, 3 + n_soft))
        for side in ("l", "u"):
            setattr(ocp.cost, f"z{side}{suffix}", np.full(n_soft, cfg.slack_l1))
            setattr(ocp.cost, f"Z{side}{suffix}", np.full(n_soft, cfg.slack_l2))
        if cfg.obstacle_avoidance:
            setattr(con, "lh" + suffix, np.array([problem.keepout_radius_m**2]))
            setattr(con, "uh" + suffix, np.array([_H_UPPER_M2]))

    # ---- solver: one SQP iteration per control step on a partially condensed QP
    opts = ocp.solver_options
    ocp.dims.N = N
    opts.tf = N * cfg.dt_s
    opts.integrator_type = "DISCRETE"
    opts.nlp_solver_type = "SQP_RTI"
    # Exact Hessian, projected to positive definite per stage. Measured: with the
    # Gauss-Newton Hessian the RTI falls into a period-2 cycle (rotor speeds alternating
    # by ~2000 RPM every step, yaw rate +-0.6 rad/s): the report's Q puts almost no weight
    # on attitude (1e-3) and rates (1e-5), where the dynamics' curvature times the large
    # multipliers of the position error is what GN drops. EXACT + PROJECT: 25 RPM/step,
    # closed-loop cost -3 %, for +0.25 ms per solve.
    opts.hessian_approx = "EXACT"
    opts.regularize_method = "PROJECT"
    opts.qp_solver = "PARTIAL_CONDENSING_HPIPM"
    opts.qp_solver_cond_N = max(1, N // 4)
    opts.qp_solver_iter_max = 100
    opts.qp_solver_warm_start = 1
    # Measured on the closed-loop cases (see scripts/benchmark.py): SPEED_ABS with a
    # 1e-5 QP tolerance halves the QP time of the default BALANCE mode, same plans.
    opts.hpipm_mode = "SPEED_ABS"
    opts.qp_tol = 1e-5
    opts.print_level = 0
    ocp.code_export_directory = str(Path(export_dir).resolve() / "c_generated_code")
    return ocp
