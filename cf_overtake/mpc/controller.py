"""The MPC: one object, built once, solved every control step.

It validates its inputs, warm-starts the back-end from the shifted previous plan, and
never returns garbage: a failed solve falls back to the shifted previous plan (for at
most ``max_plan_reuse`` steps), then to hover, and says so in the status.
"""

from __future__ import annotations

import time

import numpy as np

from cf_overtake.dynamics import POS
from cf_overtake.mpc.backend import Backend, SolveRequest
from cf_overtake.mpc.config import MPCConfig, SolverName
from cf_overtake.mpc.problem import ProblemData
from cf_overtake.mpc.solution import BackendSolution, MPCSolution, SolveStatus
from cf_overtake.params import DEFAULT_FIRMWARE, DEFAULT_PARAMS, CrazyflieParams, FirmwareParams

__all__ = ["MPC", "make_backend"]


def make_backend(problem: ProblemData) -> Backend:
    """The back-end named by ``problem.config.solver``."""
    match SolverName.parse(problem.config.solver):
        case SolverName.IPOPT_SEED:
            from cf_overtake.mpc.ipopt_backend import IpoptBackend

            return IpoptBackend(problem, rebuild_each_solve=True)
        case SolverName.IPOPT:
            from cf_overtake.mpc.ipopt_backend import IpoptBackend

            return IpoptBackend(problem, rebuild_each_solve=False)
        case SolverName.ACADOS_RTI:
            from cf_overtake.mpc.acados_backend import AcadosRtiBackend

            return AcadosRtiBackend(problem)
        case other:  # pragma: no cover - SolverName.parse already rejects unknown names
            raise ValueError(f"no back-end for solver {other!r}")


def _finite(name: str, value: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or inf: {arr}")
    return arr


class MPC:
    """Nonlinear MPC of the report's OCP (see :mod:`cf_overtake.mpc.problem`).

    :param config: horizon, weights, solver, ...
    :param params: the drone's physical parameters (the model inside the OCP).
    """

    def __init__(
        self,
        config: MPCConfig | None = None,
        params: CrazyflieParams = DEFAULT_PARAMS,
        firmware: FirmwareParams = DEFAULT_FIRMWARE,
    ) -> None:
        self.config = config or MPCConfig()
        self.problem = ProblemData(self.config, params, firmware)
        self.backend: Backend = make_backend(self.problem)
        self._plan_x: np.ndarray | None = None
        self._plan_du: np.ndarray | None = None
        self._reuse = 0

    @property
    def horizon(self) -> int:
        """N (-)."""
        return self.problem.N

    def reset(self) -> None:
        """Forget the previous plan (the next solve is cold)."""
        self._plan_x = self._plan_du = None
        self._reuse = 0
        self.backend.reset()

    def obstacle_stages(self, obstacle_m: np.ndarray | None) -> np.ndarray:
        """Obstacle positions per stage (N+1, 3) from a (3,) or (N+1, 3) input (m)."""
        N = self.horizon
        if obstacle_m is None:
            if self.config.obstacle_avoidance:
                raise ValueError("obstacle_m is required when obstacle_avoidance is on")
            return np.full((N + 1, 3), 1e3)
        arr = np.asarray(obstacle_m, dtype=float)
        if arr.shape == (3,):
            arr = np.tile(arr, (N + 1, 1))
        return _finite("obstacle_m", arr, (N + 1, 3))

    def solve(
        self,
        state: np.ndarray,
        target_m: np.ndarray,
        obstacle_m: np.ndarray | None = None,
        disturbance_mps2: np.ndarray | None = None,
        previous_control: np.ndarray | None = None,
    ) -> MPCSolution:
        """Plan from ``state`` (nx,: 13 rotor, 9 attitude) to hover at ``target_m`` (3,) (m).

        :param obstacle_m: the obstacle's position (3,) or its prediction at each stage
            (N+1, 3) (m); may be None when obstacle avoidance is off.
        :param disturbance_mps2: estimated constant world-frame acceleration disturbance
            (3,) (m/s^2), e.g. from a heavier drone; None = 0 (the report's model).
        :param previous_control: the control in flight, physical (nu,: rotor speeds RPM,
            or roll rad, pitch rad, yaw rate rad/s, thrust N); what the first control's
            change cost (``attitude_change_r_diag``) is measured from. None: the nominal
            hover (the drone at take-off).
        """
        x0 = _finite("state", state, (self.problem.nx,))
        target = _finite("target_m", target_m, (3,))
        obstacle = self.obstacle_stages(obstacle_m)
        disturbance = (
            np.zeros(3)
            if disturbance_mps2 is None
            else _finite("disturbance_mps2", disturbance_mps2, (3,))
        )
        du_prev = (
            np.zeros(self.problem.nu)
            if previous_control is None
            else self.problem.to_du(
                _finite("previous_control", previous_control, (self.problem.nu,))
            )
        )
        x_trg = self.problem.target_state(target)
        t0 = time.perf_counter()

        status, note = SolveStatus.OK, ""
        if self.config.obstacle_avoidance:
            obstacle, status, note = self._clear_the_start(x0, obstacle)
            if status is SolveStatus.INSIDE_KEEPOUT and not note:
                return self._fallback(
                    status, x0, t0, "the drone is at the obstacle's centre: no way out to plan"
                )

        x_guess, du_guess = self._initial_guess(x0)
        try:
            raw = self.backend.solve(
                SolveRequest(x0, x_trg, obstacle, disturbance, x_guess, du_guess, du_prev)
            )
        except RuntimeError as e:  # a solver crash is a failed solve, not an exception
            raw = BackendSolution(False, x_guess, du_guess, -1, f"solver error: {e}")
        if raw.success and np.all(np.isfinite(raw.states)) and np.all(np.isfinite(raw.du)):
            du = np.clip(raw.du, self.problem.du_min, self.problem.du_max)
            self._plan_x, self._plan_du, self._reuse = raw.states, du, 0
            controls = self.problem.to_physical(du)
            return MPCSolution(
                u0=controls[0],
                states=raw.states,
                controls=controls,
                solve_ms=1e3 * (time.perf_counter() - t0),
                status=status,
                iterations=raw.iterations,
                message=f"{raw.message}{note}",
                model=self.problem.model.value,
            )
        return self._fallback(SolveStatus.FALLBACK_SHIFT, x0, t0, raw.message + note)

    # ------------------------------------------------------------------ internals
    def _clear_the_start(
        self, x0: np.ndarray, obstacle: np.ndarray
    ) -> tuple[np.ndarray, SolveStatus, str]:
        """Keep the OCP feasible when the drone is already inside the keep-out radius.

        The predicted obstacle is moved straight away from the drone until the drone
        sits on the (margin-widened) keep-out sphere or ellipsoid: the plan may then not come any
        closer to the true obstacle, and leaves along the way out. Inside the true 3d
        radius the status says so (``inside_keepout``); inside the margin only, it is a
        normal solve. Falling back to hover instead would let the drone coast further in.
        """
        offset = obstacle[0] - x0[POS]
        gap = float(np.linalg.norm(offset))
        scaled = self.problem.keepout_scaled_distance(offset)  # 1 on the keep-out surface
        if scaled >= 1.0:
            return obstacle, SolveStatus.OK, ""
        if gap < 1e-6:
            return obstacle, SolveStatus.INSIDE_KEEPOUT, ""
        # onto the surface (sphere or ellipsoid) plus 1 mm along its smallest radius
        grow = (1.0 + 1e-3 / self.problem.keepout_radius_m) / scaled - 1.0
        shifted = obstacle + grow * offset
        true_radius = self.problem.params.safety_radius_m
        if gap < true_radius:
            return (
                shifted,
                SolveStatus.INSIDE_KEEPOUT,
                (
                    f"; {gap:.3f} m from the obstacle, inside the {true_radius:.3f} m keep-out "
                    "sphere: planning the way out"
                ),
            )
        return shifted, SolveStatus.OK, ""

    def _initial_guess(self, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Shifted previous plan, or hover at x0 when there is none."""
        N = self.horizon
        if self._plan_x is None or self._plan_du is None:
            return np.tile(x0, (N + 1, 1)), np.zeros((N, self.problem.nu))
        x_guess = np.vstack([self._plan_x[1:], self._plan_x[-1:]])
        du_guess = np.vstack([self._plan_du[1:], self._plan_du[-1:]])
        x_guess[0] = x0
        return x_guess, du_guess

    def _fallback(
        self, status: SolveStatus, x0: np.ndarray, t0: float, message: str
    ) -> MPCSolution:
        """Shift the previous plan by one step if it is still usable; else hover."""
        N = self.horizon
        if (
            self._plan_x is not None
            and self._plan_du is not None
            and self._reuse < self.config.max_plan_reuse
        ):
            self._plan_x = np.vstack([self._plan_x[1:], self._plan_x[-1:]])
            self._plan_du = np.vstack([self._plan_du[1:], self._plan_du[-1:]])
            self._reuse += 1
            du = self._plan_du
            states = self._plan_x
            if status is SolveStatus.FALLBACK_SHIFT:
                message = f"{message}; reusing the previous plan ({self._reuse})"
        else:
            if status is SolveStatus.FALLBACK_SHIFT:
                status = SolveStatus.FALLBACK_HOVER
                message = f"{message}; no usable previous plan, hover"
            self._plan_x = self._plan_du = None
            du = np.zeros((N, self.problem.nu))
            states = np.tile(x0, (N + 1, 1))
        controls = self.problem.to_physical(du)
        return MPCSolution(
            u0=controls[0],
            states=states,
            controls=controls,
            solve_ms=1e3 * (time.perf_counter() - t0),
            status=status,
            iterations=-1,
            message=message,
            model=self.problem.model.value,
        )
