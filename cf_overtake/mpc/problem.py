"""The OCP's numbers, shared by every solver back-end: weights, bounds, scalings.

Each back-end (IPOPT via Opti, acados) builds the same problem from a
:class:`ProblemData`, so they solve the same NLP and their closed-loop costs compare.

    min   sum_{k<N} 1/2 (|zeta_k - zeta_trg|_Q^2 + |du_k|_R^2) + 1/2 |zeta_N - zeta_trg|_{Q_N}^2
          + sum_k (slack_l1 * s_k + 1/2 slack_l2 * s_k^2)
    s.t.  zeta_0 = zeta_bar                                             (3)
          zeta_{k+1} = F(zeta_k, hover + scale * du_k)      k < N          (4)
          |p_k - o_k|^2 >= r^2                                 1 <= k <= N  (5), hard
          |p_k| <= p_max (hard); |v_k|, |omega_k| <= bound + s_k, s_k >= 0  (6)
          0 <= hover + scale * du_k <= U_max                  k < N          (7)

o_k is the obstacle's predicted position at stage k. Stage 0 carries no path
constraint: its state is fixed by (3). The factor 1/2 is acados' convention; it does
not change the minimiser.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cf_overtake.dynamics import NU, NX, RATE, VEL, hover_state
from cf_overtake.mpc.config import MPCConfig
from cf_overtake.params import CrazyflieParams

__all__ = ["ProblemData", "SOFT_STATE_IDX", "stage_cost"]

SOFT_STATE_IDX = np.r_[np.arange(NX)[VEL], np.arange(NX)[RATE]]
"""Indices of zeta with soft bounds: body velocity and body rates."""


@dataclass(frozen=True)
class ProblemData:
    """Numbers of the OCP derived from an :class:`MPCConfig` and the drone's parameters."""

    config: MPCConfig
    params: CrazyflieParams

    @property
    def N(self) -> int:
        """Horizon length (-)."""
        return self.config.horizon

    @property
    def hover_rpm(self) -> float:
        """Rotor speed around which the controls are expressed (RPM)."""
        return self.params.hover_rpm

    @property
    def scale_rpm(self) -> float:
        """One unit of the solver's control (RPM)."""
        return self.config.control_scale_rpm

    @property
    def du_min(self) -> np.ndarray:
        """Lower bound of the scaled control, from Omega >= 0 (4,)."""
        return np.full(NU, -self.hover_rpm / self.scale_rpm)

    @property
    def du_max(self) -> np.ndarray:
        """Upper bound of the scaled control, from Omega <= U_max (4,)."""
        return np.full(NU, (self.params.rpm_max - self.hover_rpm) / self.scale_rpm)

    @property
    def position_max(self) -> float:
        """Hard position bound (m)."""
        return self.params.position_bound_m

    @property
    def soft_bound(self) -> np.ndarray:
        """Bounds on |v| (m/s) and |omega| (rad/s), the soft ones, in SOFT_STATE_IDX order (6,)."""
        p = self.params
        return np.r_[np.full(3, p.velocity_bound_mps), np.full(3, p.rate_bound_radps)]

    @property
    def keepout_radius_m(self) -> float:
        """Radius of the obstacle constraint (5) (m)."""
        return self.params.safety_radius_m + self.config.safety_margin_m

    @property
    def Q(self) -> np.ndarray:
        """State weight (13, 13)."""
        return np.diag(self.config.q_diag)

    @property
    def R(self) -> np.ndarray:
        """Weight on the scaled control (4, 4)."""
        return np.diag(self.config.r_diag)

    @property
    def Q_terminal(self) -> np.ndarray:
        """Terminal state weight Q_N (13, 13)."""
        return self.config.terminal_weight * self.Q

    def to_rpm(self, du: np.ndarray) -> np.ndarray:
        """Scaled control deviation -> rotor speeds (RPM)."""
        return self.hover_rpm + self.scale_rpm * np.asarray(du)

    def to_du(self, u_rpm: np.ndarray) -> np.ndarray:
        """Rotor speeds (RPM) -> scaled control deviation."""
        return (np.asarray(u_rpm) - self.hover_rpm) / self.scale_rpm

    def target_state(self, target_m: np.ndarray) -> np.ndarray:
        """zeta_trg: level and motionless at the target position (13,)."""
        return hover_state(target_m)


def stage_cost(
    x: np.ndarray, u_rpm: np.ndarray, target_state: np.ndarray, problem: ProblemData
) -> float:
    """The report's stage cost (1) L = |zeta - zeta_trg|_Q^2 + |u - u_hov|_R^2, R per
    control_scale_rpm^2 (no factor 1/2): what closed-loop costs are summed from."""
    dx = np.asarray(x) - target_state
    du = problem.to_du(u_rpm)
    return float(dx @ problem.Q @ dx + du @ problem.R @ du)
