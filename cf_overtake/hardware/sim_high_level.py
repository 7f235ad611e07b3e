"""The simulated firmware's high-level commander: planner, take-off, go-to, land, stop.

Written from the behaviour of the Crazyflie firmware's ``planner.c`` and
``crtp_commander_high_level.c`` (and cflib's ``high_level_commander.py`` for the
packets), not from their code:

- a plan is one polynomial of degree 7 per axis from the current (position, velocity,
  acceleration) to a goal, with zero jerk at both ends; take-off and landing go
  vertically from where the last setpoint is to a height, at rest at both ends;
  ``go_to`` starts from the current goal (its velocity and acceleration: a go-to
  issued while moving curves smoothly) and stops at the goal, or, ``linear``, runs at
  the constant velocity (goal - start) / duration;
- states: ``IDLE`` (stopped: the commander wants the motors off), ``FLYING``,
  ``LANDING`` (becomes ``IDLE`` when the landing plan ends, so the motors stop),
  ``DISABLED``; take-off only from ``IDLE``; ``stop`` -> ``IDLE``;
- while stopped or disabled the "last setpoint" follows the state estimate, so the
  next plan starts where the drone is;
- a low-level (CRTP) setpoint has priority 2 over the high-level commander's 1 and
  stops its planner; notify-setpoint-stop hands the priority back
  (:class:`~cf_overtake.hardware.sim_drone.SimFirmware` does the priorities).

Yaw is held at zero (the project's controllers hold it there); the planner's yaw
and trajectories uploaded to memory are not emulated.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np

__all__ = ["PlannerState", "PolynomialPlan", "HighLevelCommander", "HL_COMMAND"]

HL_COMMAND = {"stop": 3, "takeoff": 7, "land": 8, "go_to": 12}
"""The firmware's command codes of the ones emulated (``COMMAND_STOP``,
``COMMAND_TAKEOFF_2``, ``COMMAND_LAND_2``, ``COMMAND_GO_TO_2``)."""


class PlannerState(StrEnum):
    """``TRAJECTORY_STATE_*`` of the firmware's planner."""

    IDLE = "idle"
    FLYING = "flying"
    LANDING = "landing"
    DISABLED = "disabled"


def _powers(s: float, derivative: int) -> np.ndarray:
    """d^k/ds^k of (1, s, ..., s^7) at s."""
    row = np.zeros(8)
    for n in range(derivative, 8):
        coefficient = 1.0
        for m in range(derivative):
            coefficient *= n - m
        row[n] = coefficient * s ** (n - derivative)
    return row


@dataclass(frozen=True)
class PolynomialPlan:
    """One 7th-order polynomial per axis over ``[t0_s, t0_s + duration_s]``.

    :param t0_s: start (firmware time, s).
    :param duration_s: length (s), > 0.
    :param coefficients: (3, 8) per axis, of s = t - t0 (m, m/s, ... per power).
    """

    t0_s: float
    duration_s: float
    coefficients: np.ndarray

    @classmethod
    def between(
        cls,
        t0_s: float,
        duration_s: float,
        start: tuple[np.ndarray, np.ndarray, np.ndarray],
        end: tuple[np.ndarray, np.ndarray, np.ndarray],
    ) -> PolynomialPlan:
        """The plan from (position m, velocity m/s, acceleration m/s^2) ``start`` to
        ``end`` in ``duration_s``, with zero jerk at both ends."""
        if not duration_s > 0:
            raise ValueError(f"a plan's duration is in s, > 0; got {duration_s}")
        rows = [_powers(0.0, k) for k in range(4)] + [_powers(duration_s, k) for k in range(4)]
        matrix = np.array(rows)
        zero = np.zeros(3)
        values = np.array([*start, zero, *end, zero])  # (8, 3)
        return cls(float(t0_s), float(duration_s), np.linalg.solve(matrix, values).T)

    def finished(self, t_s: float) -> bool:
        """The plan has ended at firmware time t_s (s)."""
        return t_s >= self.t0_s + self.duration_s

    def evaluate(self, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position (m), velocity (m/s), acceleration (m/s^2) at t_s (s); once it has
        ended, its last position at rest (a linear plan's velocity stops there)."""
        s = min(max(t_s - self.t0_s, 0.0), self.duration_s)
        c = self.coefficients
        if s >= self.duration_s:
            return c @ _powers(s, 0), np.zeros(3), np.zeros(3)
        return c @ _powers(s, 0), c @ _powers(s, 1), c @ _powers(s, 2)


class HighLevelCommander:
    """The planner's state machine (see the module doc); the firmware calls
    :meth:`goal` at its rate and the position controller flies it."""

    def __init__(self) -> None:
        self.state = PlannerState.IDLE
        self.plan: PolynomialPlan | None = None
        self._last_position = np.zeros(3)
        self._last_velocity = np.zeros(3)

    @property
    def stopped(self) -> bool:
        """IDLE: the commander wants the motors off."""
        return self.state == PlannerState.IDLE

    def tell_state(self, position_m: np.ndarray, velocity_mps: np.ndarray) -> None:
        """The state estimate (world, m and m/s): the last setpoint follows it while
        the planner is stopped or disabled."""
        if self.state in (PlannerState.IDLE, PlannerState.DISABLED):
            self._last_position = np.array(position_m, dtype=float)  # copies
            self._last_velocity = np.array(velocity_mps, dtype=float)

    def takeoff(self, t_s: float, height_m: float, duration_s: float) -> int:
        """Climb vertically to ``height_m`` (m) in ``duration_s`` (s); 1 unless IDLE."""
        if self.state != PlannerState.IDLE:
            return 1
        self._vertical(t_s, height_m, duration_s, PlannerState.FLYING)
        return 0

    def land(self, t_s: float, height_m: float, duration_s: float) -> int:
        """Descend vertically to ``height_m`` (m) in ``duration_s`` (s); 1 if landing."""
        if self.state == PlannerState.LANDING:
            return 1
        self._vertical(t_s, height_m, duration_s, PlannerState.LANDING)
        return 0

    def go_to(
        self,
        t_s: float,
        goal_m: np.ndarray,
        duration_s: float,
        relative: bool = False,
        linear: bool = False,
    ) -> int:
        """Fly to ``goal_m`` (m, world, or relative to the current goal) in ``duration_s``."""
        if self.state in (PlannerState.IDLE, PlannerState.DISABLED):
            start = (self._last_position, self._last_velocity, np.zeros(3))
        else:
            start = self._current(t_s)
        goal = np.asarray(goal_m, dtype=float) + (start[0] if relative else 0.0)
        if linear:
            velocity = (goal - start[0]) / duration_s
            begin, end = (start[0], velocity, np.zeros(3)), (goal, velocity, np.zeros(3))
        else:
            begin, end = start, (goal, np.zeros(3), np.zeros(3))
        self.plan = PolynomialPlan.between(t_s, duration_s, begin, end)
        self.state = PlannerState.FLYING
        return 0

    def stop(self) -> None:
        """``COMMAND_STOP`` (and a low-level setpoint taking over): IDLE, motors off."""
        self.state = PlannerState.IDLE

    def goal(self, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """The setpoint now (m, m/s, m/s^2), or None when stopped or disabled (stopped:
        the motors off); a finished landing stops."""
        landed = self.plan is not None and self.plan.finished(t_s)
        if self.state == PlannerState.LANDING and landed:
            self.state = PlannerState.IDLE
        if self.state not in (PlannerState.FLYING, PlannerState.LANDING) or self.plan is None:
            return None
        position, velocity, accel = self.plan.evaluate(t_s)
        self._last_position, self._last_velocity = position, velocity
        return position, velocity, accel

    def _current(self, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        assert self.plan is not None
        return self.plan.evaluate(t_s)

    def _vertical(self, t_s: float, height_m: float, duration_s: float, state: PlannerState):
        start = self._last_position.copy()
        goal = start.copy()
        goal[2] = height_m
        zero = np.zeros(3)
        self.plan = PolynomialPlan.between(t_s, duration_s, (start, zero, zero), (goal, zero, zero))
        self.state = state
