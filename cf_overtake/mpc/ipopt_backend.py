"""The OCP as a CasADi Opti NLP solved by IPOPT: the report's method and its baseline.

``ipopt-seed`` rebuilds the Opti problem at every solve, as the report did; ``ipopt``
builds it once and only updates the parameters (a converged reference that is faster).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from cf_overtake.dynamics import POS
from cf_overtake.mpc.backend import SolveRequest
from cf_overtake.mpc.problem import ProblemData
from cf_overtake.mpc.solution import BackendSolution

__all__ = ["IpoptBackend"]


@dataclass
class _OptiHandles:
    opti: ca.Opti
    X: ca.MX
    DU: ca.MX
    S: ca.MX
    x0: ca.MX
    x_trg: ca.MX
    obstacle: ca.MX
    disturbance: ca.MX
    du_prev: ca.MX


def build_opti(problem: ProblemData, max_iter: int, *, expand: bool) -> _OptiHandles:
    """Direct multiple shooting of the OCP in :mod:`cf_overtake.mpc.problem`.

    :param expand: expand the MX graph to SX (faster evaluations, slower to build).
    """
    N, nx, nu = problem.N, problem.nx, problem.nu
    F = problem.dynamics
    opti = ca.Opti()

    # ---- decision variables: states x_0..N, scaled controls du_0..N-1, slacks s_1..N
    X = opti.variable(nx, N + 1)
    DU = opti.variable(nu, N)
    S = opti.variable(len(problem.soft_idx), N)

    # ---- parameters: current state, target state, obstacle position at each stage,
    #      estimated acceleration disturbance (world, m/s^2)
    x0 = opti.parameter(nx)
    x_trg = opti.parameter(nx)
    obstacle = opti.parameter(3, N + 1)
    disturbance = opti.parameter(3)
    du_prev = opti.parameter(nu)  # the control in flight (the change cost's origin)

    # ---- objective (1)-(2), a terminal cost, slack penalties
    Q, R, QN = problem.Q, problem.R, problem.Q_terminal
    cfg = problem.config
    du_ref = problem.control_reference(disturbance)  # steady control under d
    J = 0
    for k in range(N):
        dx = X[:, k] - x_trg
        du = DU[:, k] - du_ref
        J += 0.5 * (ca.bilin(Q, dx, dx) + ca.bilin(R, du, du))
        J += cfg.slack_l1 * ca.sum1(S[:, k]) + 0.5 * cfg.slack_l2 * ca.sumsqr(S[:, k])
    dxN = X[:, N] - x_trg
    J += 0.5 * ca.bilin(QN, dxN, dxN)
    if problem.has_change_cost:  # each control from the one before, the first from du_prev
        for k in range(N):
            change = DU[:, k] - (du_prev if k == 0 else DU[:, k - 1])
            J += 0.5 * ca.bilin(problem.S, change, change)
    opti.minimize(J)

    # ---- dynamics: close the gaps (4)
    for k in range(N):
        opti.subject_to(X[:, k + 1] == F(X[:, k], DU[:, k], disturbance))

    # ---- path constraints (5)-(7), stages 1..N (stage 0 is fixed by (3))
    r2 = problem.keepout_radius_m**2
    soft = problem.soft_bound
    for k in range(1, N + 1):
        p = X[POS, k]
        if cfg.obstacle_avoidance:
            opti.subject_to(problem.keepout_h(p - obstacle[:, k]) >= r2)
        opti.subject_to(opti.bounded(-problem.position_max, p, problem.position_max))
        xs = X[problem.soft_idx.tolist(), k]
        opti.subject_to(xs <= soft + S[:, k - 1])
        opti.subject_to(-xs <= soft + S[:, k - 1])
    opti.subject_to(ca.vec(S) >= 0)
    for k in range(N):
        opti.subject_to(opti.bounded(problem.du_min, DU[:, k], problem.du_max))

    # ---- boundary condition (3)
    opti.subject_to(X[:, 0] == x0)

    opti.solver(
        "ipopt",
        {"print_time": False, "error_on_fail": False, "expand": expand},
        {"print_level": 0, "sb": "yes", "max_iter": max_iter, "tol": 1e-8},
    )
    return _OptiHandles(opti, X, DU, S, x0, x_trg, obstacle, disturbance, du_prev)


class IpoptBackend:
    """IPOPT on the Opti NLP.

    :param problem: the OCP's numbers.
    :param rebuild_each_solve: True is the report's method (``ipopt-seed``).
    """

    def __init__(self, problem: ProblemData, *, rebuild_each_solve: bool) -> None:
        self.problem = problem
        self.rebuild_each_solve = rebuild_each_solve
        self._handles: _OptiHandles | None = None
        if not rebuild_each_solve:
            self._handles = build_opti(problem, problem.config.ipopt_max_iter, expand=True)

    def reset(self) -> None:
        """Nothing to forget: every solve starts from the guess of its request."""

    def solve(self, request: SolveRequest) -> BackendSolution:
        """One NLP solve from the request's initial guess."""
        h = self._handles
        if h is None or self.rebuild_each_solve:
            # The report's method: a fresh Opti (MX graph, not expanded) every step.
            h = build_opti(self.problem, self.problem.config.ipopt_max_iter, expand=False)
        opti = h.opti
        opti.set_value(h.x0, request.x0)
        opti.set_value(h.x_trg, request.x_trg)
        opti.set_value(h.obstacle, request.obstacle.T)
        opti.set_value(h.disturbance, request.disturbance)
        opti.set_value(h.du_prev, request.du_prev)
        opti.set_initial(h.X, request.x_guess.T)
        opti.set_initial(h.DU, request.du_guess.T)
        opti.set_initial(h.S, 0)
        sol: Any = opti.solve()
        stats = opti.stats()
        return BackendSolution(
            success=bool(stats.get("success", False)),
            states=np.asarray(sol.value(h.X)).T.reshape(-1, self.problem.nx),
            du=np.asarray(sol.value(h.DU)).T.reshape(-1, self.problem.nu),
            iterations=int(stats.get("iter_count", -1)),
            message=str(stats.get("return_status", "")),
        )
