"""Evaluate a policy on CfOvertake-v0: episodes in parallel (local processes or Ray,
cf_overtake.parallel), metrics, figures and a video of a representative episode.

Nothing finished is lost: every argument and output path is checked before the first
episode; the JSON is rewritten after every episode (``"complete": false`` until the
last one), and on Ctrl-C it keeps what finished, marked ``"interrupted": true``.

The evaluator talks to the policy only through :class:`cf_overtake.policies.Policy`
(and the optional :class:`~cf_overtake.policies.base.ScenarioAware` and
:class:`~cf_overtake.policies.base.Filtering` capabilities).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from cf_overtake.coverage import coverage_table
from cf_overtake.envs.actions import MAX_TILT_RAD, ControlMode, setpoint_steps_deg
from cf_overtake.jsonio import to_jsonable, write_json
from cf_overtake.parallel import Executor, ExecutorSpec, TaskFailure

__all__ = [
    "EvalConfig",
    "EpisodeResult",
    "EvaluationInterrupted",
    "evaluate",
    "run_episode",
    "aggregate",
    "check_output_paths",
    "registered_episode_limit",
    "EXPERT_FLIES_MOST",
]

DEFAULT_ENV_OPTIONS: dict[str, Any] = {
    "action_delay_steps": 1,
    "start_jitter_m": 0.05,
    "randomize": {"mass": 0.1},
}
"""Default realism of an evaluation: one control step of action delay (the report's
tau_t), start jitter of +-5 cm per axis, mass +-10 %."""

EXPERT_FLIES_MOST = 0.5
"""Intervention rate above which a filtered student's results are the expert's: the
report says so (``expert_flew_most_steps``)."""

ENV_ID = "CfOvertake-v0"


def registered_episode_limit() -> int:
    """The TimeLimit of the ``CfOvertake-v0`` registration (steps)."""
    import gymnasium as gym

    import cf_overtake  # noqa: F401  (registers the env)

    limit = gym.spec(ENV_ID).max_episode_steps
    if limit is None:  # pragma: no cover - the registration sets one
        raise RuntimeError(f"{ENV_ID} is registered without max_episode_steps")
    return int(limit)


class EvaluationInterrupted(KeyboardInterrupt):
    """Ctrl-C during an evaluation; the finished episodes are in ``json_path`` (if any).

    :param during: what was interrupted: ``"episodes"``, or ``"figures and video"``
        after every episode had finished (no partial video is left).
    """

    def __init__(
        self, episodes_done: int, json_path: Path | None, during: str = "episodes"
    ) -> None:
        super().__init__(episodes_done, json_path)
        self.episodes_done, self.json_path, self.during = episodes_done, json_path, during


@dataclass
class EvalConfig:
    """One evaluation.

    :param policy: ``"mpc"``, ``"nn"`` or a path (see :func:`cf_overtake.policies.load_policy`).
    :param scenario: env scenario name.
    :param episodes: number of episodes.
    :param seed: first episode seed; episode i uses seed + i.
    :param workers: processes or Ray actors (default: the machine's cores, or the Ray
        cluster's CPUs; at most the episodes). 1 with the pool: in this process.
    :param env_options: env keyword arguments (delay, randomisation, control, ...).
    :param policy_options: e.g. ``{"obstacle_prediction": "privileged"}``.
    :param max_steps: episode length cap (steps); None: the registration's TimeLimit.
    :param backend: ``pool`` (local processes) or ``ray`` (see cf_overtake.parallel).
    :param ray_address: a Ray cluster to join (implies ``ray``); None: ``$RAY_ADDRESS``
        or a local Ray.
    """

    policy: str = "mpc"
    scenario: str = "seed"
    episodes: int = 10
    seed: int = 1000
    workers: int | None = None
    env_options: dict[str, Any] = field(default_factory=lambda: dict(DEFAULT_ENV_OPTIONS))
    policy_options: dict[str, Any] = field(default_factory=dict)
    max_steps: int | None = None
    backend: str = "pool"
    ray_address: str | None = None

    def check(self) -> None:
        """Raise ``ValueError`` naming the first bad field (cheap: nothing is built)."""
        for name, low in (("episodes", 1), ("seed", 0), ("workers", 1), ("max_steps", 1)):
            value = getattr(self, name)
            if value is None and name in ("workers", "max_steps"):
                continue
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
        if not isinstance(self.env_options, dict) or "scenario" in self.env_options:
            raise ValueError("env_options must be a dict of env arguments (scenario apart)")
        if not isinstance(self.policy_options, dict):
            raise ValueError(f"policy_options must be a dict, got {self.policy_options!r}")
        self.executor_spec()

    def executor_spec(self) -> ExecutorSpec:
        """Where the episodes run (``ValueError`` for an unknown backend)."""
        return ExecutorSpec(self.backend, self.workers, self.ray_address)  # type: ignore[arg-type]

    def env_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of the env."""
        return {"scenario": self.scenario, **self.env_options}

    def episode_limit(self) -> int:
        """Steps per episode at most: ``max_steps``, or the registration's TimeLimit."""
        return self.max_steps if self.max_steps is not None else registered_episode_limit()


@dataclass
class EpisodeResult:
    """Outcome of one episode (trajectories only when recorded).

    :param interventions: steps on which a safety filter applied its expert's action
        (None: the policy is not a filter).
    :param interventions_by_reason: those steps by the reason the filter gave
        (``diagnostics.extra["intervention_reason"]``: ``safety``, ``ood``,
        ``no_progress``; ``unspecified`` if it gave none).
    :param start_m: the episode's start (after jitter), ``target_m`` its target (world,
        m), ``obstacle_speed_mps`` the obstacle's speed while it moves (0: it hovers);
        read by :func:`cf_overtake.coverage.coverage_table`.
    :param setpoint_step_rms_deg: attitude mode: how much the roll and pitch setpoints
        changed per step, RMS, from the hover the episode starts at (deg);
        ``setpoint_step_max_deg`` the largest change (None in rotor-speed mode).
    """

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
    scenario: str = ""
    interventions: int | None = None
    interventions_by_reason: dict[str, int] | None = None
    start_m: list[float] | None = None
    target_m: list[float] | None = None
    obstacle_speed_mps: float | None = None
    setpoint_step_rms_deg: float | None = None
    setpoint_step_max_deg: float | None = None

    def summary(self) -> dict[str, Any]:
        """The episode's figures for the JSON (no trajectories, no per-step times)."""
        rate = None if self.interventions is None else self.interventions / max(self.steps, 1)
        return {
            "seed": self.seed,
            "scenario": self.scenario,
            "success": self.success,
            "collision": self.collision,
            "crashed": self.crashed,
            "steps": self.steps,
            "time_to_target_s": self.time_to_target_s,
            "min_separation_m": self.min_separation_m,
            "interventions": self.interventions,
            "intervention_rate": rate,
            "interventions_by_reason": self.interventions_by_reason,
            "start_m": self.start_m,
            "target_m": self.target_m,
            "obstacle_speed_mps": self.obstacle_speed_mps,
            "setpoint_step_rms_deg": self.setpoint_step_rms_deg,
            "setpoint_step_max_deg": self.setpoint_step_max_deg,
        }


def _make_env(config: EvalConfig, render: bool = False) -> Any:
    import gymnasium as gym

    import cf_overtake  # noqa: F401  (registers the env)

    kwargs = config.env_kwargs()
    if render:  # the video: plan, trail and text drawn (cf_overtake.envs.decorations)
        kwargs.update(render_mode="rgb_array", decorations=kwargs.get("decorations", True))
    return gym.make(ENV_ID, max_episode_steps=config.episode_limit(), **kwargs)


def _make_policy(config: EvalConfig, env: Any = None) -> Any:
    from cf_overtake.policies import load_policy

    return load_policy(config.policy, env if env is not None else config.env_kwargs(),
                       **config.policy_options)  # fmt: skip


def run_episode(
    env: Any, policy: Any, seed: int, *, record: bool = False, frames: Any = None
) -> EpisodeResult:
    """Fly one episode; with ``record`` keep the trajectory, with ``frames`` (a list, or
    anything with ``append``) the rendered frames."""
    from cf_overtake.policies.base import Filtering, ScenarioAware

    obs, info = env.reset(seed=seed)
    policy.reset()
    if isinstance(policy, ScenarioAware):
        policy.set_scenario(env.unwrapped.scenario)
    scenario = env.unwrapped.scenario
    moving = scenario.obstacle_duration_s > 0
    filtering = isinstance(policy, Filtering)
    hover = env.unwrapped.params.hover_rpm
    dt = env.unwrapped.control_dt_s
    compute, statuses, effort, interventions = [], {}, 0.0, 0
    by_reason: dict[str, int] = {}
    min_sep = float(info["separation_m"])
    traj: dict[str, list] = {"time_s": [0.0], "states": [info["ego_state"]],
                             "obstacle_m": [info["obstacle_pos"]], "controls_rpm": []}  # fmt: skip
    if frames is not None:
        frames.append(env.render())
    steps, success, collision, crashed = 0, False, False, False
    attitude = env.unwrapped.control is ControlMode.ATTITUDE
    tilts = [env.unwrapped.hover_action[:2]]  # roll, pitch as sent (normalised)
    while True:
        action = policy.act(obs)
        if attitude:
            tilts.append(np.asarray(action[:2], dtype=float))
        diag = policy.diagnostics
        compute.append(float(diag.compute_ms))
        statuses[diag.status] = statuses.get(diag.status, 0) + 1
        if diag.status.startswith("filtered"):
            interventions += 1
            reason = str(diag.extra.get("intervention_reason") or "unspecified")
            by_reason[reason] = by_reason.get(reason, 0) + 1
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
    step_rms, step_max = (
        setpoint_steps_deg(np.degrees(MAX_TILT_RAD * np.asarray(tilts)))
        if attitude
        else (None, None)
    )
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
        scenario=str(env.unwrapped.scenario.name),
        interventions=interventions if filtering else None,
        interventions_by_reason=by_reason if filtering else None,
        start_m=[float(v) for v in scenario.start_m],
        target_m=[float(v) for v in scenario.target_m],
        obstacle_speed_mps=float(np.linalg.norm(scenario.obstacle_velocity_mps)) if moving else 0.0,
        setpoint_step_rms_deg=step_rms,
        setpoint_step_max_deg=step_max,
    )


# ---------------------------------------------------------------- workers
def _build_worker(config: EvalConfig) -> Callable[[int], EpisodeResult]:
    """A worker's env and policy, built once; the function that flies one seed on them
    (the task of cf_overtake.parallel: a seed, with this config's scenario, policy and
    env options)."""
    env = _make_env(config)
    policy = _make_policy(config, env)

    def episode(seed: int) -> EpisodeResult:
        return run_episode(env, policy, seed)

    return episode


# ---------------------------------------------------------------- metrics
def _setpoint_steps(results: list[EpisodeResult]) -> dict[str, float | None] | None:
    """Attitude mode: the roll / pitch setpoint steps over all episodes (deg): the RMS
    pooled over every step, the median of the episodes' RMS, and the largest step;
    None in rotor-speed mode."""
    rows = [r for r in results if r.setpoint_step_rms_deg is not None]
    if not rows:
        return None
    rms = np.array([r.setpoint_step_rms_deg for r in rows], dtype=float)
    weights = np.array([r.steps for r in rows], dtype=float)
    ok = np.isfinite(rms)
    return {
        "rms": float(np.sqrt(np.average(rms[ok] ** 2, weights=weights[ok]))) if ok.any() else None,
        "episode_rms_median": float(np.median(rms[ok])) if ok.any() else None,
        "max": float(np.nanmax([r.setpoint_step_max_deg for r in rows])) if ok.any() else None,
    }


def _rate(flags: list[bool]) -> float | None:
    return float(np.mean(flags)) if flags else None


def _intervention_rate(results: list[EpisodeResult]) -> float | None:
    filtered = [r for r in results if r.interventions is not None]
    if not filtered:
        return None
    return sum(r.interventions or 0 for r in filtered) / max(sum(r.steps for r in filtered), 1)


def _intervention_rate_by_reason(results: list[EpisodeResult]) -> dict[str, float] | None:
    """The intervention rate split by the filter's reason (fractions of all steps)."""
    filtered = [r for r in results if r.interventions is not None]
    if not filtered:
        return None
    steps, counts = max(sum(r.steps for r in filtered), 1), {}
    for r in filtered:
        for reason, n in (r.interventions_by_reason or {}).items():
            counts[reason] = counts.get(reason, 0) + n
    return {reason: n / steps for reason, n in sorted(counts.items())}


def aggregate(results: list[EpisodeResult], budget_ms: float) -> dict[str, Any]:
    """The evaluation's figures from its episodes (None where there is nothing to measure).

    With a safety filter, ``intervention_rate`` is the fraction of all steps on which the
    filter applied the expert's action (also per scenario, in ``by_scenario``),
    ``intervention_rate_by_reason`` the same split by the filter's reason (``safety``,
    ``ood``, ``no_progress``: :mod:`cf_overtake.policies.monitor`), and
    ``expert_flew_most_steps`` says whether that exceeds :data:`EXPERT_FLIES_MOST`: then
    the success rate is the expert's, not the student's.
    """
    compute = np.concatenate([r.compute_ms for r in results]) if results else np.zeros(0)
    seps = np.array([r.min_separation_m for r in results])
    ttt = np.array([r.time_to_target_s for r in results])
    statuses: dict[str, int] = {}
    for r in results:
        for k, v in r.statuses.items():
            statuses[k] = statuses.get(k, 0) + v
    n = len(results)

    def stat(values: np.ndarray, f: Any) -> float | None:
        finite = values[np.isfinite(values)] if values.size else values
        return float(f(finite)) if finite.size else None

    by_scenario: dict[str, dict[str, Any]] = {}
    for name in sorted({r.scenario for r in results}):
        group = [r for r in results if r.scenario == name]
        by_scenario[name] = {
            "episodes": len(group),
            "success_rate": _rate([r.success for r in group]),
            "collision_rate": _rate([r.collision for r in group]),
            "intervention_rate": _intervention_rate(group),
            "intervention_rate_by_reason": _intervention_rate_by_reason(group),
        }
    intervention_rate = _intervention_rate(results)
    metrics = {
        "episodes": n,
        "success_rate": _rate([r.success for r in results]),
        "collision_rate": _rate([r.collision for r in results]),
        "crash_rate": _rate([r.crashed for r in results]),
        "intervention_rate": intervention_rate,
        "intervention_rate_by_reason": _intervention_rate_by_reason(results),
        "expert_flew_most_steps": (
            None if intervention_rate is None else intervention_rate > EXPERT_FLIES_MOST
        ),
        "by_scenario": by_scenario,
        "min_separation_m": {
            "min": stat(seps, np.min),
            "p5": stat(seps, lambda v: np.percentile(v, 5)),
            "median": stat(seps, np.median),
        },
        "time_to_target_s": {"median": stat(ttt, np.median), "max": stat(ttt, np.max)},
        "setpoint_steps_deg": _setpoint_steps(results),
        "control_effort_krpm2_per_step": (
            float(np.mean([r.control_effort_krpm2 for r in results])) if n else None
        ),
        "compute_ms": {
            "median": stat(compute, np.median),
            "p95": stat(compute, lambda v: np.percentile(v, 95)),
            "p99": stat(compute, lambda v: np.percentile(v, 99)),
            "max": stat(compute, np.max),
            "budget_ms": budget_ms,
            "over_budget_fraction": float(np.mean(compute > budget_ms)) if compute.size else None,
        },
        "statuses": statuses,
        "failed_seeds": sorted(r.seed for r in results if not r.success),
        "coverage": coverage_table(r.summary() for r in results),
    }
    if metrics["expert_flew_most_steps"]:
        metrics["note"] = (
            f"the safety filter applied the expert's action on {100 * intervention_rate:.0f} % "
            "of the steps: the expert flew most of these episodes, not the student"
        )
    return metrics


# ---------------------------------------------------------------- output paths
def check_output_paths(
    json_path: str | Path | None = None,
    plots_dir: str | Path | None = None,
    video_path: str | Path | None = None,
) -> None:
    """Refuse output paths that could not be written, before anything runs.

    :raises ValueError: a folder given as a file, a file given as a folder, a place
        that cannot be written, a video that is not ``.mp4``, or two outputs on the same
        path (one would overwrite the other).
    """
    from cf_overtake.cli import check_distinct_outputs, check_output_file, check_output_folder

    check_distinct_outputs({"--json": json_path, "--video": video_path, "--plots": plots_dir})

    if json_path is not None:
        check_output_file(json_path, "--json")
    if video_path is not None:
        check_output_file(video_path, "--video", suffix=".mp4")
    if plots_dir is not None:
        check_output_folder(plots_dir, f"--plots {plots_dir}")


# ---------------------------------------------------------------- evaluation
def evaluate(
    config: EvalConfig,
    *,
    json_path: str | Path | None = None,
    plots_dir: str | Path | None = None,
    video_path: str | Path | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Run the evaluation; write JSON, figures and a video if asked; return the metrics.

    :raises ValueError: a bad configuration, policy or output path (before any episode).
    :raises EvaluationInterrupted: on Ctrl-C, after the finished episodes were written.
    """
    config.check()
    spec = config.executor_spec()
    spec.check()  # Ray missing or an address that does not answer: before anything runs
    check_output_paths(json_path, plots_dir, video_path)
    json_path = Path(json_path) if json_path is not None else None
    t0 = time.perf_counter()
    env = _make_env(config)  # bad env options fail here, before any episode
    _make_policy(config, env)  # ... and a bad policy; builds the solver cache once
    env.close()
    seeds = [config.seed + i for i in range(config.episodes)]
    budget_ms = 1e3 * float(config.env_options.get("control_dt_s", 0.02))
    header = {"config": _plain(asdict(config)), "episodes_planned": config.episodes}

    failures: list[TaskFailure] = []

    def report(results: list[EpisodeResult], **state: Any) -> dict[str, Any]:
        ordered = sorted(results, key=lambda r: r.seed)
        return {
            **state,
            **aggregate(ordered, budget_ms),
            **header,
            "episodes_failed": _failed_tasks(failures),
            "wall_time_s": time.perf_counter() - t0,
            "per_episode": [r.summary() for r in ordered],
        }

    def save(metrics: dict[str, Any]) -> None:
        if json_path is not None:
            write_json(json_path, metrics)

    results: list[EpisodeResult] = []
    save(report(results, complete=False))
    bar = tqdm(total=len(seeds), desc=f"{config.policy} on {config.scenario}", unit="ep",
               disable=not progress)  # fmt: skip
    executor = Executor(partial(_build_worker, config), spec)
    try:
        for outcome in executor.map(seeds):
            if isinstance(outcome, TaskFailure):
                failures.append(outcome)
                bar.set_postfix(failed=len(failures))
            else:
                results.append(outcome)
            save(report(results, complete=False))
            bar.update()
    except KeyboardInterrupt:
        bar.close()
        executor.close()
        save(report(results, complete=False, interrupted=True))
        raise EvaluationInterrupted(len(results), json_path) from None
    finally:
        executor.close()
    bar.close()
    metrics = report(results, complete=True)
    if plots_dir is not None or video_path is not None:
        metrics["representative_seed"] = seeds[0]
        try:
            _representative(config, seeds[0], plots_dir, video_path)
        except KeyboardInterrupt:  # the episodes are kept; the video is not left half-written
            during = " and ".join(
                w for w, p in (("figures", plots_dir), ("video", video_path)) if p is not None
            )
            save({**metrics, "interrupted": True, "interrupted_during": during})
            raise EvaluationInterrupted(len(results), json_path, during) from None
    save(metrics)
    return metrics


def _failed_tasks(failures: list[TaskFailure]) -> list[dict[str, Any]]:
    """Episodes without a result (their worker died twice, or they raised), by seed,
    with the last line of the error."""
    rows = [{"seed": int(f.task), "attempts": f.attempts,
             "error": (f.error.strip().splitlines() or [""])[-1]} for f in failures]  # fmt: skip
    return sorted(rows, key=lambda r: r["seed"])


def _plain(value: Any) -> Any:
    """``value`` as JSON values; objects (e.g. ``CrazyflieParams``) as their repr."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if value is None or isinstance(value, bool | int | str):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    return to_jsonable(value)


def _representative(
    config: EvalConfig, seed: int, plots_dir: str | Path | None, video_path: str | Path | None
) -> EpisodeResult:
    """Re-fly one episode with recording: figures like the report's Fig. 3-6, and an mp4."""
    from cf_overtake.plots import save_flight_figures
    from cf_overtake.video import film_episode

    env = _make_env(config, render=video_path is not None)
    policy = _make_policy(config, env)
    if video_path is not None:
        result = film_episode(env, policy, seed, video_path, label=Path(str(config.policy)).stem)
    else:
        result = run_episode(env, policy, seed, record=True)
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
    env.close()
    return result
