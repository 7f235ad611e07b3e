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
    """The current position is inside the obstacle's 3d keep-out sphere: the plan is the
    way out (no closer to the obstacle than now), or a fallback if there is none."""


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

    Controls are physical: rotor speeds (RPM) for the ``rotor`` model; roll and pitch
    setpoints (rad), yaw-rate setpoint (rad/s) and collective thrust (N) for the
    ``attitude`` model.

    :param u0: the control to apply now (4,).
    :param states: predicted states x_0..N (N+1, nx).
    :param controls: predicted controls u_0..N-1 (N, 4).
    :param solve_ms: wall time of the solve, including parameter updates (ms).
    :param status: a :class:`SolveStatus`.
    :param iterations: solver iterations (SQP/IPOPT), -1 if not applicable.
    :param message: the solver's own word on the outcome.
    :param model: ``"rotor"`` or ``"attitude"``.
    """

    u0: np.ndarray
    states: np.ndarray
    controls: np.ndarray
    solve_ms: float
    status: SolveStatus
    iterations: int
    message: str = ""
    model: str = "rotor"

    @property
    def u0_rpm(self) -> np.ndarray:
        """The first control as rotor speeds (RPM) (rotor model only)."""
        self._require_rotor()
        return self.u0

    @property
    def controls_rpm(self) -> np.ndarray:
        """The planned rotor speeds (N, 4) (RPM) (rotor model only)."""
        self._require_rotor()
        return self.controls

    def _require_rotor(self) -> None:
        if self.model != "rotor":
            raise AttributeError(f"a {self.model}-model plan has no rotor speeds; use u0/controls")

    @property
    def ok(self) -> bool:
        """True when the plan came from a successful solve."""
        return self.status is SolveStatus.OK
