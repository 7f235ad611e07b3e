"""Reference paths of the host-flown phases: take-off (climb, then move to the start),
landing, and the landing without feedback.

Each is a smoothstep s = 3x^2 - 2x^3 in time, whose peak speed is 1.5 x its mean
speed: a climb of h metres at ``speed`` m/s mean-peak takes 1.5 h / speed seconds.
All positions in the world frame (m), times from the start of the phase (s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["smoothstep", "TakeoffPlan", "landing_reference", "BlindLanding", "plan_blind_landing"]


def smoothstep(tau: float, duration: float) -> tuple[float, float, float]:
    """Progress s = 3x^2 - 2x^3 of x = tau / duration in [0, 1], ds/dtau, d2s/dtau2."""
    x = min(max(tau / duration, 0.0), 1.0)
    return 3 * x**2 - 2 * x**3, 6 * x * (1 - x) / duration, 6 * (1 - 2 * x) / duration**2


@dataclass(frozen=True)
class TakeoffPlan:
    """Climb straight up from ``origin_m`` to the start's height, then move level to it.

    :param origin_m: where the drone sits at the unlock (3,) (m).
    :param start_m: the scenario's start, the hover point of the hand-over (3,) (m).
    :param climb_speed_mps: peak-over-1.5 climb speed (m/s).
    :param transit_speed_mps: peak-over-1.5 horizontal speed (m/s).
    """

    origin_m: np.ndarray
    start_m: np.ndarray
    climb_speed_mps: float
    transit_speed_mps: float

    @property
    def climb_s(self) -> float:
        """Duration of the climb (s)."""
        climb = max(float(self.start_m[2] - self.origin_m[2]), 0.0)
        return 1.5 * climb / self.climb_speed_mps

    @property
    def transit_s(self) -> float:
        """Duration of the level move to the start (s)."""
        distance = float(np.linalg.norm(self.start_m[:2] - self.origin_m[:2]))
        return 1.5 * distance / self.transit_speed_mps

    @property
    def duration_s(self) -> float:
        """Climb plus transit (s): when the reference rests at the start."""
        return self.climb_s + self.transit_s

    def budget_s(self, settle_s: float, margin_s: float) -> float:
        """Time allowed to reach the settled hover at the start (s): the planned path,
        the settling time and a margin for the controller to catch up."""
        return self.duration_s + settle_s + margin_s

    def reference(self, tau: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position (m), velocity (m/s), acceleration (m/s^2) at tau s into the take-off."""
        origin, start = np.asarray(self.origin_m, float), np.asarray(self.start_m, float)
        ref, vel, acc = start.copy(), np.zeros(3), np.zeros(3)
        climb = max(float(start[2] - origin[2]), 0.0)
        horizontal = start[:2] - origin[:2]
        if tau < self.climb_s:
            s, ds, dds = smoothstep(tau, self.climb_s)
            ref = np.array([origin[0], origin[1], origin[2] + s * climb])
            vel[2], acc[2] = ds * climb, dds * climb
        elif tau < self.duration_s:
            s, ds, dds = smoothstep(tau - self.climb_s, self.transit_s)
            ref = np.array([*(origin[:2] + s * horizontal), start[2]])
            vel[:2], acc[:2] = ds * horizontal, dds * horizontal
        return ref, vel, acc


def landing_reference(
    origin_m: np.ndarray, ground_z_m: float, tau: float, speed_mps: float, min_duration_s: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    """Descend from ``origin_m`` to ``ground_z_m``; past the end, press 5 cm into the floor.

    :returns: position (m), velocity (m/s), acceleration (m/s^2), and whether the
        descent is over.
    """
    drop = max(float(origin_m[2]) - ground_z_m, 0.0)
    duration = max(1.5 * drop / speed_mps, min_duration_s)
    s, ds, dds = smoothstep(tau, duration)
    ref = np.array([origin_m[0], origin_m[1], origin_m[2] - s * drop])
    vel, acc = np.array([0.0, 0.0, -ds * drop]), np.array([0.0, 0.0, -dds * drop])
    over = tau > duration
    if over:
        ref[2] = ground_z_m - 0.05
    return ref, vel, acc, over


@dataclass(frozen=True)
class BlindLanding:
    """An open-loop landing: brake, change the sink rate, descend, motors off.

    Times from ``t0_s`` (s); ``brake_x``/``brake_y`` the world direction of the braking
    tilt; ``thrust_factor`` of the hover thrust until ``accel_s``.
    """

    t0_s: float
    brake_s: float
    brake_x: float
    brake_y: float
    accel_s: float
    thrust_factor: float
    end_s: float


def plan_blind_landing(
    t0_s: float,
    height_m: float,
    velocity_world_mps: np.ndarray,
    ground_z_m: float,
    descent_mps: float,
    brake_tilt_rad: float,
    gravity_mps2: float,
) -> BlindLanding:
    """Plan a landing without feedback from a dead-reckoned height and velocity.

    Level hover keeps the velocity the drone had. Brake the horizontal velocity with a
    tilt against it; change the vertical velocity to ``-descent_mps`` with 85 % / 115 %
    of the hover thrust (+-0.15 g); descend at that speed to the floor; motors off.
    """
    v = np.asarray(velocity_world_mps, dtype=float)
    speed_h = float(np.linalg.norm(v[:2]))
    brake_s = speed_h / (gravity_mps2 * math.tan(brake_tilt_rad))
    direction = -v[:2] / speed_h if speed_h > 1e-6 else np.zeros(2)
    dv = -descent_mps - float(v[2])  # wanted change of vz (m/s)
    accel = 0.15 * gravity_mps2
    accel_s = abs(dv) / accel
    z_after = height_m + v[2] * accel_s + 0.5 * math.copysign(accel, dv) * accel_s**2
    cruise_s = max(z_after - ground_z_m, 0.0) / descent_mps
    return BlindLanding(
        t0_s=t0_s,
        brake_s=brake_s,
        brake_x=float(direction[0]),
        brake_y=float(direction[1]),
        accel_s=accel_s,
        thrust_factor=0.85 if dv < 0 else 1.15,
        end_s=accel_s + cruise_s + 0.3,
    )
