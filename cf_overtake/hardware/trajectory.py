"""Trajectories for the high-level commander: poly4d pieces, their memory layout, and
the obstacle drone's path as one.

The firmware's high-level commander flies a *piecewise polynomial* uploaded to its
trajectory memory (``pptraj.h``'s ``struct poly4d``, what cflib's ``Poly4D`` packs):
per piece four polynomials of degree 7 in the time since the piece began (x, y, z in
m, yaw in rad) and the piece's duration (s), 33 little-endian float32s = 132 bytes.
The host writes the pieces to the memory (cflib's ``TrajectoryMemory``), names them
with ``define_trajectory(id, offset, n_pieces)`` and flies them with
``start_trajectory(id, time_scale)``; past its last piece the commander holds the last
piece's end point at rest.

The obstacle's path (:func:`obstacle_path_pieces`) is the scenario's segment at constant
velocity, then a hover at its end (:meth:`~cf_overtake.envs.scenarios.Scenario.obstacle_state`).
A linear ``go_to`` flies exactly that, velocity steps and all: from rest to the path's
velocity at once when the path starts, and to rest at once at its end, which no drone
can follow (its position loop lags, then overshoots). The uploaded path blends both
corners with 7th-order pieces (zero acceleration and jerk at their ends, so the
commander's feed-forward is continuous):

- *start*: from rest at the path's start onto the plan, reached :data:`START_BLEND_S`
  later with its position and velocity (it catches up: faster than the plan in
  between, at most 0.23 x speed x blend behind it);
- *end*: across the corner, from the plan half :data:`END_BLEND_S` before the end to
  the hover point at rest half of it after (it cuts the corner by at most 0.078 x
  speed x blend);
- the constant-velocity piece between is the plan itself; a last piece hovers.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

from cf_overtake.hardware.link import LinkError

if TYPE_CHECKING:
    from cf_overtake.envs.scenarios import Scenario

__all__ = [
    "POLY4D_BYTES",
    "TRAJECTORY_MEMORY_BYTES",
    "START_BLEND_S",
    "MAX_START_ACCEL_MPS2",
    "END_BLEND_S",
    "TrajectoryPiece",
    "TrajectoryCommander",
    "TrajectoryUploadError",
    "powers",
    "seventh_order",
    "pack_pieces",
    "unpack_pieces",
    "evaluate_pieces",
    "obstacle_path_pieces",
]

POLY4D_BYTES = 4 * 8 * 4 + 4
"""One ``struct poly4d``: 4 x 8 float32 coefficients and a float32 duration (bytes)."""
TRAJECTORY_MEMORY_BYTES = 4096
"""The firmware's ``TRAJECTORY_MEMORY_SIZE`` (bytes): 31 poly4d pieces."""
START_BLEND_S = 0.3
"""The shortest start blend (s): from rest onto the plan, at most 0.23 x speed x blend
behind it (0.7 cm at 0.1 m/s), with a peak acceleration of about 5 x speed / blend
(1.7 m/s^2 at 0.1 m/s). Tuned on the virtual Crazyflie's position loop
(docs/two_drones.md §7): 0.3 s halves the largest error of the first 1.5 s against a
linear go-to at 0.1-0.3 m/s; 1 s was worse than the go-to."""
MAX_START_ACCEL_MPS2 = 2.0
"""The start blend is lengthened so that its peak acceleration stays below this (m/s^2,
a 12 degree tilt): 0.75 s at 0.3 m/s."""
END_BLEND_S = 1.0
"""The end blend (s), across the corner: it cuts it by at most 0.078 x speed x blend
(7.8 mm at 0.1 m/s), peak deceleration 1.9 x speed / blend."""
_FORMAT = "<33f"


class TrajectoryUploadError(LinkError):
    """The trajectory could not be written to the drone's memory (or does not fit)."""


def powers(s: float, derivative: int) -> np.ndarray:
    """d^k/ds^k of (1, s, ..., s^7) at s (-)."""
    row = np.zeros(8)
    for n in range(derivative, 8):
        coefficient = 1.0
        for m in range(derivative):
            coefficient *= n - m
        row[n] = coefficient * s ** (n - derivative)
    return row


def seventh_order(
    duration_s: float,
    start: tuple[np.ndarray, np.ndarray, np.ndarray],
    end: tuple[np.ndarray, np.ndarray, np.ndarray],
) -> np.ndarray:
    """The (3, 8) coefficients, per axis, of the degree-7 polynomial in s in [0,
    duration_s] from (position m, velocity m/s, acceleration m/s^2) ``start`` to ``end``
    with zero jerk at both ends (the planner's ``piecewise_plan_7th_order_no_jerk``)."""
    if not duration_s > 0:
        raise ValueError(f"a piece's duration is in s, > 0; got {duration_s}")
    rows = [powers(0.0, k) for k in range(4)] + [powers(duration_s, k) for k in range(4)]
    zero = np.zeros(3)
    values = np.array([*start, zero, *end, zero], dtype=float)  # (8, 3)
    return np.linalg.solve(np.array(rows), values).T


@dataclass(frozen=True)
class TrajectoryPiece:
    """One poly4d piece, yaw held at 0.

    :param duration_s: its length (s), > 0.
    :param coefficients: (3, 8): x, y, z, each of s = time since the piece began
        (m, m/s, ... per power of s).
    """

    duration_s: float
    coefficients: np.ndarray

    def __post_init__(self) -> None:
        c = np.asarray(self.coefficients, dtype=float)
        if c.shape != (3, 8):
            raise ValueError(f"a piece has (3, 8) coefficients (x, y, z); got {c.shape}")
        if not self.duration_s > 0:
            raise ValueError(f"a piece's duration is in s, > 0; got {self.duration_s}")
        object.__setattr__(self, "coefficients", c)
        object.__setattr__(self, "duration_s", float(self.duration_s))

    def evaluate(self, s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position (m), velocity (m/s), acceleration (m/s^2) at s (s) into the piece."""
        c = self.coefficients
        return c @ powers(s, 0), c @ powers(s, 1), c @ powers(s, 2)

    def pack(self) -> bytes:
        """The firmware's ``struct poly4d`` (x, y, z, yaw coefficients, duration)."""
        values = [*self.coefficients.ravel(), *([0.0] * 8), self.duration_s]
        return struct.pack(_FORMAT, *values)

    @classmethod
    def unpack(cls, data: bytes) -> TrajectoryPiece:
        """A piece from its ``struct poly4d`` (the yaw polynomial is dropped)."""
        values = struct.unpack(_FORMAT, bytes(data[:POLY4D_BYTES]))
        return cls(values[32], np.array(values[:24]).reshape(3, 8))


def pack_pieces(pieces: Sequence[TrajectoryPiece]) -> bytes:
    """The pieces as the trajectory memory holds them (bytes); raises if they do not fit."""
    data = b"".join(piece.pack() for piece in pieces)
    if len(data) > TRAJECTORY_MEMORY_BYTES:
        raise TrajectoryUploadError(
            f"{len(pieces)} pieces take {len(data)} bytes; the trajectory memory holds "
            f"{TRAJECTORY_MEMORY_BYTES} ({TRAJECTORY_MEMORY_BYTES // POLY4D_BYTES} pieces)"
        )
    return data


def unpack_pieces(memory: bytes, offset: int, n_pieces: int) -> list[TrajectoryPiece]:
    """``n_pieces`` pieces at byte ``offset`` of a trajectory memory."""
    return [
        TrajectoryPiece.unpack(memory[offset + k * POLY4D_BYTES : offset + (k + 1) * POLY4D_BYTES])
        for k in range(n_pieces)
    ]


def evaluate_pieces(
    pieces: Sequence[TrajectoryPiece], t_s: float, time_scale: float = 1.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position (m), velocity (m/s), acceleration (m/s^2) at t_s (s) since the start, as
    the firmware's ``piecewise_eval`` does: each piece stretched by ``time_scale`` (> 1
    slower); before the start the first piece extrapolated; past the end the last
    piece's end point, at rest."""
    for piece in pieces:
        stretched = piece.duration_s * time_scale
        if t_s <= stretched:
            p, v, a = piece.evaluate(t_s / time_scale)
            return p, v / time_scale, a / time_scale**2
        t_s -= stretched
    last = pieces[-1]
    return last.evaluate(last.duration_s)[0], np.zeros(3), np.zeros(3)


_CATCH_UP_ACCEL = 5.1
"""The start blend's peak acceleration over speed / blend (-), of its polynomial."""


def _line(p0: np.ndarray, v: np.ndarray, duration_s: float) -> TrajectoryPiece:
    coefficients = np.zeros((3, 8))
    coefficients[:, 0], coefficients[:, 1] = p0, v
    return TrajectoryPiece(duration_s, coefficients)


def obstacle_path_pieces(
    scenario: Scenario,
    start_blend_s: float = START_BLEND_S,
    end_blend_s: float = END_BLEND_S,
    hover_s: float = 1.0,
) -> list[TrajectoryPiece]:
    """The scenario's obstacle path as pieces (see the module doc), from its start at
    rest; empty for a static obstacle (nothing to fly).

    :param start_blend_s: the start's blend (s), at least; lengthened to keep its peak
        acceleration below :data:`MAX_START_ACCEL_MPS2`.
    :param end_blend_s: the end's blend (s).
    :param hover_s: the last piece, at rest at the path's end (s).

    Both blends are shortened to fit a short path (each at most a third of it).
    """
    duration = scenario.obstacle_duration_s
    if duration <= 0:
        return []
    start = np.asarray(scenario.obstacle_start_m, dtype=float)
    end = np.asarray(scenario.obstacle_end_m, dtype=float)
    v = np.asarray(scenario.obstacle_velocity_mps, dtype=float)
    speed = float(np.linalg.norm(v))
    first = min(max(start_blend_s, _CATCH_UP_ACCEL * speed / MAX_START_ACCEL_MPS2), duration / 3)
    last = min(end_blend_s, duration / 3)
    zero = np.zeros(3)
    on_plan = start + v * first
    leave = end - v * (last / 2)
    pieces = [TrajectoryPiece(first, seventh_order(first, (start, zero, zero), (on_plan, v, zero)))]
    straight = duration - first - last / 2
    if straight > 1e-6:
        pieces.append(_line(on_plan, v, straight))
    pieces.append(TrajectoryPiece(last, seventh_order(last, (leave, v, zero), (end, zero, zero))))
    pieces.append(_line(end, zero, hover_s))
    return pieces


@runtime_checkable
class TrajectoryCommander(Protocol):
    """A link that can upload a trajectory to the drone's memory and fly it (cflib's
    ``TrajectoryMemory`` and ``high_level_commander.define_trajectory`` /
    ``start_trajectory``)."""

    def upload_trajectory(self, trajectory_id: int, pieces: Sequence[TrajectoryPiece]) -> bool:
        """Write ``pieces`` to the trajectory memory (offset 0) and define them as
        ``trajectory_id``; False if the drone has no trajectory memory; raises
        :class:`TrajectoryUploadError` if the write fails or times out."""

    def start_trajectory(self, trajectory_id: int, time_scale: float = 1.0) -> None:
        """Fly the trajectory ``trajectory_id`` from now, in absolute positions (world,
        m); ``time_scale`` > 1 flies it slower."""
