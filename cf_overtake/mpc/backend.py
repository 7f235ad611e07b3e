"""What a solver back-end offers the :class:`~cf_overtake.mpc.controller.MPC`: one
:class:`SolveRequest` in, one :class:`~cf_overtake.mpc.solution.BackendSolution` out,
and a reset between episodes. ``ipopt_backend`` and ``acados_backend`` implement it."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from cf_overtake.mpc.solution import BackendSolution

__all__ = ["Backend", "SolveRequest"]


@dataclass(frozen=True)
class SolveRequest:
    """One solve of the OCP, in the scaling of :class:`~cf_overtake.mpc.problem.ProblemData`.

    :param x0: the current state (nx,).
    :param x_trg: the target state (nx,).
    :param obstacle: the obstacle's position at each stage (N+1, 3) (m).
    :param disturbance: constant world-frame acceleration disturbance (3,) (m/s^2).
    :param x_guess: initial guess of the states x_0..N (N+1, nx).
    :param du_guess: initial guess of the scaled controls (N, nu).
    :param du_prev: the control in flight, scaled (nu,): what the change cost of the
        first control is measured from (``ProblemData.S``).
    """

    x0: np.ndarray
    x_trg: np.ndarray
    obstacle: np.ndarray
    disturbance: np.ndarray
    x_guess: np.ndarray
    du_guess: np.ndarray
    du_prev: np.ndarray


class Backend(Protocol):
    """A solver back-end."""

    def solve(self, request: SolveRequest) -> BackendSolution:
        """One solve from the request's initial guess."""
        ...

    def reset(self) -> None:
        """Forget what the back-end carries from one solve to the next (the next solve
        is cold)."""
        ...
