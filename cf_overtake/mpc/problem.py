"""The OCP's numbers, shared by every solver back-end: model, weights, bounds, scalings.

Each back-end (IPOPT via Opti, acados) builds the same problem from a
:class:`ProblemData`, so they solve the same NLP and their closed-loop costs compare.

    min   sum_{k<N} 1/2 (|x_k - x_trg|_Q^2 + |du_k - du_ss(d)|_R^2) + 1/2 |x_N - x_trg|_{Q_N}^2
          + sum_{k<N} 1/2 |du_k - du_{k-1}|_S^2 + sum_k (slack_l1 * s_k + 1/2 slack_l2 * s_k^2)
    s.t.  x_0 = x_bar                                                   (3)
          x_{k+1} = F(x_k, u(du_k), d)                    k < N          (4)
          |p_k - o_k|_W^2 >= r_min^2                       1 <= k <= N    (5), hard
          |p_k| <= p_max (hard); |x_soft,k| <= bound + s_k, s_k >= 0       (6)
          du_min <= du_k <= du_max                         k < N          (7)

o_k is the obstacle's predicted position at stage k; (5) is the keep-out sphere of radius
r_min = 3d + margin (W = I) or, with ``keep_out_radii_m``, the ellipsoid of radii
r_i' = r_i + margin, written as sum_i (r_min / r_i')^2 (p - o)_i^2 >= r_min^2 with r_min
the smallest r_i' (:meth:`ProblemData.keepout_h`): the same set as
sum_i ((p - o)_i / r_i')^2 >= 1, on the sphere's scale (m^2). d an estimated constant
acceleration disturbance, du_ss(d) the steady hover control of the model under d
(:meth:`ProblemData.control_reference`; 0, the nominal hover, when
``offset_free_reference`` is off). du_{-1} is the control in flight (the last one
sent) and S the weight on each change (``attitude_change_r_diag``; zero for the rotor
model and by default, the report's OCP): on every stage, not the first alone, so that
the plan does not keep deferring a jump it is charged for only at stage 0. Stage 0
carries no path constraint: its state is fixed by (3). The factor 1/2 is acados'
convention; it does not change the minimiser.

Two models (:class:`cf_overtake.mpc.config.ModelName`):

- ``rotor``: the report's. x = zeta (13), du = (Omega - hover) / control_scale_rpm,
  soft bounds on body velocity and rates.
- ``attitude``: :mod:`cf_overtake.mpc.attitude_model`. x = (p, v world, roll, pitch,
  yaw), du = (roll sp, pitch sp, yaw-rate sp, (T - m g) / (m g)), soft bounds on the
  world velocity.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import casadi as ca
import numpy as np

from cf_overtake.dynamics import NU, NX, RATE, VEL, hover_state, rk4_step
from cf_overtake.mpc.attitude_model import ATT_NU, ATT_NX, ATT_VEL, attitude_rk4_step
from cf_overtake.mpc.config import ModelName, MPCConfig
from cf_overtake.params import DEFAULT_FIRMWARE, CrazyflieParams, FirmwareParams

__all__ = ["ProblemData", "stage_cost"]


@dataclass(frozen=True)
class ProblemData:
    """Numbers of the OCP derived from an :class:`MPCConfig` and the drone's parameters."""

    config: MPCConfig
    params: CrazyflieParams
    firmware: FirmwareParams = field(default=DEFAULT_FIRMWARE)

    @property
    def model(self) -> ModelName:
        """Which model the OCP plans with."""
        return ModelName(self.config.model)

    @property
    def is_rotor(self) -> bool:
        """True for the report's rotor-speed model."""
        return self.model is ModelName.ROTOR

    @property
    def N(self) -> int:
        """Horizon length (-)."""
        return self.config.horizon

    @property
    def nx(self) -> int:
        """State dimension (-)."""
        return NX if self.is_rotor else ATT_NX

    @property
    def nu(self) -> int:
        """Control dimension (-)."""
        return NU if self.is_rotor else ATT_NU

    @property
    def hover_rpm(self) -> float:
        """Rotor speed around which the rotor model's controls are expressed (RPM)."""
        return self.params.hover_rpm

    @property
    def scale_rpm(self) -> float:
        """One unit of the rotor model's scaled control (RPM)."""
        return self.config.control_scale_rpm

    # ------------------------------------------------------------------ dynamics
    @cached_property
    def dynamics(self) -> ca.Function:
        """``F(x, du, d) -> x_next`` in the solver's scaled controls."""
        x = ca.SX.sym("x", self.nx)
        du = ca.SX.sym("du", self.nu)
        d = ca.SX.sym("d", 3)
        if self.is_rotor:
            F = rk4_step(self.params, self.config.dt_s, with_disturbance=True)
            x_next = F(x, self.hover_rpm + self.scale_rpm * du, d)
        else:
            F = attitude_rk4_step(self.params, self.config.dt_s, self.firmware)
            weight = self.params.weight_n
            w = ca.vertcat(du[0], du[1], du[2], weight * (1 + du[3]))
            x_next = F(x, w, d)
        return ca.Function("F_scaled", [x, du, d], [x_next], ["x", "du", "d"], ["x_next"])

    # ------------------------------------------------------------------ bounds
    @property
    def du_min(self) -> np.ndarray:
        """Lower bound of the scaled control (nu,)."""
        if self.is_rotor:
            return np.full(NU, -self.hover_rpm / self.scale_rpm)
        c = self.config
        return np.array([-c.max_tilt_rad, -c.max_tilt_rad, -c.max_yaw_rate_radps, -1.0])

    @property
    def du_max(self) -> np.ndarray:
        """Upper bound of the scaled control (nu,)."""
        if self.is_rotor:
            return np.full(NU, (self.params.rpm_max - self.hover_rpm) / self.scale_rpm)
        c = self.config
        thrust = self.params.thrust_max_n / self.params.weight_n - 1.0
        return np.array([c.max_tilt_rad, c.max_tilt_rad, c.max_yaw_rate_radps, thrust])

    @property
    def position_max(self) -> float:
        """Hard position bound (m)."""
        return self.params.position_bound_m

    @property
    def soft_idx(self) -> np.ndarray:
        """Indices of x with soft bounds: body v and rates (rotor), world v (attitude)."""
        if self.is_rotor:
            return np.r_[np.arange(NX)[VEL], np.arange(NX)[RATE]]
        return np.arange(ATT_NX)[ATT_VEL]

    @property
    def soft_bound(self) -> np.ndarray:
        """Bounds of the soft states, in soft_idx order (m/s, rad/s)."""
        p = self.params
        if self.is_rotor:
            return np.r_[np.full(3, p.velocity_bound_mps), np.full(3, p.rate_bound_radps)]
        return np.full(3, p.velocity_bound_mps)

    @property
    def keepout_radius_m(self) -> float:
        """Radius of the obstacle constraint (5) (m): the sphere's; with an ellipsoid its
        smallest radius (margin included)."""
        return float(self.keepout_radii_m.min())

    @property
    def keepout_radii_m(self) -> np.ndarray:
        """Radii of the keep-out along x, y, z, the margin added to each (3,) (m): 3d +
        margin on every axis (the sphere) unless ``keep_out_radii_m`` is set."""
        c = self.config
        if c.keep_out_radii_m is None:
            return np.full(3, self.params.safety_radius_m + c.safety_margin_m)
        return np.asarray(c.keep_out_radii_m, dtype=float) + c.safety_margin_m

    @property
    def keepout_weights(self) -> np.ndarray:
        """W of (5): (r_min / r_i')^2 per axis (3,) (-); ones for the sphere."""
        return (self.keepout_radius_m / self.keepout_radii_m) ** 2

    def keepout_h(self, offset: Any) -> Any:
        """The left side of (5) for ``offset`` = p - o (m): |offset|^2 for the sphere,
        sum_i W_i offset_i^2 for the ellipsoid (m^2); it must be >= keepout_radius_m^2.
        CasADi in, CasADi out."""
        if self.config.keep_out_radii_m is None:
            return ca.sumsqr(offset)
        w = self.keepout_weights
        return w[0] * offset[0] ** 2 + w[1] * offset[1] ** 2 + w[2] * offset[2] ** 2

    def keepout_scaled_distance(self, offset: np.ndarray) -> float:
        """How far ``offset`` = p - o (m) is from the obstacle in keep-out units (-):
        1 on the (margin-widened) keep-out surface, < 1 inside it."""
        d = np.asarray(offset, dtype=float) / self.keepout_radii_m
        return float(np.sqrt(d @ d))

    # ------------------------------------------------------------------ cost
    @property
    def Q(self) -> np.ndarray:
        """State weight (nx, nx)."""
        c = self.config
        return np.diag(c.q_diag if self.is_rotor else c.attitude_q_diag)

    @property
    def R(self) -> np.ndarray:
        """Weight on the scaled control (nu, nu)."""
        c = self.config
        return np.diag(c.r_diag if self.is_rotor else c.attitude_r_diag)

    @property
    def S(self) -> np.ndarray:
        """Weight on the change of each control from the one before it (nu, nu)."""
        if self.is_rotor:
            return np.zeros((self.nu, self.nu))
        return np.diag(self.config.attitude_change_r_diag)

    @property
    def has_change_cost(self) -> bool:
        """Whether the OCP has the terms 1/2 |du_k - du_{k-1}|_S^2 (S not zero)."""
        return bool(np.any(self.S))

    @property
    def Q_terminal(self) -> np.ndarray:
        """Terminal state weight Q_N (nx, nx)."""
        return self.config.terminal_weight * self.Q

    # ------------------------------------------------------------------ conversions
    def to_physical(self, du: np.ndarray) -> np.ndarray:
        """Scaled controls -> rotor speeds (RPM), or (roll rad, pitch rad, yaw rate
        rad/s, thrust N) for the attitude model."""
        du = np.asarray(du, dtype=float)
        if self.is_rotor:
            return self.hover_rpm + self.scale_rpm * du
        out = du.copy()
        out[..., 3] = self.params.weight_n * (1.0 + du[..., 3])
        return out

    def to_du(self, u: np.ndarray) -> np.ndarray:
        """The inverse of :meth:`to_physical`."""
        u = np.asarray(u, dtype=float)
        if self.is_rotor:
            return (u - self.hover_rpm) / self.scale_rpm
        out = u.copy()
        out[..., 3] = u[..., 3] / self.params.weight_n - 1.0
        return out

    def control_reference(self, disturbance_mps2: Any) -> Any:
        """The scaled control R is measured from: the steady hover of the model under
        the disturbance estimate d (nu,) (offset-free MPC's steady-state target).

        At rest the collective thrust must carry m |g e_z - d|: all four rotors at
        hover_rpm * sqrt(|g e_z - d| / g) (rotor model), or thrust (T - m g) / (m g) =
        |g e_z - d| / g - 1 with zero setpoints (attitude model; a horizontal d would
        also need a tilt, which this reference leaves to the state cost). Zero when
        ``offset_free_reference`` is off (R around the nominal hover, the report's).
        Numbers in, numbers out (np.ndarray); CasADi symbols in, a CasADi column out.
        """
        symbolic = isinstance(disturbance_mps2, ca.SX | ca.MX)
        if not self.config.offset_free_reference:
            return ca.DM.zeros(self.nu) if symbolic else np.zeros(self.nu)
        d = disturbance_mps2 if symbolic else ca.DM(np.asarray(disturbance_mps2, dtype=float))
        g = self.params.gravity_mps2
        ratio = ca.norm_2(ca.vertcat(0, 0, g) - d) / g
        if self.is_rotor:
            ref = ca.repmat(self.hover_rpm * (ca.sqrt(ratio) - 1) / self.scale_rpm, NU, 1)
        else:
            ref = ca.vertcat(0, 0, 0, ratio - 1)
        return ref if symbolic else np.asarray(ref, dtype=float).ravel()

    def target_state(self, target_m: np.ndarray) -> np.ndarray:
        """x_trg: level and motionless at the target position (nx,)."""
        if self.is_rotor:
            return hover_state(target_m)
        return np.r_[np.asarray(target_m, dtype=float), np.zeros(6)]


def stage_cost(
    x: np.ndarray, u: np.ndarray, target_state: np.ndarray, problem: ProblemData
) -> float:
    """The report's stage cost (1) L = |x - x_trg|_Q^2 + |u - u_hov|_R^2 on scaled
    controls (no factor 1/2): what closed-loop costs are summed from. ``u`` physical."""
    dx = np.asarray(x) - target_state
    du = problem.to_du(u)
    return float(dx @ problem.Q @ dx + du @ problem.R @ du)
