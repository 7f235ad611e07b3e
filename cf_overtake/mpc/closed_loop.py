"""Closed loop of the MPC on its own model (plant = the same RK4, quaternion
renormalised each step): the report's two cases and a moving obstacle in the way.

The MuJoCo closed loop lives in the env and the evaluator; this one is the model-only
check and the benchmark's workload.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from cf_overtake.dynamics import NX, POS, QUAT, RATE, VEL, hover_state, rk4_step
from cf_overtake.mpc.config import MPCConfig
from cf_overtake.mpc.controller import MPC
from cf_overtake.mpc.problem import stage_cost
from cf_overtake.mpc.solution import SolveStatus

__all__ = ["ClosedLoopCase", "ClosedLoopResult", "CASES", "run_closed_loop", "case_by_name"]

ObstaclePath = Callable[[float], np.ndarray]


def _static(position_m: tuple[float, float, float]) -> ObstaclePath:
    p = np.asarray(position_m, dtype=float)
    return lambda t_s: p


def _linear(
    start_m: tuple[float, float, float], velocity_mps: tuple[float, float, float], stop_s: float
) -> ObstaclePath:
    """Constant velocity from start_m until stop_s (s), then hovering."""
    p0, v = np.asarray(start_m, dtype=float), np.asarray(velocity_mps, dtype=float)
    return lambda t_s: p0 + v * min(max(t_s, 0.0), stop_s)


@dataclass(frozen=True)
class ClosedLoopCase:
    """One closed-loop scenario on the model.

    :param name: key in benchmark JSON.
    :param horizon: N of the MPC.
    :param obstacle_avoidance: impose the keep-out constraint.
    :param obstacle: position of the obstacle at time t (s) (m); None when absent.
    :param duration_s: simulated time (s).
    """

    name: str
    horizon: int
    obstacle_avoidance: bool
    obstacle: ObstaclePath | None
    duration_s: float = 6.0
    start_m: tuple[float, float, float] = (0.0, 0.0, 0.5)
    target_m: tuple[float, float, float] = (1.0, 1.0, 1.0)

    def config(self, base: MPCConfig) -> MPCConfig:
        """base with this case's horizon; avoidance only if both the case and base want it."""
        return base.with_(
            horizon=self.horizon,
            obstacle_avoidance=self.obstacle_avoidance and base.obstacle_avoidance,
        )

    def obstacle_prediction(self, t_s: float, N: int, dt_s: float) -> np.ndarray | None:
        """The obstacle's true positions at the N+1 stages from t_s (N+1, 3) (m)."""
        if self.obstacle is None:
            return None
        return np.array([self.obstacle(t_s + k * dt_s) for k in range(N + 1)])


# With the velocity bound on every body axis, the unconstrained optimal path first climbs
# along the diagonal (s, s, 0.5 + s) until z = 1, then flies level (measured).
_CLIMB_DIR = np.ones(3) / np.sqrt(3.0)

CASES: tuple[ClosedLoopCase, ...] = (
    ClosedLoopCase("seed_N10", horizon=10, obstacle_avoidance=False, obstacle=None),
    ClosedLoopCase(
        "seed_N20_obstacle", horizon=20, obstacle_avoidance=True, obstacle=_static((0.5, 0.5, 0.5))
    ),
    # An overtake: the other drone flies ahead of the ego on the ego's own optimal path,
    # from (0.3, 0.3, 0.8) along the climb diagonal at 0.1 m/s for 3 s, then hovers near
    # the top of the climb: without the constraint the ego would fly through it.
    ClosedLoopCase(
        "moving_obstacle_N20",
        horizon=20,
        obstacle_avoidance=True,
        obstacle=_linear((0.3, 0.3, 0.8), tuple(0.1 * _CLIMB_DIR), stop_s=3.0),
        duration_s=8.0,
    ),
)


def case_by_name(name: str) -> ClosedLoopCase:
    """The case called name; ValueError listing the cases otherwise."""
    for case in CASES:
        if case.name == name:
            return case
    raise ValueError(f"unknown closed-loop case {name!r}; available: {[c.name for c in CASES]}")


@dataclass
class ClosedLoopResult:
    """Trajectories and figures of one closed loop.

    Arrays: ``states`` (T+1, 13), ``controls_rpm`` (T, 4), ``obstacle_m`` (T+1, 3) (NaN
    when absent), ``solve_ms`` (T,), ``statuses`` (T,), ``iterations`` (T,), ``time_s`` (T+1,).
    """

    case: str
    solver: str
    time_s: np.ndarray
    states: np.ndarray
    controls_rpm: np.ndarray
    obstacle_m: np.ndarray
    solve_ms: np.ndarray
    statuses: list[str]
    iterations: np.ndarray
    closed_loop_cost: float
    target_m: np.ndarray
    safety_radius_m: float

    @property
    def final_target_distance_m(self) -> float:
        """|p_T - p_trg| (m)."""
        return float(np.linalg.norm(self.states[-1, POS] - self.target_m))

    @property
    def min_obstacle_distance_m(self) -> float:
        """Smallest centre distance to the obstacle over the run (m); inf without one."""
        d = np.linalg.norm(self.states[:, POS] - self.obstacle_m, axis=1)
        return float(np.nanmin(d)) if np.any(np.isfinite(d)) else float("inf")

    @property
    def failures(self) -> int:
        """Steps whose solve did not succeed (-)."""
        return sum(s != SolveStatus.OK for s in self.statuses)

    def max_bound_excess(self, velocity_bound: float, rate_bound: float, pos_bound: float) -> dict:
        """Largest excess over each bound (0 when kept) (m/s, rad/s, m)."""
        v = np.abs(self.states[:, VEL]).max() - velocity_bound
        w = np.abs(self.states[:, RATE]).max() - rate_bound
        p = np.abs(self.states[:, POS]).max() - pos_bound
        return {"velocity_mps": max(0.0, v), "rate_radps": max(0.0, w), "position_m": max(0.0, p)}


def run_closed_loop(
    case: ClosedLoopCase,
    base_config: MPCConfig | None = None,
    *,
    duration_s: float | None = None,
    mpc: MPC | None = None,
) -> ClosedLoopResult:
    """Fly ``case`` with the MPC on the RK4 model.

    :param base_config: solver, weights, ...; the case sets horizon and obstacle switch.
    :param duration_s: override the case's duration (s), e.g. short runs in tests.
    :param mpc: a prebuilt MPC for this case's configuration (reset before use).
    """
    if mpc is None:
        mpc = MPC(case.config(base_config or MPCConfig()))
    mpc.reset()
    cfg, problem = mpc.config, mpc.problem
    dt, N = cfg.dt_s, cfg.horizon
    steps = round((duration_s if duration_s is not None else case.duration_s) / dt)
    plant = rk4_step(problem.params, dt)
    target = np.asarray(case.target_m, dtype=float)
    x_trg = problem.target_state(target)

    states = np.zeros((steps + 1, NX))
    states[0] = hover_state(case.start_m)
    obstacle = np.full((steps + 1, 3), np.nan)
    controls = np.zeros((steps, 4))
    solve_ms = np.zeros(steps)
    iterations = np.zeros(steps, dtype=int)
    statuses: list[str] = []
    cost = 0.0
    for k in range(steps + 1):
        t = k * dt
        if case.obstacle is not None:
            obstacle[k] = case.obstacle(t)
        if k == steps:
            break
        sol = mpc.solve(states[k], target, case.obstacle_prediction(t, N, dt))
        controls[k] = sol.u0_rpm
        solve_ms[k] = sol.solve_ms
        iterations[k] = sol.iterations
        statuses.append(sol.status.value)
        cost += stage_cost(states[k], sol.u0_rpm, x_trg, problem)
        x = np.asarray(plant(states[k], sol.u0_rpm)).ravel()
        x[QUAT] /= np.linalg.norm(x[QUAT])
        states[k + 1] = x
    return ClosedLoopResult(
        case=case.name,
        solver=cfg.solver,
        time_s=np.arange(steps + 1) * dt,
        states=states,
        controls_rpm=controls,
        obstacle_m=obstacle,
        solve_ms=solve_ms,
        statuses=statuses,
        iterations=iterations,
        closed_loop_cost=cost,
        target_m=target,
        safety_radius_m=problem.keepout_radius_m,
    )
