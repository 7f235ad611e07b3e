"""Benchmark of CfOvertake-v0: env steps per second, in one run.

* one process through ``gym.make`` (wrappers included, resets excluded from the clock),
  in rotor-speed and in attitude mode;
* ``gym.make_vec(..., vectorization_mode="async")`` over processes (resets included);
* the native batched env (:mod:`cf_overtake.envs.vector_env`) at 1 / 64 / 1,024 worlds
  in both modes (autoresets included: they are part of its step).

The policy is a fixed, pre-drawn sequence of actions near hover (so the cost is the
env's, not the policy's); episodes end by the time limit or by drifting out.
"""

from __future__ import annotations

import os
import platform
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from cf_overtake.envs.registration import ENV_ID, register_envs
from cf_overtake.envs.vector_env import CfOvertakeVectorEnv
from cf_overtake.jsonio import write_json

__all__ = ["run_env_benchmark", "format_table", "DEFAULT_WORLDS"]

DEFAULT_WORLDS = (1, 64, 1024)
"""World counts of the batched measurement."""
_MODES = ("rotor_speeds", "attitude")

_ACTION_NOISE = 0.05  # std of the normalised actions around hover (-)
_CHECK_EVERY = 200  # steps between looks at the clock


def _actions(rng: np.random.Generator, hover: np.ndarray, n: int, num_envs: int) -> np.ndarray:
    noise = rng.normal(0.0, _ACTION_NOISE, (n, num_envs, 4))
    return np.clip(hover + noise, -1.0, 1.0).astype(np.float32)


def _single(duration_s: float, env_kwargs: dict[str, Any]) -> tuple[float, float]:
    env = gym.make(ENV_ID, **env_kwargs)
    env.reset(seed=0)
    actions = _actions(np.random.default_rng(0), env.unwrapped.hover_action, 4096, 1)[:, 0]
    steps = 0
    resetting = 0.0  # time spent in resets, taken off the clock
    start = time.perf_counter()
    while True:
        for k in range(_CHECK_EVERY):
            _, _, terminated, truncated, _ = env.step(actions[(steps + k) % len(actions)])
            if terminated or truncated:
                t0 = time.perf_counter()
                env.reset()
                resetting += time.perf_counter() - t0
        steps += _CHECK_EVERY
        elapsed = time.perf_counter() - start - resetting
        if elapsed >= duration_s:
            break
    dt_s = env.unwrapped.dt
    env.close()
    return steps / elapsed, dt_s


def _vector(duration_s: float, num_envs: int, env_kwargs: dict[str, Any]) -> float:
    envs = gym.make_vec(ENV_ID, num_envs=num_envs, vectorization_mode="async", **env_kwargs)
    envs.reset(seed=0)
    probe = gym.make(ENV_ID, **env_kwargs)
    hover = probe.unwrapped.hover_action
    probe.close()
    actions = _actions(np.random.default_rng(1), hover, 1024, num_envs)
    steps = 0
    start = time.perf_counter()
    while True:
        for k in range(_CHECK_EVERY // num_envs):
            envs.step(actions[(steps + k) % len(actions)])  # autoreset inside
        steps += _CHECK_EVERY // num_envs
        elapsed = time.perf_counter() - start
        if elapsed >= duration_s:
            break
    envs.close()
    return steps * num_envs / elapsed


def _batched(duration_s: float, num_envs: int, env_kwargs: dict[str, Any]) -> float:
    envs = CfOvertakeVectorEnv(num_envs, **env_kwargs)
    envs.reset(seed=0)
    n_actions = max(1, 4096 // num_envs)
    actions = _actions(np.random.default_rng(2), envs.hover_action, n_actions, num_envs)
    envs.step(actions[0])  # warm-up
    calls = max(1, _CHECK_EVERY // num_envs)
    steps = 0
    start = time.perf_counter()
    while True:
        for k in range(calls):
            envs.step(actions[(steps + k) % n_actions])  # autoreset inside
        steps += calls
        elapsed = time.perf_counter() - start
        if elapsed >= duration_s:
            break
    envs.close()
    return steps * num_envs / elapsed


def run_env_benchmark(
    duration_s: float = 5.0,
    num_envs: int = 2,
    json_path: str | Path | None = None,
    worlds: tuple[int, ...] = DEFAULT_WORLDS,
    **env_kwargs: Any,
) -> dict[str, Any]:
    """Measure env throughput with the default settings (or ``env_kwargs``).

    :param duration_s: wall time of each measurement (s).
    :param num_envs: processes of the vectorised measurement.
    :param json_path: if given, the report is also written there as JSON.
    :param worlds: world counts of the batched env (empty: skip it).
    :returns: ``single_steps_per_s`` (rotor speeds, or ``env_kwargs``' mode),
        ``single_attitude_steps_per_s``, ``vector_steps_per_s`` (env steps per second over
        all processes), ``batched_steps_per_s`` ({mode: {worlds: steps/s}}),
        ``real_time_factor`` (simulated / wall time, single process), the settings, the
        machine's cores and load average.
    """
    if not duration_s > 0:
        raise ValueError(f"duration_s must be positive seconds, got {duration_s!r}")
    register_envs()
    load_before = os.getloadavg()
    single, dt_s = _single(duration_s, env_kwargs)
    attitude, _ = _single(duration_s, {**env_kwargs, "control": "attitude"})
    vector = _vector(duration_s, num_envs, env_kwargs)
    batched = {
        mode: {str(n): _batched(duration_s, n, {**env_kwargs, "control": mode}) for n in worlds}
        for mode in _MODES
    }
    report = {
        "single_steps_per_s": single,
        "single_attitude_steps_per_s": attitude,
        "attitude_over_rotor": attitude / single,
        "vector_steps_per_s": vector,
        "batched_steps_per_s": batched,
        "real_time_factor": single * dt_s,
        "num_envs": num_envs,
        "worlds": list(worlds),
        "duration_s": duration_s,
        "env_kwargs": {k: repr(v) for k, v in env_kwargs.items()},
        "machine": {
            "python": platform.python_version(),
            "processor": platform.machine(),
            "cores": os.cpu_count(),
            "loadavg_before": load_before,
            "loadavg_after": os.getloadavg(),
        },
    }
    if json_path is not None:
        write_json(json_path, report)
    return report


def format_table(report: dict[str, Any]) -> str:
    """The report as a short text table."""
    return "\n".join(
        [
            f"{'CfOvertake-v0 (steps per second; load average below)':<58}",
            f"{'single process':<30} {report['single_steps_per_s']:>12,.0f} steps/s",
            f"{'single process, attitude':<30} "
            f"{report['single_attitude_steps_per_s']:>12,.0f} steps/s",
            f"{'vectorised, ' + str(report['num_envs']) + ' processes':<30} "
            f"{report['vector_steps_per_s']:>12,.0f} steps/s",
            f"{'real-time factor':<30} {report['real_time_factor']:>12,.0f} x",
            *(
                f"{'batched, ' + mode + ', ' + n + ' worlds':<30} {rate:>12,.0f} steps/s"
                for mode, rates in report["batched_steps_per_s"].items()
                for n, rate in rates.items()
            ),
            f"{'load average (1, 5, 15 min)':<30} {report['machine']['loadavg_after']}",
        ]
    )
