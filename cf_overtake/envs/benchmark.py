"""Benchmark of CfOvertake-v0: env steps per second, in one run.

* one process through ``gym.make`` (wrappers included, resets excluded from the clock),
  in rotor-speed and in attitude mode;
* ``gym.make_vec(..., vectorization_mode="async")`` over processes (resets included);
* the batched env (:mod:`cf_overtake.envs.vector_env`, ``vector_entry_point``) at 1 / 64
  / 1,024 / 4,096 worlds in both modes, for each physics backend (``physics="mujoco"``:
  MuJoCo's batch; ``"native"``: the compiled physics of :mod:`cf_overtake.envs.native`),
  autoresets included (they are part of its step);
* what an RL user feels: SB3 PPO training on the batched env (its SB3 adapter,
  :mod:`cf_overtake.envs.sb3_vec_env`) for each backend, env steps per second of
  ``learn`` end to end (rollouts, policy inference and the gradient updates).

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

__all__ = ["run_env_benchmark", "format_table", "DEFAULT_WORLDS", "PHYSICS_BACKENDS"]

DEFAULT_WORLDS = (1, 64, 1024, 4096)
"""World counts of the batched measurement."""
PHYSICS_BACKENDS = ("mujoco", "native")
"""Physics backends of the batched measurement (the batched env's ``physics``)."""
_MODES = ("rotor_speeds", "attitude")

_ACTION_NOISE = 0.05  # std of the normalised actions around hover (-)
_CHECK_EVERY = 200  # steps between looks at the clock
_LABEL_WIDTH = 44  # "batched native, rotor_speeds, 4096 worlds"
PPO_SETTINGS: dict[str, Any] = {
    "batch_size": 4096,
    "n_epochs": 4,
    "policy_kwargs": {"net_arch": [64, 64]},
    "device": "cpu",
    "seed": 0,
}
"""PPO's settings of the training measurement; a rollout is ~16,384 env steps
(``n_steps = 16384 // worlds``, at least 8)."""
_PPO_ROLLOUT_STEPS = 16384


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


def _batched(duration_s: float, num_envs: int, physics: str, env_kwargs: dict[str, Any]) -> float:
    envs = CfOvertakeVectorEnv(num_envs, physics=physics, **env_kwargs)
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


def _ppo(
    num_envs: int, physics: str, rollouts: int, torch_threads: int, env_kwargs: dict[str, Any]
) -> float:
    """Env steps per second of ``PPO.learn`` over ``rollouts`` rollouts and updates."""
    import torch
    from stable_baselines3 import PPO

    from cf_overtake.envs.sb3_vec_env import make_sb3_vec_env

    venv = make_sb3_vec_env(num_envs, physics=physics, **env_kwargs)
    n_steps = max(8, _PPO_ROLLOUT_STEPS // num_envs)
    batch = min(PPO_SETTINGS["batch_size"], n_steps * num_envs)
    previous = torch.get_num_threads()
    torch.set_num_threads(torch_threads)  # restored below: no process-wide side effect
    try:
        model = PPO("MlpPolicy", venv, n_steps=n_steps, **{**PPO_SETTINGS, "batch_size": batch})
        total = rollouts * n_steps * num_envs
        start = time.perf_counter()
        model.learn(total_timesteps=total)
        elapsed = time.perf_counter() - start
    finally:
        torch.set_num_threads(previous)
        venv.close()
    return model.num_timesteps / elapsed


def run_env_benchmark(
    duration_s: float = 5.0,
    num_envs: int = 2,
    json_path: str | Path | None = None,
    worlds: tuple[int, ...] = DEFAULT_WORLDS,
    physics: tuple[str, ...] = PHYSICS_BACKENDS,
    ppo_worlds: int | None = 1024,
    ppo_rollouts: int = 2,
    torch_threads: int = 1,
    **env_kwargs: Any,
) -> dict[str, Any]:
    """Measure env throughput with the default settings (or ``env_kwargs``).

    :param duration_s: wall time of each measurement (s).
    :param num_envs: processes of the vectorised measurement.
    :param json_path: if given, the report is also written there as JSON.
    :param worlds: world counts of the batched env (empty: skip it).
    :param physics: physics backends of the batched env (:data:`PHYSICS_BACKENDS`).
    :param ppo_worlds: worlds of the PPO training measurement (None: skip it).
    :param ppo_rollouts: rollouts (and updates) it runs (:data:`PPO_SETTINGS`).
    :param torch_threads: torch's threads during it (1: two threads spin-wait on a
        2-core machine and starve the env's).
    :returns: ``single_steps_per_s`` (rotor speeds, or ``env_kwargs``' mode),
        ``single_attitude_steps_per_s``, ``vector_steps_per_s`` (env steps per second over
        all processes), ``batched_steps_per_s`` ({physics: {mode: {worlds: steps/s}}}),
        ``ppo_steps_per_s`` ({physics: env steps/s of training}),
        ``real_time_factor`` (simulated / wall time, single process), the settings, the
        machine's cores and load average.
    """
    if not duration_s > 0:
        raise ValueError(f"duration_s must be positive seconds, got {duration_s!r}")
    if not (isinstance(ppo_rollouts, int) and ppo_rollouts >= 1):
        raise ValueError(f"ppo_rollouts must be a whole number >= 1, got {ppo_rollouts!r}")
    register_envs()
    load_before = os.getloadavg()
    single, dt_s = _single(duration_s, env_kwargs)
    attitude, _ = _single(duration_s, {**env_kwargs, "control": "attitude"})
    vector = _vector(duration_s, num_envs, env_kwargs)
    batched = {
        backend: {
            mode: {
                str(n): _batched(duration_s, n, backend, {**env_kwargs, "control": mode})
                for n in worlds
            }
            for mode in _MODES
        }
        for backend in physics
    }
    ppo = (
        {}
        if ppo_worlds is None
        else {
            backend: _ppo(ppo_worlds, backend, ppo_rollouts, torch_threads, env_kwargs)
            for backend in physics
        }
    )
    report = {
        "single_steps_per_s": single,
        "single_attitude_steps_per_s": attitude,
        "attitude_over_rotor": attitude / single,
        "vector_steps_per_s": vector,
        "batched_steps_per_s": batched,
        "real_time_factor": single * dt_s,
        "num_envs": num_envs,
        "worlds": list(worlds),
        "physics": list(physics),
        "ppo_steps_per_s": ppo,
        "ppo": {
            "worlds": ppo_worlds,
            "rollouts": ppo_rollouts,
            "torch_threads": torch_threads,
            "settings": repr(PPO_SETTINGS),
        },  # fmt: skip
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
    w = _LABEL_WIDTH
    ppo_worlds = report["ppo"]["worlds"]
    return "\n".join(
        [
            "CfOvertake-v0 (steps per second; load average below)",
            f"{'single process':<{w}} {report['single_steps_per_s']:>12,.0f} steps/s",
            f"{'single process, attitude':<{w}} "
            f"{report['single_attitude_steps_per_s']:>12,.0f} steps/s",
            f"{'vectorised, ' + str(report['num_envs']) + ' processes':<{w}} "
            f"{report['vector_steps_per_s']:>12,.0f} steps/s",
            f"{'real-time factor':<{w}} {report['real_time_factor']:>12,.0f} x",
            *(
                f"{f'batched {backend}, {mode}, {n} worlds':<{w}} {rate:>12,.0f} steps/s"
                for backend, modes in report["batched_steps_per_s"].items()
                for mode, rates in modes.items()
                for n, rate in rates.items()
            ),
            *(
                f"{'PPO training, ' + backend + ', ' + str(ppo_worlds) + ' worlds':<{w}} "
                f"{rate:>12,.0f} steps/s"
                for backend, rate in report["ppo_steps_per_s"].items()
            ),
            f"{'load average (1, 5, 15 min)':<{w}} {report['machine']['loadavg_after']}",
        ]
    )
