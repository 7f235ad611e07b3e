"""One policy under the conditions of a real flight, one condition at a time.

A policy that flies well where it was trained may have learnt one latency or one drone.
:func:`evaluate_conditions` runs the evaluator (:mod:`cf_overtake.evaluate`) on the same
held-out seeds under each condition of a suite and reports each on its own; the default
suite, :data:`CONDITIONS`, changes one thing a real flight changes at a time, then all
of them together:

============== ==============================================================
condition      the env options over the evaluator's defaults (delay 1, ±10 %)
============== ==============================================================
as_evaluated   nothing: one step of action delay, mass ±10 %, 5 cm start jitter
delay_0        no action delay
delay_2        two control steps (40 ms)
delay_3        three control steps (60 ms)
mass_20        mass ±20 % (a deck, another battery)
real_flight    delay drawn from 0-3 steps per episode, mass ±20 %, estimator
               noise 0.002 on every component (m, rad, m/s, rad/s)
============== ==============================================================

The policy is made for the condition's env options: in the fixed-delay conditions the
nominal delay (``action_delay_steps``) is the true one (the MPC compensates it); in
``real_flight`` it is one step whatever the episode drew, and the MPC (alone or as the
safety filter's expert) estimates the drawn delay online within the range it is given
(docs/mpc.md §7); a student infers it from its history.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from cf_overtake.evaluate import DEFAULT_ENV_OPTIONS, EvalConfig, evaluate
from cf_overtake.jsonio import write_json

__all__ = ["CONDITIONS", "condition_env_options", "evaluate_conditions", "summary_row"]

CONDITIONS: dict[str, dict[str, Any]] = {
    "as_evaluated": {},
    "delay_0": {"action_delay_steps": 0},
    "delay_2": {"action_delay_steps": 2},
    "delay_3": {"action_delay_steps": 3},
    "mass_20": {"randomize": {"mass": 0.2}},
    "real_flight": {
        "action_delay_steps": 1,
        "action_delay_range_steps": (0, 3),
        "randomize": {"mass": 0.2},
        "obs_noise_std": 0.002,
    },
}
"""The default suite: env options over :data:`cf_overtake.evaluate.DEFAULT_ENV_OPTIONS`."""


def condition_env_options(
    name: str, control: str | None = None, suite: Mapping[str, Mapping[str, Any]] = CONDITIONS
) -> dict[str, Any]:
    """The env options of condition ``name`` (with ``control`` if given).

    :raises ValueError: an unknown condition (the known ones listed).
    """
    if name not in suite:
        raise ValueError(f"unknown condition {name!r}; choose from {list(suite)}")
    options = {**copy.deepcopy(DEFAULT_ENV_OPTIONS), **copy.deepcopy(dict(suite[name]))}
    if control is not None:
        options["control"] = control
    return options


def summary_row(metrics: Mapping[str, Any]) -> dict[str, Any]:
    """The figures a condition is judged by (rates in [0, 1], separation in m; a
    filtered student's intervention rate also by the filter's reason)."""
    return {
        "episodes": metrics.get("episodes"),
        "success_rate": metrics.get("success_rate"),
        "collision_rate": metrics.get("collision_rate"),
        "crash_rate": metrics.get("crash_rate"),
        "intervention_rate": metrics.get("intervention_rate"),
        "intervention_rate_by_reason": metrics.get("intervention_rate_by_reason"),
        "min_separation_m": (metrics.get("min_separation_m") or {}).get("min"),
        "failed_seeds": metrics.get("failed_seeds"),
    }


def evaluate_conditions(
    policy: str,
    *,
    scenario: str = "mixed",
    episodes: int = 200,
    seed: int = 5000,
    control: str | None = None,
    conditions: list[str] | None = None,
    policy_options: Mapping[str, Any] | None = None,
    workers: int | None = None,
    json_path: str | Path | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Evaluate ``policy`` under each condition on the same seeds.

    :param policy: as :class:`~cf_overtake.evaluate.EvalConfig`'s (``mpc``, ``nn``, a path).
    :param conditions: names from :data:`CONDITIONS` (default: all, in order).
    :param json_path: the JSON written after every condition (``complete`` at the end).
    :returns: ``{"config": ..., "conditions": {name: summary_row + env_options}}``.
    """
    names = list(CONDITIONS) if conditions is None else list(conditions)
    for name in names:
        condition_env_options(name)  # an unknown name fails before any episode
    out: dict[str, Any] = {
        "config": {
            "policy": policy, "scenario": scenario, "episodes": episodes, "seed": seed,
            "control": control, "policy_options": dict(policy_options or {}),
        },
        "conditions": {},
        "complete": False,
    }  # fmt: skip
    for name in names:
        env_options = condition_env_options(name, control)
        config = EvalConfig(
            policy=policy, scenario=scenario, episodes=episodes, seed=seed, workers=workers,
            env_options=env_options, policy_options=dict(policy_options or {}),
        )  # fmt: skip
        metrics = evaluate(config, progress=progress)
        out["conditions"][name] = {**summary_row(metrics), "env_options": env_options}
        if json_path is not None:
            write_json(json_path, out)
    out["complete"] = True
    if json_path is not None:
        write_json(json_path, out)
    return out
