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

- trajectories (``crtp_commander_high_level.c``'s ``define_trajectory`` and
  ``start_trajectory2``, ``pptraj.c``'s ``piecewise_eval``): the host writes poly4d
  pieces into the 4096-byte trajectory memory (:meth:`HighLevelCommander.write_memory`,
  the memory subsystem's handler), defines a trajectory as (offset, number of pieces)
  of it under an id (31 ids) and starts one: the pieces are flown from the start time,
  each stretched by the time scale, optionally reversed or shifted so that it begins at
  the current setpoint (``relative``); past its end the commander holds the last
  piece's end point at rest, still ``FLYING``. Only the uncompressed poly4d type is
  emulated (a compressed one is refused, ``ENOEXEC``). The firmware points into the
  memory while it flies; here the pieces are read out when the trajectory starts
  (rewriting the memory under a flying trajectory is not emulated).

Yaw is held at zero (the project's controllers hold it there): the planner's yaw, and
the yaw polynomials of an uploaded trajectory, are not emulated.
"""

from __future__ import annotations

import errno
import struct
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from cf_overtake.hardware.trajectory import (
    POLY4D_BYTES,
    TRAJECTORY_MEMORY_BYTES,
    TrajectoryPiece,
    evaluate_pieces,
    powers,
    seventh_order,
    unpack_pieces,
)

__all__ = [
    "PlannerState",
    "PolynomialPlan",
    "PiecewisePlan",
    "HighLevelCommander",
    "HL_COMMAND",
    "NUM_TRAJECTORY_DEFINITIONS",
    "TRAJECTORY_LOCATION_MEM",
    "TRAJECTORY_TYPE_POLY4D",
    "decode_trajectory_command",
]

HL_COMMAND = {
    "stop": 3,
    "start_trajectory": 5,
    "define_trajectory": 6,
    "takeoff": 7,
    "land": 8,
    "go_to": 12,
    "start_trajectory_2": 13,
}
"""The firmware's command codes of the ones emulated (``COMMAND_STOP``,
``COMMAND_START_TRAJECTORY``, ``COMMAND_DEFINE_TRAJECTORY``, ``COMMAND_TAKEOFF_2``,
``COMMAND_LAND_2``, ``COMMAND_GO_TO_2``, ``COMMAND_START_TRAJECTORY_2``)."""
NUM_TRAJECTORY_DEFINITIONS = 31
"""Trajectory ids 0-30 (``NUM_TRAJECTORY_DEFINITIONS``)."""
TRAJECTORY_LOCATION_MEM = 1
"""A trajectory in the trajectory memory (``TRAJECTORY_LOCATION_MEM``; 0 = undefined)."""
TRAJECTORY_TYPE_POLY4D = 0
"""Uncompressed poly4d pieces (``CRTP_CHL_TRAJECTORY_TYPE_POLY4D``; 1 = compressed)."""


class PlannerState(StrEnum):
    """``TRAJECTORY_STATE_*`` of the firmware's planner."""

    IDLE = "idle"
    FLYING = "flying"
    LANDING = "landing"
    DISABLED = "disabled"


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
        return cls(float(t0_s), float(duration_s), seventh_order(duration_s, start, end))

    def finished(self, t_s: float) -> bool:
        """The plan has ended at firmware time t_s (s)."""
        return t_s >= self.t0_s + self.duration_s

    def evaluate(self, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position (m), velocity (m/s), acceleration (m/s^2) at t_s (s); once it has
        ended, its last position at rest (a linear plan's velocity stops there)."""
        s = min(max(t_s - self.t0_s, 0.0), self.duration_s)
        c = self.coefficients
        if s >= self.duration_s:
            return c @ powers(s, 0), np.zeros(3), np.zeros(3)
        return c @ powers(s, 0), c @ powers(s, 1), c @ powers(s, 2)


@dataclass(frozen=True)
class PiecewisePlan:
    """An uploaded trajectory being flown (``pptraj.c``'s ``piecewise_traj``).

    :param t0_s: its start (firmware time, s).
    :param pieces: its poly4d pieces, as read from the trajectory memory.
    :param time_scale: each piece stretched by this (> 1: slower), > 0.
    :param reversed: flown from its end back to its start.
    :param shift_m: added to every position (m): ``relative`` starts it at the setpoint.
    """

    t0_s: float
    pieces: tuple[TrajectoryPiece, ...]
    time_scale: float = 1.0
    reversed: bool = False
    shift_m: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @property
    def duration_s(self) -> float:
        """Its length, stretched (s)."""
        return sum(piece.duration_s for piece in self.pieces) * self.time_scale

    def finished(self, t_s: float) -> bool:
        """Its last piece has ended at firmware time t_s (s)."""
        return t_s >= self.t0_s + self.duration_s

    def evaluate(self, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position (m), velocity (m/s), acceleration (m/s^2) at t_s (s); past its end,
        the end point at rest (reversed: the first piece's start)."""
        t = t_s - self.t0_s
        if not self.reversed:
            p, v, a = evaluate_pieces(self.pieces, t, self.time_scale)
            return p + self.shift_m, v, a
        if t >= self.duration_s:
            return self.pieces[0].evaluate(0.0)[0] + self.shift_m, np.zeros(3), np.zeros(3)
        p, v, a = evaluate_pieces(self.pieces, self.duration_s - t, self.time_scale)
        return p + self.shift_m, -v, a


def decode_trajectory_command(data: bytes) -> tuple | None:
    """A trajectory packet of port 8 (cflib's layouts) as a message for the firmware:
    ``("define_trajectory", id, location, type, offset bytes, n_pieces)`` or
    ``("start_trajectory", id, time_scale, relative, reversed)``; None for any other
    (or a short) packet."""
    command = data[0] if data else -1
    if command == HL_COMMAND["define_trajectory"] and len(data) >= 9:
        _, trajectory_id, location, kind, offset, n_pieces = struct.unpack("<BBBBIB", data[:9])
        return ("define_trajectory", trajectory_id, location, kind, offset, n_pieces)
    if command == HL_COMMAND["start_trajectory"] and len(data) >= 9:
        _, _, relative, reverse, trajectory_id, scale = struct.unpack("<BBBBBf", data[:9])
        return ("start_trajectory", trajectory_id, scale, bool(relative), bool(reverse))
    if command == HL_COMMAND["start_trajectory_2"] and len(data) >= 10:
        _, _, relative, _, reverse, trajectory_id, scale = struct.unpack("<BBBBBBf", data[:10])
        return ("start_trajectory", trajectory_id, scale, bool(relative), bool(reverse))
    return None


class HighLevelCommander:
    """The planner's state machine (see the module doc); the firmware calls
    :meth:`goal` at its rate and the position controller flies it."""

    def __init__(self) -> None:
        self.state = PlannerState.IDLE
        self.plan: PolynomialPlan | PiecewisePlan | None = None
        self._last_position = np.zeros(3)
        self._last_velocity = np.zeros(3)
        self.memory = bytearray(TRAJECTORY_MEMORY_BYTES)
        """The trajectory memory (``trajectories_memory``), written by the host."""
        self.definitions: dict[int, tuple[int, int, int, int]] = {}
        """Trajectory id -> (location, type, offset bytes, n_pieces)."""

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

    # ------------------------------------------------------------------ trajectories
    def write_memory(self, offset: int, data: bytes) -> bool:
        """The memory subsystem's write into the trajectory memory at byte ``offset``;
        False (nothing written) if it does not fit."""
        if offset < 0 or offset + len(data) > len(self.memory):
            return False
        self.memory[offset : offset + len(data)] = data
        return True

    def read_memory(self, offset: int, length: int) -> bytes | None:
        """``length`` bytes of the trajectory memory from ``offset``; None if outside."""
        if offset < 0 or offset + length > len(self.memory):
            return None
        return bytes(self.memory[offset : offset + length])

    def define_trajectory(
        self, trajectory_id: int, location: int, kind: int, offset: int, n_pieces: int
    ) -> int:
        """``COMMAND_DEFINE_TRAJECTORY``: name (offset bytes, n_pieces) of the memory;
        ``ENOEXEC`` for an id past the 31."""
        if not 0 <= trajectory_id < NUM_TRAJECTORY_DEFINITIONS:
            return errno.ENOEXEC
        self.definitions[trajectory_id] = (location, kind, offset, n_pieces)
        return 0

    def start_trajectory(
        self,
        t_s: float,
        trajectory_id: int,
        time_scale: float = 1.0,
        relative: bool = False,
        reversed: bool = False,
    ) -> int:
        """``COMMAND_START_TRAJECTORY_2``: fly the defined trajectory from t_s (s).

        Nothing happens (0) for an undefined id or one not in memory, as in the firmware;
        ``ENOEXEC`` for a compressed trajectory (not emulated) or pieces outside the
        memory, or a time scale that is not > 0 (the firmware would divide by it)."""
        location, kind, offset, n_pieces = self.definitions.get(trajectory_id, (0, 0, 0, 0))
        if location != TRAJECTORY_LOCATION_MEM:
            return 0
        end = offset + n_pieces * POLY4D_BYTES
        if kind != TRAJECTORY_TYPE_POLY4D or n_pieces < 1 or end > len(self.memory):
            return errno.ENOEXEC
        if not time_scale > 0:
            return errno.ENOEXEC
        pieces = tuple(unpack_pieces(bytes(self.memory), offset, n_pieces))
        plan = PiecewisePlan(float(t_s), pieces, float(time_scale), bool(reversed))
        if relative:  # begins where the setpoint is
            begin = plan.evaluate(t_s)[0]
            plan = PiecewisePlan(
                plan.t0_s, pieces, plan.time_scale, plan.reversed, self._last_position - begin
            )
        self.plan = plan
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
