"""The real-time solver: acados SQP-RTI with partial-condensing HPIPM on the same OCP.

Three parts, one module each: the OCP export (:mod:`cf_overtake.mpc.acados_ocp`), the
build cache (:mod:`cf_overtake.mpc.acados_cache`: generated and compiled once per
problem, safe for processes building at once) and the fast I/O on the solver's memory
(:mod:`cf_overtake.mpc.acados_io`). This module joins them into the back-end the
:class:`~cf_overtake.mpc.controller.MPC` calls.
"""

from __future__ import annotations

import numpy as np

from cf_overtake.dynamics import POS
from cf_overtake.mpc.acados_cache import cache_root, load_solver
from cf_overtake.mpc.acados_io import FastIO
from cf_overtake.mpc.acados_ocp import N_PARAMS, STAGE0_OFFSET_M, solver_nx
from cf_overtake.mpc.backend import SolveRequest
from cf_overtake.mpc.problem import ProblemData
from cf_overtake.mpc.solution import BackendSolution

__all__ = ["AcadosRtiBackend", "cache_root", "N_PARAMS"]


class AcadosRtiBackend:
    """``rti_iterations`` real-time iterations per solve (``rti_warmup_iterations``
    after a reset).

    :param problem: the OCP's numbers; its solver is loaded from the build cache (built
        there first if missing). ``built_solver`` tells whether this call compiled it.
    """

    def __init__(self, problem: ProblemData) -> None:
        self.problem = problem
        self._solver, self.built_solver = load_solver(problem)
        # with the change cost the solver's state ends with the control before (acados_ocp)
        self._nx_solver = solver_nx(problem)
        self._io = FastIO(self._solver, problem.N, self._nx_solver, problem.nu)
        # acados multiplies each stage cost by its time step (0.02 s) but not the terminal
        # cost; undo that so the OCP is exactly the one IPOPT solves (measured: with the
        # scaling the terminal cost weighed 50x more and the first controls saturated).
        one = np.ones(1)
        for k in range(problem.N):
            self._io.set_cost(k, b"scaling", one)
        self._first = True
        self._yref_target: np.ndarray | None = None

    def reset(self) -> None:
        """The next solve starts cold: solver memory cleared, warm-up iterations.

        Measured (DAgger labelling): after a run of failed QPs every later solve of the
        same acados solver failed too, across episodes, until its memory was reset.
        """
        self._solver.reset()
        self._first = True

    def _set_target(self, x_trg: np.ndarray, disturbance: np.ndarray) -> None:
        """yref of every stage: the target state and the steady control under the
        disturbance estimate (``ProblemData.control_reference``); only when they changed."""
        p = self.problem
        change = np.zeros(p.nu if p.has_change_cost else 0)  # du_k - du_{k-1}: towards 0
        yref = np.ascontiguousarray(np.r_[x_trg, p.control_reference(disturbance), change])
        if self._yref_target is not None and np.array_equal(self._yref_target, yref):
            return
        for k in range(self.problem.N):
            self._io.set_cost(k, b"yref", yref)
        self._io.set_cost(self.problem.N, b"yref", np.ascontiguousarray(x_trg, dtype=float))
        self._yref_target = yref

    def solve(self, request: SolveRequest) -> BackendSolution:
        """One RTI step (preparation + feedback) from the request's initial guess."""
        io = self._io
        self._set_target(request.x_trg, request.disturbance)
        nx = self.problem.nx
        io.x_in[:, :nx] = request.x_guess
        if self._nx_solver > nx:  # stage k's control before: du_prev, then the guess's
            io.x_in[0, nx:] = request.du_prev
            io.x_in[1:, nx:] = request.du_guess
        io.u_in[:] = request.du_guess
        io.p_in[:, :3] = request.obstacle
        io.p_in[0, :3] = request.x0[POS] + STAGE0_OFFSET_M
        io.p_in[:, 3:] = request.disturbance
        io.x0[:nx] = request.x0
        io.x0[nx:] = request.du_prev[: self._nx_solver - nx]
        io.push()
        config = self.problem.config
        n_iter = config.rti_warmup_iterations if self._first else config.rti_iterations
        status = 0
        for _ in range(n_iter):
            status = self._solver.solve()
            if status not in (0, 2):
                break
        self._first = False
        io.pull()
        if status not in (0, 2):  # a failed QP leaves the solver's memory unusable
            self._solver.reset()
            self._first = True
        X, U = io.x_out[:, :nx].copy(), io.u_out.copy()
        ok = status in (0, 2) and bool(np.all(np.isfinite(X)) and np.all(np.isfinite(U)))
        return BackendSolution(
            success=ok, states=X, du=U, iterations=n_iter, message=f"acados status {status}"
        )
