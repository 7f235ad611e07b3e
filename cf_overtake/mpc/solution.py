"""What a solve returns."""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np

__all__ = ["BackendSolution", "MPCSolution", "SolveStatus"]


class SolveStatus(StrEnum):
    """Outcome of :meth:`cf_overtake.mpc.controller.MPC.solve`."""

    OK = "ok"
    """The solver converged (IPOPT) or its QP succeeded (RTI): the plan is the solver's."""
    FALLBACK_SHIFT = "fallback_shift"
    """The solve failed; the first control comes from the previous plan, shifted."""
    FALLBACK_HOVER = "fallback_hover"
    """The solve failed and no usable previous plan was left: hover rotor speeds."""
    INSIDE_KEEPOUT = "inside_keepout"
    """The current position is inside the obstacle's keep-out sphere: no feasible
    plan exists; a fallback control is returned."""


@dataclass(frozen=True)
class BackendSolution:
    """Raw output of one solver back-end call (controls scaled as in ProblemData)."""

    success: bool
    states: np.ndarray
    du: np.ndarray
    iterations: int
    message: str = ""


@dataclass(frozen=True)
class MPCSolution:
    """One MPC step.

    :param u0_rpm: the control to apply now (RPM) (4,).
    :param states: predicted states zeta_0..N (N+1, 13).
    :param controls_rpm: predicted rotor speeds u_0..N-1 (N, 4) (RPM).
    :param solve_ms: wall time of the solve, including parameter updates (ms).
    :param status: a :class:`SolveStatus`.
    :param iterations: solver iterations (SQP/IPOPT), -1 if not applicable.
    :param message: the solver's own word on the outcome.
    """

    u0_rpm: np.ndarray
    states: np.ndarray
    controls_rpm: np.ndarray
    solve_ms: float
    status: SolveStatus
    iterations: int
    message: str = ""

    @property
    def ok(self) -> bool:
        """True when the plan came from a successful solve."""
        return self.status is SolveStatus.OK
