"""Realism options of CfOvertake-v0: domain randomisation, observation noise, delays.

The first-order motor lag is MuJoCo actuator dynamics (:mod:`cf_overtake.envs.model`);
the defaults below are the env's: an ideal plant that matches the CasADi model.

=============================== ======= ===============================================
option                          default meaning
=============================== ======= ===============================================
motor_time_constant_s           0.0     rotor lag tau (s); the CF2's is ~0.015-0.03
action_delay_steps              0       the report's tau_t, in control steps (also the
                                        nominal delay a policy compensates)
action_delay_range_steps        none    (low, high): the episode's action delay drawn
                                        uniformly from the whole numbers low..high
                                        (control steps), overriding action_delay_steps
action_jitter_prob              0.0     per step, the probability that the new command
                                        arrives one step late (the drone keeps the one
                                        it has: a late or lost radio packet)
observation_delay_steps         0       the report's tau_r, in control steps
obs_noise_std                   0.0     Gaussian noise on the measured states: one std
                                        for all, or a dict per component (m, rad, m/s,
                                        rad/s; :class:`ObservationNoise`)
randomize                       none    ± fractions drawn per episode
                                        (:class:`DomainRandomization`): mass, inertia,
                                        Ct, Cd, each motor's strength, the onboard
                                        attitude loop's gains, battery sag
=============================== ======= ===============================================

What an episode drew is :class:`EpisodeConditions` (``env.unwrapped.conditions``): a
privileged teacher reads it, the policy under test does not.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, fields
from functools import cached_property
from typing import Any, Generic, TypeVar

import numpy as np

from cf_overtake import quaternion as quat
from cf_overtake.params import CrazyflieParams

__all__ = [
    "DEFAULT_MOTOR_TIME_CONSTANT_S",
    "REAL_FLIGHT_CONDITIONS",
    "EKF_NOISE_STD",
    "SAG_REFERENCE_S",
    "DomainRandomization",
    "DelayRange",
    "EpisodeConditions",
    "ObservationNoise",
    "DelayLine",
    "check_probability",
    "draw_conditions",
]

DEFAULT_MOTOR_TIME_CONSTANT_S = 0.0
"""No motor lag by default, so the plant is the CasADi model (docs/model.md §3)."""

SAG_REFERENCE_S = 10.0
"""Battery sag is stated as the fraction of thrust lost over this long (s): the
registration's episode length (500 steps at 50 Hz)."""

EKF_NOISE_STD: dict[str, float] = {
    "position_m": 0.002,
    "attitude_rad": 0.005,
    "velocity_mps": 0.01,
    "rate_radps": 0.02,
    "obstacle_position_m": 0.002,
    "obstacle_velocity_mps": 0.01,
}
"""Standard deviations of the onboard EKF's estimate on a Crazyflie with Lighthouse
positioning, per component (docs/conditions.md has the figures and their sources); the
other drone's estimate is as good as the ego's."""

REAL_FLIGHT_CONDITIONS: dict[str, Any] = {
    "action_delay_range_steps": [0, 3],  # a list: the same after a JSON round trip
    "action_jitter_prob": 0.05,
    "randomize": {
        "mass": 0.25,
        "inertia": 0.1,
        "ct": 0.1,
        "attitude_gains": 0.2,
        "battery_sag": 0.05,
    },
    "obs_noise_std": EKF_NOISE_STD,
}
"""Env options of what a real Crazyflie flight varies (docs/conditions.md): the command
latency of 0-3 control steps with late packets, a deck or another battery (mass,
inertia), motors and propellers (Ct, all four together), a retuned onboard PID, the
battery draining, and the estimator's noise. The distilled students train on these.

Not here: a spread between the four motors (``randomize={"motor": f}``). It is a
constant torque on the airframe, which the onboard PID integrates away in attitude mode
but which the rotor-speed expert does not estimate (its offset-free estimate is a
force): measured with ±10 % per motor, the privileged rotor-speed teacher crashed in 3
of 4 training episodes."""

T = TypeVar("T")


def _number(name: str, value: Any) -> float:
    """``value`` as a float, or a ValueError naming the option."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.number):
        raise ValueError(f"{name} must be a number, got {value!r}")
    return float(value)


def _whole(value: Any, name: str) -> int:
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise ValueError(
            f"action_delay_range_steps: {name} must be a whole number of control steps, "
            f"got {value!r}"
        )
    return int(value)


def check_probability(name: str, value: Any) -> float:
    """``value`` as a probability in [0, 1), or a ValueError naming the option."""
    p = _number(name, value)
    if not (math.isfinite(p) and 0.0 <= p < 1.0):
        raise ValueError(f"{name} must be a probability in [0, 1), got {value!r}")
    return p


def _non_negative(owner: str, obj: Any) -> None:
    for f in fields(obj):
        value = getattr(obj, f.name)
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(f"{owner}.{f.name} must be a finite number >= 0, got {value!r}")


@dataclass(frozen=True)
class DomainRandomization:
    """Half-widths of the per-episode uniform draws: x ~ x0 (1 + U(-f, f)).

    :param mass: of the mass (e.g. 0.1 for ±10 %).
    :param inertia: of Ixx, Iyy, Izz (one common factor, so Ixx = Iyy stays true).
    :param ct: of the thrust coefficient Ct (all rotors together).
    :param cd: of the drag-torque coefficient Cd.
    :param motor: of each motor's strength, drawn per rotor (the same command gives a
        weaker or stronger rotor: thrust and reaction torque scale together).
    :param attitude_gains: of the onboard attitude and rate PID gains (one common factor;
        ``control="attitude"`` only, it changes nothing in rotor-speed mode).
    :param battery_sag: the thrust lost over :data:`SAG_REFERENCE_S` (10 s) as the
        battery drains is drawn from U(0, f) (a fraction; e.g. 0.05: up to 5 % less thrust
        after 10 s, linearly in time).
    """

    mass: float = 0.0
    inertia: float = 0.0
    ct: float = 0.0
    cd: float = 0.0
    motor: float = 0.0
    attitude_gains: float = 0.0
    battery_sag: float = 0.0

    def __post_init__(self) -> None:
        _non_negative("DomainRandomization", self)
        for f in fields(self):
            if getattr(self, f.name) >= 1.0:
                raise ValueError(
                    f"DomainRandomization.{f.name} must be < 1 (a fraction), "
                    f"got {getattr(self, f.name)!r}"
                )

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
            return cls(**{k: _number(f"randomize[{k!r}]", v) for k, v in value.items()})
        raise TypeError(f"randomize must be a DomainRandomization, a dict or None, got {value!r}")

    @cached_property  # read at every reset; the instance is frozen
    def active(self) -> bool:
        """Whether any parameter is randomised."""
        return any(getattr(self, f.name) > 0 for f in fields(self))

    @cached_property
    def varies_rotors(self) -> bool:
        """Whether the rotors' gains differ from the drawn Ct's (per motor, or over time)."""
        return self.motor > 0 or self.battery_sag > 0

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

    def sample_extra(self, rng: np.random.Generator) -> tuple[tuple[float, ...], float, float]:
        """The draws beyond :meth:`sample`: each motor's strength factor (4), the attitude
        gain factor and the battery sag per second (1/s). Each is drawn only when its
        option is on, so runs without them keep their random streams."""
        motor = (1.0, 1.0, 1.0, 1.0)
        if self.motor > 0:
            motor = tuple((1.0 + self.motor * rng.uniform(-1.0, 1.0, 4)).tolist())
        gains = 1.0 + self.attitude_gains * rng.uniform(-1.0, 1.0) if self.attitude_gains else 1.0
        sag = (
            self.battery_sag * rng.uniform(0.0, 1.0) / SAG_REFERENCE_S if self.battery_sag else 0.0
        )
        return motor, float(gains), float(sag)


@dataclass(frozen=True)
class DelayRange:
    """The per-episode action delay: a whole number of control steps drawn uniformly
    from ``low`` to ``high`` (both included).

    :param low: shortest delay (control steps, >= 0).
    :param high: longest delay (control steps, >= low).
    """

    low: int
    high: int

    def __post_init__(self) -> None:
        for name in ("low", "high"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 0:
                raise ValueError(
                    f"action_delay_range_steps: {name} must be a whole number of control "
                    f"steps >= 0, got {value!r}"
                )
        if self.high < self.low:
            raise ValueError(
                f"action_delay_range_steps is empty: high {self.high} < low {self.low}"
            )

    @classmethod
    def coerce(cls, value: Any) -> DelayRange | None:
        """None; ``(low, high)``; ``{"low": .., "high": ..}``; or an instance."""
        if value is None or isinstance(value, cls):
            return value
        if isinstance(value, Mapping):
            unknown = set(value) - {"low", "high"}
            if unknown or not {"low", "high"} <= set(value):
                raise ValueError(
                    f"action_delay_range_steps needs the keys 'low' and 'high' (control "
                    f"steps), got {sorted(value)}"
                )
            return cls(_whole(value["low"], "low"), _whole(value["high"], "high"))
        if isinstance(value, list | tuple) and len(value) == 2:
            return cls(_whole(value[0], "low"), _whole(value[1], "high"))
        raise ValueError(
            "action_delay_range_steps must be (low, high) or {'low': .., 'high': ..} in "
            f"control steps, got {value!r}"
        )

    def sample(self, rng: np.random.Generator) -> int:
        """One episode's delay (control steps)."""
        return int(rng.integers(self.low, self.high + 1))


@dataclass(frozen=True)
class EpisodeConditions:
    """What one episode drew: the drone, its motors, its onboard loop and its link.

    :param params: the physical parameters of the episode (mass, inertia, Ct, Cd).
    :param motor_scale: each rotor's strength factor, M1..M4 (-).
    :param attitude_gain_scale: factor on the onboard PID gains (-).
    :param battery_sag_per_s: fraction of thrust lost per second of flight (1/s).
    :param action_delay_steps: the action delay of the episode (control steps).
    :param nominal_params: the nominal drone (the model a policy is built on).
    """

    params: CrazyflieParams
    motor_scale: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    attitude_gain_scale: float = 1.0
    battery_sag_per_s: float = 0.0
    action_delay_steps: int = 0
    nominal_params: CrazyflieParams | None = None

    def thrust_scale(self, time_s: float = 0.0) -> np.ndarray:
        """Each rotor's thrust relative to the drawn Ct at ``time_s`` (4,) (-)."""
        sag = max(0.0, 1.0 - self.battery_sag_per_s * time_s)
        return np.asarray(self.motor_scale) * sag

    def hover_disturbance_mps2(self, time_s: float = 0.0) -> float:
        """Vertical acceleration the nominal model misses at hover (m/s^2): the model's
        hover thrust acting on the true drone, minus gravity (0 for the nominal drone)."""
        nominal = self.nominal_params or self.params
        thrust_ratio = float(np.mean(self.thrust_scale(time_s))) * (
            self.params.ct_n_per_rpm2 / nominal.ct_n_per_rpm2
        )
        return nominal.gravity_mps2 * (thrust_ratio * nominal.mass_kg / self.params.mass_kg - 1.0)

    def to_json(self) -> dict[str, Any]:
        """Plain numbers for logs and cards."""
        nominal = self.nominal_params or self.params
        return {
            "mass_scale": float(self.params.mass_kg / nominal.mass_kg),
            "ct_scale": float(self.params.ct_n_per_rpm2 / nominal.ct_n_per_rpm2),
            "motor_scale": [float(k) for k in self.motor_scale],
            "attitude_gain_scale": float(self.attitude_gain_scale),
            "battery_sag_per_s": float(self.battery_sag_per_s),
            "action_delay_steps": int(self.action_delay_steps),
        }


def draw_conditions(
    nominal: CrazyflieParams,
    randomization: DomainRandomization,
    delay_range: DelayRange | None,
    nominal_delay_steps: int,
    rng: np.random.Generator,
) -> EpisodeConditions:
    """One episode's drone, motors, onboard gains and action delay, drawn from ``rng`` in
    that order (nothing is drawn for an option that is off).

    :param nominal: the nominal drone.
    :param randomization: what is randomised.
    :param delay_range: the action delay's range, or None for ``nominal_delay_steps``.
    :param nominal_delay_steps: the action delay without a range (control steps).
    """
    params = nominal
    motor, gains, sag = (1.0, 1.0, 1.0, 1.0), 1.0, 0.0
    if randomization.active:
        params = randomization.sample(nominal, rng)
        motor, gains, sag = randomization.sample_extra(rng)
    delay = delay_range.sample(rng) if delay_range is not None else nominal_delay_steps
    return EpisodeConditions(params, motor, gains, sag, delay, nominal)  # type: ignore[arg-type]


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
    def coerce(
        cls, value: ObservationNoise | float | Mapping[str, float] | None
    ) -> ObservationNoise:
        """An instance as is; a number is the same std for every component (in its unit);
        a mapping gives components by name (the others 0), e.g. ``{"position_m": 0.002}``."""
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        if isinstance(value, Mapping):
            names = [f.name for f in fields(cls)]
            unknown = set(value) - set(names)
            if unknown:
                raise ValueError(
                    f"unknown obs_noise_std component(s) {sorted(unknown)}; choose from {names}"
                )
            return cls(**{k: _number(f"obs_noise_std[{k!r}]", v) for k, v in value.items()})
        if isinstance(value, int | float) and not isinstance(value, bool):
            return cls(*(float(value),) * len(fields(cls)))
        raise TypeError(
            f"obs_noise_std must be a number, a dict of components or an ObservationNoise, "
            f"got {value!r}"
        )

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
    """A delay: :meth:`push` returns what was pushed ``steps`` calls ago."""

    def __init__(self, steps: int, name: str = "delay") -> None:
        self.name = name
        self.steps = self._checked(steps)
        self._buffer: deque[T] = deque(maxlen=self.steps + 1)

    def _checked(self, steps: Any) -> int:
        if isinstance(steps, bool) or not (isinstance(steps, int | np.integer) and steps >= 0):
            raise ValueError(
                f"{self.name} must be a whole number of control steps >= 0, got {steps!r}"
            )
        return int(steps)

    def reset(self, fill: T, steps: int | None = None) -> None:
        """Forget the past: the next ``steps`` pushes return ``fill`` (``steps``: a new
        length of the delay, else the current one)."""
        if steps is not None and int(steps) != self.steps:
            self.steps = self._checked(steps)
            self._buffer = deque(maxlen=self.steps + 1)
        self._buffer.clear()
        self._buffer.extend([fill] * self.steps)

    def push(self, item: T) -> T:
        """Enter ``item``; return the item of ``steps`` pushes ago."""
        if self.steps == 0:
            return item
        self._buffer.append(item)
        return self._buffer.popleft()
