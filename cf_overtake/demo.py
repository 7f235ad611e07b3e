"""`make demo`: fly the MPC expert and write figures, metrics (JSON) and videos.

1. model: the report's cases on the CasADi model with the real-time solver (figures
   like the report's Fig. 3-6);
2. speed: a short ipopt-seed (the report's method) vs real-time solver comparison;
3. MuJoCo: the expert flies CfOvertake-v0 on the report's scenario and on an overtake of
   a moving drone, with one step of action delay, start jitter and mass +-10 %
   (figures, metrics and videos per scenario: the chase camera with the plan drawn,
   ``mpc_<scenario>.mp4``, and the whole manoeuvre, ``mpc_<scenario>_wide.mp4``);
4. a side-by-side video of the expert and the student on the overtake, same seed;
5. the shipped students (rotor speeds and attitude) on 50 held-out episodes of ``mixed``
   (scenarios drawn anywhere in the room), next to the expert on the same seeds.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

from cf_overtake.benchmark_mpc import summarize
from cf_overtake.jsonio import write_json
from cf_overtake.mpc.closed_loop import CASES, run_closed_loop
from cf_overtake.mpc.config import MPCConfig
from cf_overtake.plots import save_flight_figures

__all__ = ["run_model_demo", "default_output_dir"]


def default_output_dir() -> Path:
    """``outputs/demo-<date>-<time>`` under the working directory."""
    return Path("outputs") / time.strftime("demo-%Y%m%d-%H%M%S")


def run_model_demo(out_dir: Path, base_config: MPCConfig | None = None) -> dict[str, Any]:
    """The three model closed loops with figures; returns their metrics."""
    base = base_config or MPCConfig()
    metrics: dict[str, Any] = {}
    for case in tqdm(CASES, desc="model closed loops", unit="case"):
        result = run_closed_loop(case, base)
        metrics[case.name] = summarize(result)
        obstacle = result.obstacle_m if case.obstacle is not None else None
        save_flight_figures(
            out_dir / "model",
            case.name,
            result.time_s,
            result.states,
            result.controls_rpm,
            result.target_m,
            obstacle,
            result.safety_radius_m - base.safety_margin_m,
            title=f"{case.name} ({base.solver}, N = {case.horizon}, model plant)",
        )
    return metrics


def run_mujoco_demo(
    out_dir: Path, scenarios: tuple[str, ...] = ("seed", "overtake"), episodes: int = 6
) -> dict[str, Any]:
    """The expert in CfOvertake-v0: metrics, figures and a video per scenario."""
    from cf_overtake.evaluate import EvalConfig, evaluate

    metrics: dict[str, Any] = {}
    for scenario in scenarios:
        config = EvalConfig(policy="mpc", scenario=scenario, episodes=episodes)
        m = evaluate(
            config,
            plots_dir=out_dir / "mujoco",
            video_path=out_dir / "mujoco" / f"mpc_{scenario}.mp4",
        )
        m.pop("config")
        metrics[scenario] = m
        film_wide(config, out_dir / "mujoco" / f"mpc_{scenario}_wide.mp4")
    return metrics


def film_wide(config: Any, path: Path) -> Path:
    """The first episode of ``config`` from the wide camera, decorations on."""
    import gymnasium as gym

    from cf_overtake.policies import load_policy
    from cf_overtake.video import film_episode

    kwargs = {**config.env_kwargs(), "render_mode": "rgb_array", "decorations": True}
    env = gym.make("CfOvertake-v0", max_episode_steps=config.max_steps, **kwargs, camera="wide")
    try:
        policy = load_policy(config.policy, config.env_kwargs(), **config.policy_options)
        film_episode(env, policy, config.seed, path, label=str(config.policy))
    finally:
        env.close()
    return path


def main(out_dir: Path | None = None) -> Path:
    """Run the demo; returns the output folder."""
    from cf_overtake.benchmark_mpc import run_mpc_benchmark

    out = out_dir or default_output_dir()
    out.mkdir(parents=True, exist_ok=True)
    metrics: dict[str, Any] = {"model": run_model_demo(out)}
    speed = run_mpc_benchmark(quick=True)
    metrics["solver_speed_quick"] = {"cases": speed["cases"], "speedup": speed["speedup"]}
    metrics["mujoco"] = run_mujoco_demo(out)
    from cf_overtake.evaluate import EvalConfig
    from cf_overtake.video import compare_video

    metrics["compare_video"] = compare_video(
        EvalConfig(scenario="overtake"), ("mpc", "nn"), out / "mujoco" / "mpc_vs_nn_overtake.mp4"
    )
    metrics["students_mixed"] = run_student_demo()
    write_json(out / "metrics.json", metrics)
    return out


_DEMO_KEYS = ("episodes", "success_rate", "collision_rate", "crash_rate", "min_separation_m")


def run_student_demo(episodes: int = 50, seed: int = 5000) -> dict[str, Any]:
    """Success of the expert and of each shipped student on held-out ``mixed`` seeds."""
    from cf_overtake.evaluate import DEFAULT_ENV_OPTIONS, EvalConfig, evaluate

    out: dict[str, Any] = {}
    for control in ("rotor_speeds", "attitude"):
        env_options = {**DEFAULT_ENV_OPTIONS, "control": control}
        for policy in ("mpc", "nn"):
            config = EvalConfig(policy=policy, scenario="mixed", episodes=episodes, seed=seed,
                                env_options=env_options)  # fmt: skip
            m = evaluate(config)
            out[f"{policy}_{control}"] = {k: m[k] for k in _DEMO_KEYS}
    return out
