"""Scenarios of CfOvertake-v0: where the ego starts, where it must go, how the other drone moves.

The obstacle drone flies a straight line at constant velocity for
``obstacle_duration_s`` seconds, then hovers where it stopped. Its true motion is
:meth:`Scenario.obstacle_state`, so a privileged planner can predict it exactly.

========== ============================================================================
name       what happens
========== ============================================================================
seed       the report's: start (0, 0, 0.5), target (1, 1, 1), static obstacle at
           (0.5, 0.5, 0.5) (not actually in the way: the optimal path passes ~0.43 m
           from it, FACTS.md §1)
overtake   the obstacle starts 0.35 m ahead of the ego on the start→target line and
           flies towards the target at 0.10 m/s (the ego can do ~0.37 m/s along that
           line), then hovers on the line 0.55 m before the target: the ego must pass it
crossing   the obstacle crosses the start→target line at its midpoint, horizontally and
           at right angles, at 0.12 m/s, 2.5 s after the start (about when the ego gets
           there), then hovers 0.3 m beyond the line
random     start, target and obstacle motion drawn from the seeded generator within the
           bounds, keeping >= 0.35 m between the obstacle's path and the start / target;
           the obstacle passes close to the straight path about when the ego gets there
========== ============================================================================
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from functools import cache
from typing import Any

import numpy as np

from cf_overtake.params import DEFAULT_PARAMS

__all__ = ["Scenario", "SCENARIO_NAMES", "make_scenario", "scenario_field_names"]

Vector3 = tuple[float, float, float]

SCENARIO_NAMES: tuple[str, ...] = ("seed", "overtake", "crossing", "random")
"""The named scenarios of :func:`make_scenario`."""

_BOUND_M = DEFAULT_PARAMS.position_bound_m
_MIN_Z_M = 0.0
_CLEARANCE_M = 0.35  # obstacle path <-> start / target in the random scenario (m)
_EGO_CRUISE_MPS = 0.35  # rough ego speed along a diagonal under |v_i| <= 0.25 m/s (m/s)
_RANDOM_BOX_M = ((-1.2, 1.2), (-1.2, 1.2), (0.3, 1.3))


def _vector3(name: str, value: Any) -> Vector3:
    array = np.asarray(value, dtype=float)
    if array.shape != (3,) or not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be 3 finite numbers (m or m/s), got {value!r}")
    return (float(array[0]), float(array[1]), float(array[2]))


def _check_in_bounds(name: str, p: Vector3) -> None:
    if max(abs(c) for c in p) > _BOUND_M or p[2] <= _MIN_Z_M:
        raise ValueError(f"{name} = {p} must lie within |p_i| <= {_BOUND_M} m with z > 0")


@dataclass(frozen=True)
class Scenario:
    """One episode's geometry.

    :param start_m: ego start position, hovering level (world, m).
    :param target_m: position to reach (world, m).
    :param obstacle_start_m: obstacle drone position at t = 0 (world, m).
    :param obstacle_velocity_mps: obstacle velocity while it moves (world, m/s).
    :param obstacle_duration_s: how long it moves before hovering (s); 0 = static.
    :param name: label of the scenario (for logs).
    """

    start_m: Vector3
    target_m: Vector3
    obstacle_start_m: Vector3
    obstacle_velocity_mps: Vector3 = (0.0, 0.0, 0.0)
    obstacle_duration_s: float = 0.0
    name: str = "custom"

    def __post_init__(self) -> None:
        for f in ("start_m", "target_m", "obstacle_start_m", "obstacle_velocity_mps"):
            object.__setattr__(self, f, _vector3(f, getattr(self, f)))
        duration = float(self.obstacle_duration_s)
        if not (math.isfinite(duration) and duration >= 0):
            raise ValueError(f"obstacle_duration_s must be >= 0 seconds, got {duration!r}")
        object.__setattr__(self, "obstacle_duration_s", duration)
        for f in ("start_m", "target_m", "obstacle_start_m"):
            _check_in_bounds(f, getattr(self, f))
        _check_in_bounds("the obstacle's final position", self.obstacle_end_m)

    @property
    def obstacle_end_m(self) -> Vector3:
        """Where the obstacle hovers once it stops (world, m)."""
        (sx, sy, sz), (vx, vy, vz) = self.obstacle_start_m, self.obstacle_velocity_mps
        d = self.obstacle_duration_s
        return (sx + vx * d, sy + vy * d, sz + vz * d)

    def obstacle_state(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """The obstacle's true position (m) and velocity (m/s), world frame, at time t_s (s)."""
        tau = min(max(t_s, 0.0), self.obstacle_duration_s)
        (sx, sy, sz), (vx, vy, vz) = self.obstacle_start_m, self.obstacle_velocity_mps
        position = np.array((sx + vx * tau, sy + vy * tau, sz + vz * tau))
        if t_s < self.obstacle_duration_s:
            return position, np.array((vx, vy, vz))
        return position, np.zeros(3)

    def with_overrides(self, **overrides: Any) -> Scenario:
        """A copy with fields replaced; unknown names raise ``ValueError`` listing the fields."""
        unknown = set(overrides) - set(scenario_field_names())
        if unknown:
            raise ValueError(
                f"unknown scenario field(s) {sorted(unknown)}; choose from {scenario_field_names()}"
            )
        return replace(self, **overrides)


def scenario_field_names() -> tuple[str, ...]:
    """Names of the :class:`Scenario` fields that overrides may set."""
    return tuple(f.name for f in fields(Scenario))


@cache  # deterministic and frozen: build once
def _seed() -> Scenario:
    return Scenario((0.0, 0.0, 0.5), (1.0, 1.0, 1.0), (0.5, 0.5, 0.5), name="seed")


def _line(start: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, float]:
    delta = target - start
    length = float(np.linalg.norm(delta))
    return delta / length, length


@cache  # deterministic and frozen: build once
def _overtake() -> Scenario:
    start, target = np.array((0.0, 0.0, 0.5)), np.array((1.0, 1.0, 1.0))
    u, length = _line(start, target)
    ahead_m, speed_mps, stop_before_target_m = 0.35, 0.10, 0.55
    travel_m = length - stop_before_target_m - ahead_m
    return Scenario(
        start_m=start,
        target_m=target,
        obstacle_start_m=start + ahead_m * u,
        obstacle_velocity_mps=speed_mps * u,
        obstacle_duration_s=travel_m / speed_mps,
        name="overtake",
    )


@cache  # deterministic and frozen: build once
def _crossing() -> Scenario:
    start, target = np.array((0.0, 0.0, 0.5)), np.array((1.0, 1.0, 1.0))
    u, _ = _line(start, target)
    crossing_point = 0.5 * (start + target)
    across = np.cross(u, (0.0, 0.0, 1.0))
    across /= np.linalg.norm(across)  # horizontal, at right angles to the path
    speed_mps, crossing_time_s, overshoot_m = 0.12, 2.5, 0.3
    return Scenario(
        start_m=start,
        target_m=target,
        obstacle_start_m=crossing_point + speed_mps * crossing_time_s * across,
        obstacle_velocity_mps=-speed_mps * across,
        obstacle_duration_s=crossing_time_s + overshoot_m / speed_mps,
        name="crossing",
    )


def _segment_distance(point: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    ab = b - a
    denom = float(ab @ ab)
    s = 0.0 if denom == 0 else min(max(float((point - a) @ ab) / denom, 0.0), 1.0)
    return float(np.linalg.norm(point - (a + s * ab)))


def _random(rng: np.random.Generator, max_tries: int = 1000) -> Scenario:
    low, high = np.array(_RANDOM_BOX_M).T
    for _ in range(max_tries):
        start, target = rng.uniform(low, high), rng.uniform(low, high)
        length = float(np.linalg.norm(target - start))
        if not 0.8 <= length <= 2.0:
            continue
        fraction = rng.uniform(0.35, 0.65)
        meet_point = start + fraction * (target - start) + rng.normal(0.0, 0.05, 3)
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        velocity = rng.uniform(0.0, 0.12) * direction
        duration = rng.uniform(2.0, 8.0)
        meet_time = min(fraction * length / _EGO_CRUISE_MPS, duration)
        obstacle_start = meet_point - velocity * meet_time
        obstacle_end = obstacle_start + velocity * duration
        path = np.array([obstacle_start, obstacle_end])
        if np.any(path < low) or np.any(path > high):
            continue
        if (
            min(
                _segment_distance(start, obstacle_start, obstacle_end),
                _segment_distance(target, obstacle_start, obstacle_end),
            )
            < _CLEARANCE_M
        ):
            continue
        return Scenario(start, target, obstacle_start, velocity, duration, name="random")
    raise RuntimeError(f"no random scenario found in {max_tries} draws (bounds too tight?)")


def make_scenario(
    name: str,
    rng: np.random.Generator | None = None,
    *,
    jitter_m: float = 0.0,
    **overrides: Any,
) -> Scenario:
    """The scenario ``name`` (see the module table), optionally jittered and overridden.

    :param name: one of :data:`SCENARIO_NAMES`.
    :param rng: generator for ``"random"`` and the jitter; a fresh unseeded one if None.
    :param jitter_m: the start is moved by a uniform draw in [-jitter_m, jitter_m] per
        axis (m), for ``seed``, ``overtake`` and ``crossing`` (``random`` is random already).
    :param overrides: :class:`Scenario` fields to replace (``start_m``, ``target_m``,
        ``obstacle_start_m``, ``obstacle_velocity_mps``, ``obstacle_duration_s``), applied
        after the jitter.
    :raises ValueError: unknown name or field, or a position out of bounds.
    """
    rng = np.random.default_rng() if rng is None else rng
    if not (math.isfinite(jitter_m) and jitter_m >= 0):
        raise ValueError(f"jitter_m must be >= 0 metres, got {jitter_m!r}")
    match name:
        case "seed":
            scenario = _seed()
        case "overtake":
            scenario = _overtake()
        case "crossing":
            scenario = _crossing()
        case "random":
            scenario = _random(rng)
        case _:
            raise ValueError(f"unknown scenario {name!r}; choose from {list(SCENARIO_NAMES)}")
    if jitter_m > 0 and name != "random":
        jittered = np.asarray(scenario.start_m) + rng.uniform(-jitter_m, jitter_m, 3)
        scenario = replace(scenario, start_m=jittered)
    return scenario.with_overrides(**overrides) if overrides else scenario
