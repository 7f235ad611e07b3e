"""What the single and the batched CfOvertake-v0 do alike around the physics: an
episode's start (its scenario from the reset options, what it drew put into a MuJoCo
model) and the info of a step (one world or n, the keys the single env documents)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from cf_overtake.envs import model as scene
from cf_overtake.envs.core import Worlds
from cf_overtake.envs.events import Events
from cf_overtake.envs.realism import EpisodeConditions
from cf_overtake.envs.scenarios import Scenario, make_scenario, scenario_field_names

__all__ = [
    "INFO_KEYS",
    "RESET_OPTIONS",
    "check_reset_options",
    "episode_scenario",
    "apply_conditions",
    "step_info",
]

RESET_OPTIONS = ("scenario", "jitter_m", *scenario_field_names())
"""The keys ``reset(options=...)`` accepts."""

INFO_KEYS = (
    "ego_state",
    "obstacle_pos",
    "obstacle_vel",
    "target_pos",
    "rotor_rpm",
    "time_s",
    "separation_m",
    "distance_to_target_m",
    "is_success",
    "collision",
    "out_of_bounds",
    "floor_contact",
)
"""The keys of :func:`step_info` besides the reward terms, in its order."""


def check_reset_options(options: Mapping[str, Any]) -> None:
    """Refuse reset options other than :data:`RESET_OPTIONS`, naming those that exist."""
    unknown = set(options) - set(RESET_OPTIONS)
    if unknown:
        raise ValueError(
            f"unknown reset option(s) {sorted(unknown)}; choose from {list(RESET_OPTIONS)}"
        )


def episode_scenario(
    options: Mapping[str, Any],
    default: str | Scenario,
    default_jitter_m: float,
    rng: np.random.Generator,
    keep_out_m: float | None,
) -> Scenario:
    """The scenario of a new episode: ``options["scenario"]`` (a name or a Scenario) or
    ``default``, jittered by ``options["jitter_m"]`` or ``default_jitter_m`` (m), with
    the other options as field overrides (``name`` a label); drawn from ``rng``.

    :param keep_out_m: the other drone's keep-out radius 3d (m); None: not checked.
    :raises ValueError: on a bad option, or an episode lost before it starts (the start
        inside the keep-out, or the other drone parked with the target inside it).
    """
    if not options:  # the common case (every autoreset): the defaults, checked by the env
        scenario = _make_scenario(default, default_jitter_m, {}, rng)
        if keep_out_m is not None:
            _check_reachable(scenario, keep_out_m)
        return scenario
    check_reset_options(options)
    overrides = dict(options)
    spec = overrides.pop("scenario", default)
    jitter_m = overrides.pop("jitter_m", default_jitter_m)
    if isinstance(jitter_m, bool) or not isinstance(jitter_m, int | float):
        raise ValueError(f"reset option jitter_m must be a number (m), got {jitter_m!r}")
    if not (math.isfinite(jitter_m) and jitter_m >= 0):
        raise ValueError(f"reset option jitter_m must be finite and >= 0 (m), got {jitter_m!r}")
    if "name" in overrides and not isinstance(overrides["name"], str):
        raise ValueError(f"reset option name must be a string (a label), got {overrides['name']!r}")
    scenario = _make_scenario(spec, float(jitter_m), overrides, rng)
    if keep_out_m is not None:
        _check_reachable(scenario, keep_out_m)
    return scenario


def _make_scenario(
    spec: str | Scenario, jitter_m: float, overrides: dict[str, Any], rng: np.random.Generator
) -> Scenario:
    if isinstance(spec, Scenario):
        return spec.with_overrides(**overrides) if overrides else spec
    if isinstance(spec, str):
        label = overrides.pop("name", None)  # make_scenario's own first argument is the name
        scenario = make_scenario(spec, rng, jitter_m=jitter_m, **overrides)
        return scenario if label is None else scenario.with_overrides(name=label)
    raise TypeError(f"scenario must be a name or a Scenario, got {spec!r}")


def _check_reachable(scenario: Scenario, keep_out: float) -> None:
    """Refuse an episode that is lost before it starts: a start inside the other drone's
    keep-out, or the other drone parked with the target inside its keep-out (m)."""
    start_gap = math.dist(scenario.start_m, scenario.obstacle_start_m)
    if start_gap < keep_out:
        raise ValueError(
            f"scenario {scenario.name!r}: the start {scenario.start_m} is {start_gap:.3f} m "
            f"from the other drone, inside its keep-out 3d = {keep_out:.3f} m (the episode "
            "would begin in collision): move start_m or obstacle_start_m"
        )
    end_gap = math.dist(scenario.target_m, scenario.obstacle_end_m)
    if end_gap < keep_out:
        raise ValueError(
            f"scenario {scenario.name!r}: the other drone parks at {scenario.obstacle_end_m}, "
            f"{end_gap:.3f} m from the target, inside its keep-out 3d = {keep_out:.3f} m "
            "(the target cannot be reached): move target_m or the obstacle's path"
        )


def apply_conditions(
    model: Any, ids: scene.SceneIds, conditions: EpisodeConditions, data: Any, rotors: bool
) -> None:
    """Put an episode's drawn drone into ``model`` (a ``mujoco.MjModel``): its mass,
    inertia, Ct and Cd, and with ``rotors`` each rotor's gain (motor strength; the
    battery's sag at time 0). ``data`` is the MjData the derived constants use."""
    scene.set_physical_params(model, ids, conditions.params, data)
    if rotors:
        scene.set_rotor_gains(model, ids, conditions.params, conditions.thrust_scale())


def step_info(
    state: Any,
    obstacle_pos: np.ndarray,
    obstacle_vel: np.ndarray,
    target_m: np.ndarray,
    rotor_rpm: Any,
    time_s: Worlds,
    events: Events,
    terms: Mapping[str, Worlds],
) -> dict[str, Any]:
    """The ``info`` of a step (or, with :meth:`Events.at_start` and no terms, of a reset).

    :param state: the true ego 13-state (13 floats, or ``(n, 13)``).
    :param obstacle_pos: the other drone's position, world (m) (3,) or (n, 3).
    :param obstacle_vel: its velocity, world (m/s) (3,) or (n, 3).
    :param target_m: the target (m) (3,) or (n, 3); copied.
    :param rotor_rpm: the mean rotor speeds applied over the step (RPM) (4,) or (n, 4).
    :param time_s: simulated time since the reset (s).
    :param events: the step's events.
    :param terms: the reward terms (:data:`~cf_overtake.envs.rewards.REWARD_KEYS`).
    """
    return {
        "ego_state": np.asarray(state),
        "obstacle_pos": obstacle_pos,
        "obstacle_vel": obstacle_vel,
        "target_pos": np.array(target_m),
        "rotor_rpm": np.asarray(rotor_rpm),
        "time_s": time_s,
        "separation_m": events.separation_m,
        "distance_to_target_m": events.distance_to_target_m,
        "is_success": events.is_success,
        "collision": events.collision,
        "out_of_bounds": events.out_of_bounds,
        "floor_contact": events.floor_contact,
        **terms,
    }
