"""Realism options of CfOvertake-v0: domain randomisation, observation noise, delays.

The first-order motor lag is MuJoCo actuator dynamics (:mod:`cf_overtake.envs.model`);
the defaults below are the env's: an ideal plant that matches the CasADi model.

=============================== ======= ===============================================
option                          default meaning
=============================== ======= ===============================================
motor_time_constant_s           0.0     rotor lag tau (s); the CF2's is ~0.015-0.03
action_delay_steps              0       the report's tau_t, in control steps
observation_delay_steps         0       the report's tau_r, in control steps
obs_noise_std                   0.0     Gaussian noise on the measured states
randomize                       none    ± fractions of mass, inertia, Ct, Cd per episode
=============================== ======= ===============================================
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any, Generic, TypeVar

import numpy as np

from cf_overtake import quaternion as quat
from cf_overtake.params import CrazyflieParams

__all__ = [
    "DEFAULT_MOTOR_TIME_CONSTANT_S",
    "DomainRandomization",
    "ObservationNoise",
    "DelayLine",
]

DEFAULT_MOTOR_TIME_CONSTANT_S = 0.0
"""No motor lag by default, so the plant is the CasADi model (docs/model.md §3)."""

T = TypeVar("T")


def _non_negative(owner: str, obj: Any) -> None:
    for f in fields(obj):
        value = getattr(obj, f.name)
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(f"{owner}.{f.name} must be a finite number >= 0, got {value!r}")


@dataclass(frozen=True)
class DomainRandomization:
    """Relative half-widths of the per-episode uniform draws: x ~ x0 (1 + U(-f, f)).

    :param mass: of the mass (e.g. 0.1 for ±10 %).
    :param inertia: of Ixx, Iyy, Izz (one common factor, so Ixx = Iyy stays true).
    :param ct: of the thrust coefficient Ct.
    :param cd: of the drag-torque coefficient Cd.
    """

    mass: float = 0.0
    inertia: float = 0.0
    ct: float = 0.0
    cd: float = 0.0

    def __post_init__(self) -> None:
        _non_negative("DomainRandomization", self)
        for f in fields(self):
            if getattr(self, f.name) >= 1.0:
                raise ValueError(f"DomainRandomization.{f.name} must be < 1 (a ± fraction)")

    @classmethod
    def coerce(cls, value: DomainRandomization | Mapping[str, float] | None) -> DomainRandomization:
        """Accept an instance, a mapping such as ``{"mass": 0.1}``, or None (no randomisation)."""
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        if isinstance(value, Mapping):
            unknown = set(value) - {f.name for f in fields(cls)}
            if unknown:
                raise ValueError(
                    f"unknown randomisation key(s) {sorted(unknown)}; "
                    f"choose from {[f.name for f in fields(cls)]}"
                )
            return cls(**{k: float(v) for k, v in value.items()})
        raise TypeError(f"randomize must be a DomainRandomization, a dict or None, got {value!r}")

    @property
    def active(self) -> bool:
        """Whether any parameter is randomised."""
        return any(getattr(self, f.name) > 0 for f in fields(self))

    def sample(self, params: CrazyflieParams, rng: np.random.Generator) -> CrazyflieParams:
        """A randomised copy of ``params`` (four uniform draws, always, for reproducibility)."""
        u = rng.uniform(-1.0, 1.0, 4)
        k_mass, k_inertia, k_ct, k_cd = 1.0 + u * (self.mass, self.inertia, self.ct, self.cd)
        return params.scaled(
            mass_kg=k_mass,
            ixx_kgm2=k_inertia,
            iyy_kgm2=k_inertia,
            izz_kgm2=k_inertia,
            ct_n_per_rpm2=k_ct,
            cd_nm_per_rpm2=k_cd,
        )


@dataclass(frozen=True)
class ObservationNoise:
    """Standard deviations of zero-mean Gaussian noise on the measured states.

    :param position_m: on the ego position (m).
    :param attitude_rad: on the ego attitude, as a random small rotation (rad).
    :param velocity_mps: on the ego body velocity (m/s).
    :param rate_radps: on the ego body rates (rad/s).
    :param obstacle_position_m: on the obstacle position (m).
    :param obstacle_velocity_mps: on the obstacle velocity (m/s).
    """

    position_m: float = 0.0
    attitude_rad: float = 0.0
    velocity_mps: float = 0.0
    rate_radps: float = 0.0
    obstacle_position_m: float = 0.0
    obstacle_velocity_mps: float = 0.0

    def __post_init__(self) -> None:
        _non_negative("ObservationNoise", self)

    @classmethod
    def coerce(cls, value: ObservationNoise | float | None) -> ObservationNoise:
        """An instance as is; a number is the same std for every component (in its unit)."""
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        if isinstance(value, int | float):
            return cls(*(float(value),) * len(fields(cls)))
        raise TypeError(f"obs_noise_std must be a number or an ObservationNoise, got {value!r}")

    @property
    def active(self) -> bool:
        """Whether any component is noisy."""
        return any(getattr(self, f.name) > 0 for f in fields(self))

    def apply(
        self,
        ego_state: np.ndarray,
        obstacle_pos_m: np.ndarray,
        obstacle_vel_mps: np.ndarray,
        rng: np.random.Generator,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Noisy copies of the ego 13-state and the obstacle position and velocity."""
        n = rng.standard_normal(15)
        x = np.array(ego_state, dtype=np.float64)
        x[0:3] += self.position_m * n[0:3]
        x[7:10] += self.velocity_mps * n[3:6]
        x[10:13] += self.rate_radps * n[6:9]
        if self.attitude_rad > 0:
            rotation = self.attitude_rad * n[9:12]
            angle = float(np.linalg.norm(rotation))
            if angle > 0:
                x[3:7] = quat.normalize(
                    quat.multiply(x[3:7], quat.from_axis_angle(rotation, angle))
                )
        pos = np.asarray(obstacle_pos_m, dtype=np.float64) + self.obstacle_position_m * n[12:15]
        vel = np.asarray(
            obstacle_vel_mps, dtype=np.float64
        ) + self.obstacle_velocity_mps * rng.standard_normal(3)
        return x, pos, vel


class DelayLine(Generic[T]):
    """A fixed delay: :meth:`push` returns what was pushed ``steps`` calls ago."""

    def __init__(self, steps: int) -> None:
        if not (isinstance(steps, int | np.integer) and steps >= 0):
            raise ValueError(f"a delay must be a whole number of control steps >= 0, got {steps!r}")
        self.steps = int(steps)
        self._buffer: deque[T] = deque(maxlen=self.steps + 1)

    def reset(self, fill: T) -> None:
        """Forget the past: the next ``steps`` pushes return ``fill``."""
        self._buffer.clear()
        self._buffer.extend([fill] * self.steps)

    def push(self, item: T) -> T:
        """Enter ``item``; return the item of ``steps`` pushes ago."""
        if self.steps == 0:
            return item
        self._buffer.append(item)
        return self._buffer.popleft()
