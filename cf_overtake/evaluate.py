"""Evaluate a policy on CfOvertake-v0: episodes in parallel over processes, metrics,
figures and a video of a representative episode.

The evaluator talks to the policy only through :class:`cf_overtake.policies.Policy`.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from cf_overtake.jsonio import to_jsonable, write_json

__all__ = ["EvalConfig", "EpisodeResult", "evaluate", "run_episode", "aggregate"]

DEFAULT_ENV_OPTIONS: dict[str, Any] = {
    "action_delay_steps": 1,
    "start_jitter_m": 0.05,
    "randomize": {"mass": 0.1},
}
"""Default realism of an evaluation: one control step of action delay (the report's
tau_t), start jitter of +-5 cm per axis, mass +-10 %."""


@dataclass
class EvalConfig:
    """One evaluation.

    :param policy: ``"mpc"``, ``"nn"`` or a path (see :func:`cf_overtake.policies.load_policy`).
    :param scenario: env scenario name.
    :param episodes: number of episodes.
    :param seed: first episode seed; episode i uses seed + i.
    :param workers: processes (default: the machine's cores, at most the episodes).
    :param env_options: env keyword arguments (delay, randomisation, control, ...).
    :param policy_options: e.g. ``{"obstacle_prediction": "privileged"}``.
    :param max_steps: episode length cap (the registration's TimeLimit: 500).
    """

    policy: str = "mpc"
    scenario: str = "seed"
    episodes: int = 10
    seed: int = 1000
    workers: int | None = None
    env_options: dict[str, Any] = field(default_factory=lambda: dict(DEFAULT_ENV_OPTIONS))
    policy_options: dict[str, Any] = field(default_factory=dict)
    max_steps: int = 500

    def env_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of the env."""
        return {"scenario": self.scenario, **self.env_options}


@dataclass
class EpisodeResult:
    """Outcome of one episode (trajectories only when recorded)."""

    seed: int
    success: bool
    collision: bool
    crashed: bool
    steps: int
    time_to_target_s: float
    min_separation_m: float
    control_effort_krpm2: float
    compute_ms: list[float]
    statuses: dict[str, int]
    trajectory: dict[str, np.ndarray] | None = None


def _make_env(config: EvalConfig, render: bool = False) -> Any:
    import gymnasium as gym

    import cf_overtake  # noqa: F401  (registers the env)

    kwargs = config.env_kwargs()
    if render:
        kwargs["render_mode"] = "rgb_array"
    return gym.make("CfOvertake-v0", max_episode_steps=config.max_steps, **kwargs)


def _make_policy(config: EvalConfig) -> Any:
    from cf_overtake.policies import load_policy

    return load_policy(config.policy, config.env_kwargs(), **config.policy_options)


def run_episode(
    env: Any, policy: Any, seed: int, *, record: bool = False, frames: list | None = None
) -> EpisodeResult:
    """Fly one episode; with ``record`` keep the trajectory, with ``frames`` the video."""
    obs, info = env.reset(seed=seed)
    policy.reset()
    if hasattr(policy, "set_scenario"):
        policy.set_scenario(env.unwrapped.scenario)
    hover = env.unwrapped.params.hover_rpm
    dt = env.unwrapped.control_dt_s
    compute, statuses, effort = [], {}, 0.0
    min_sep = float(info["separation_m"])
    traj: dict[str, list] = {"time_s": [0.0], "states": [info["ego_state"]],
                             "obstacle_m": [info["obstacle_pos"]], "controls_rpm": []}  # fmt: skip
    if frames is not None:
        frames.append(env.render())
    steps, success, collision, crashed = 0, False, False, False
    while True:
        action = policy.act(obs)
        diag = policy.diagnostics
        compute.append(float(diag.compute_ms))
        statuses[diag.status] = statuses.get(diag.status, 0) + 1
        obs, _, terminated, truncated, info = env.step(action)
        steps += 1
        rpm = np.asarray(info["rotor_rpm"], dtype=float)
        effort += float(np.sum(((rpm - hover) / 1000.0) ** 2))
        min_sep = min(min_sep, float(info["separation_m"]))
        if record:
            traj["time_s"].append(steps * dt)
            traj["states"].append(info["ego_state"])
            traj["obstacle_m"].append(info["obstacle_pos"])
            traj["controls_rpm"].append(rpm)
        if frames is not None:
            frames.append(env.render())
        success = success or bool(info["is_success"])
        collision = collision or bool(info["collision"])
        crashed = crashed or bool(info.get("out_of_bounds")) or bool(info.get("floor_contact"))
        if terminated or truncated:
            break
    return EpisodeResult(
        seed=seed,
        success=success and not collision,
        collision=collision,
        crashed=crashed,
        steps=steps,
        time_to_target_s=steps * dt if success else float("nan"),
        min_separation_m=min_sep,
        control_effort_krpm2=effort / max(steps, 1),
        compute_ms=compute,
        statuses=statuses,
        trajectory={k: np.asarray(v) for k, v in traj.items()} if record else None,
    )


# ---------------------------------------------------------------- worker processes
_WORKER: dict[str, Any] = {}


def _worker_init(config: EvalConfig) -> None:
    os.environ.setdefault("MUJOCO_GL", "egl")
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover - torch is a dependency
        pass
    _WORKER["env"] = _make_env(config)
    _WORKER["policy"] = _make_policy(config)


def _worker_episode(seed: int) -> EpisodeResult:
    return run_episode(_WORKER["env"], _WORKER["policy"], seed)


def _run_parallel(config: EvalConfig, seeds: list[int], progress: bool) -> list[EpisodeResult]:
    workers = config.workers or min(os.cpu_count() or 1, len(seeds))
    bar = tqdm(total=len(seeds), desc=f"{config.policy} on {config.scenario}", unit="ep",
               disable=not progress)  # fmt: skip
    results: list[EpisodeResult] = []
    if workers <= 1:
        env, policy = _make_env(config), _make_policy(config)
        for s in seeds:
            results.append(run_episode(env, policy, s))
            bar.update()
        env.close()
    else:
        ctx = mp.get_context("spawn")
        with ProcessPoolExecutor(workers, mp_context=ctx, initializer=_worker_init,
                                 initargs=(config,)) as pool:  # fmt: skip
            futures = [pool.submit(_worker_episode, s) for s in seeds]
            for fut in as_completed(futures):
                results.append(fut.result())
                bar.update()
    bar.close()
    return sorted(results, key=lambda r: r.seed)


# ---------------------------------------------------------------- metrics
def aggregate(results: list[EpisodeResult], budget_ms: float) -> dict[str, Any]:
    """The evaluation's figures from its episodes."""
    compute = np.concatenate([r.compute_ms for r in results]) if results else np.zeros(0)
    seps = np.array([r.min_separation_m for r in results])
    ttt = np.array([r.time_to_target_s for r in results])
    statuses: dict[str, int] = {}
    for r in results:
        for k, v in r.statuses.items():
            statuses[k] = statuses.get(k, 0) + v
    n = len(results)
    return {
        "episodes": n,
        "success_rate": float(np.mean([r.success for r in results])) if n else 0.0,
        "collision_rate": float(np.mean([r.collision for r in results])) if n else 0.0,
        "crash_rate": float(np.mean([r.crashed for r in results])) if n else 0.0,
        "min_separation_m": {
            "min": float(seps.min()) if n else float("nan"),
            "p5": float(np.percentile(seps, 5)) if n else float("nan"),
            "median": float(np.median(seps)) if n else float("nan"),
        },
        "time_to_target_s": {
            "median": float(np.nanmedian(ttt)) if np.any(np.isfinite(ttt)) else float("nan"),
            "max": float(np.nanmax(ttt)) if np.any(np.isfinite(ttt)) else float("nan"),
        },
        "control_effort_krpm2_per_step": float(np.mean([r.control_effort_krpm2 for r in results])),
        "compute_ms": {
            "median": float(np.median(compute)),
            "p95": float(np.percentile(compute, 95)),
            "p99": float(np.percentile(compute, 99)),
            "max": float(compute.max()),
            "budget_ms": budget_ms,
            "over_budget_fraction": float(np.mean(compute > budget_ms)),
        },
        "statuses": statuses,
        "failed_seeds": [r.seed for r in results if not r.success],
    }


def evaluate(
    config: EvalConfig,
    *,
    json_path: str | Path | None = None,
    plots_dir: str | Path | None = None,
    video_path: str | Path | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Run the evaluation; write JSON, figures and a video if asked; return the metrics."""
    if config.episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {config.episodes}")
    t0 = time.perf_counter()
    _make_policy(config)  # fail early on a bad policy; builds the solver cache once
    seeds = [config.seed + i for i in range(config.episodes)]
    results = _run_parallel(config, seeds, progress)
    budget_ms = 1e3 * float(config.env_options.get("control_dt_s", 0.02))
    metrics = aggregate(results, budget_ms)
    metrics["config"] = json.loads(json.dumps(asdict(config), default=to_jsonable))
    metrics["wall_time_s"] = time.perf_counter() - t0
    if plots_dir is not None or video_path is not None:
        metrics["representative_seed"] = seeds[0]
        _representative(config, seeds[0], plots_dir, video_path)
    if json_path is not None:
        write_json(json_path, metrics)
    return metrics


def _representative(
    config: EvalConfig, seed: int, plots_dir: str | Path | None, video_path: str | Path | None
) -> EpisodeResult:
    """Re-fly one episode with recording: figures like the report's Fig. 3-6, and an mp4."""
    from cf_overtake.envs.rendering import write_episode_video
    from cf_overtake.plots import save_flight_figures

    env = _make_env(config, render=video_path is not None)
    policy = _make_policy(config)
    frames: list | None = [] if video_path is not None else None
    result = run_episode(env, policy, seed, record=True, frames=frames)
    unwrapped = env.unwrapped
    if plots_dir is not None and result.trajectory is not None:
        t = result.trajectory
        save_flight_figures(
            plots_dir,
            f"{Path(str(config.policy)).stem}_{config.scenario}",
            t["time_s"], t["states"], t["controls_rpm"], np.asarray(unwrapped.scenario.target_m),
            t["obstacle_m"], unwrapped.params.safety_radius_m, unwrapped.params,
            title=f"{config.policy} on {config.scenario} (MuJoCo, seed {seed})",
        )  # fmt: skip
    if video_path is not None and frames:
        write_episode_video(frames, video_path, fps=round(1.0 / unwrapped.control_dt_s))
    env.close()
    return result
