"""DAgger rollouts: the mixture policy flies, the expert labels every visited state.

Rollouts run on the executor of cf_overtake.parallel (local processes, or Ray with
``backend="ray"`` / ``ray_address``); each worker builds one env and one labelling expert
once and flies many episodes. The student travels to them as NumPy weights (no torch in
the workers).
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from functools import partial
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from cf_overtake.distill.config import DistillConfig, beta_schedule
from cf_overtake.dynamics import RATE
from cf_overtake.parallel import Backend, Executor, TaskFailure
from cf_overtake.policies.history import ObservationHistory
from cf_overtake.policies.student import StudentNetwork

__all__ = [
    "RolloutTask",
    "EpisodeRecord",
    "RolloutPool",
    "run_rollout",
    "make_expert",
    "Teacher",
    "rollout_tasks",
    "collect",
    "RolloutsFailedError",
]


@dataclass(frozen=True)
class RolloutTask:
    """One rollout: which episode, how much expert, which student (None: expert only)."""

    iteration: int
    episode: int
    seed: int
    scenario: str
    beta: float
    student: StudentNetwork | None


@dataclass
class EpisodeRecord:
    """One rollout's labelled states and outcome.

    :param observations: visited observations (T, 26) float32.
    :param expert_actions: the expert's action at each (T, 4) float32.
    :param label_ok: the expert's solve succeeded there (T,) (only those train).
    :param expert_applied: whose action was applied (T,).
    :param family: the scenario drawn (``mixed`` draws a family per episode).
    """

    iteration: int
    episode: int
    seed: int
    scenario: str
    family: str
    beta: float
    observations: np.ndarray
    expert_actions: np.ndarray
    label_ok: np.ndarray
    expert_applied: np.ndarray
    success: bool
    collision: bool
    crashed: bool
    steps: int
    min_separation_m: float
    expert_ms_median: float

    def summary(self) -> dict[str, Any]:
        """Outcome figures (no arrays)."""
        return {
            "iteration": self.iteration, "episode": self.episode, "seed": self.seed,
            "scenario": self.scenario, "family": self.family, "beta": self.beta,
            "success": self.success, "collision": self.collision, "crashed": self.crashed,
            "steps": self.steps, "min_separation_m": self.min_separation_m,
            "student_fraction": float(1.0 - np.mean(self.expert_applied)),
            "label_failures": int(np.sum(~self.label_ok)),
            "expert_ms_median": self.expert_ms_median,
        }  # fmt: skip


class Teacher:
    """The labelling expert of each episode.

    With ``privileged`` the teacher is told the episode's true conditions
    (``env.unwrapped.conditions``, which the student never sees): its delay compensation
    predicts over the episode's drawn action delay, and its disturbance estimate starts
    at the drawn drone's hover error (mass, thrust) instead of at 0, so the labels are
    what the expert would do knowing the drone it flies. Without, every episode gets the
    deployed expert: the env's nominal delay (estimated online within the env's delay
    range, if it draws one), its disturbance estimate from 0.

    :param build: the expert told an action delay (control steps), or, given None, the
        deployed one; built on first use and kept (one OCP: the solver is compiled once).
    :param privileged: see above.
    """

    def __init__(self, build: Callable[[int | None], Any], privileged: bool) -> None:
        self._build = build
        self._experts: dict[int | None, Any] = {}
        self.privileged = bool(privileged)

    def start_episode(self, env: Any) -> Any:
        """The expert of the episode ``env`` has just reset to, reset and told the
        scenario (and, if privileged, the conditions)."""
        from cf_overtake.policies.base import ScenarioAware

        conditions = env.unwrapped.conditions
        delay = conditions.action_delay_steps if self.privileged else None
        if delay not in self._experts:
            self._experts[delay] = self._build(delay)
        expert = self._experts[delay]
        expert.reset()
        if isinstance(expert, ScenarioAware):
            expert.set_scenario(env.unwrapped.scenario)
        if self.privileged:
            expert.disturbance_mps2 = np.array([0.0, 0.0, conditions.hover_disturbance_mps2()])
        return expert

    def view(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        """What the expert reads: the observation, or, privileged, the true one (no
        estimator noise, no observation delay) rebuilt from ``info``."""
        if not self.privileged:
            return obs
        from cf_overtake.envs.observation import OBS_PREV_ACTION, build_observation

        return build_observation(
            info["ego_state"], info["target_pos"], info["obstacle_pos"], info["obstacle_vel"],
            obs[OBS_PREV_ACTION],
        )  # fmt: skip


def run_rollout(env: Any, teacher: Teacher, task: RolloutTask) -> EpisodeRecord:
    """Fly one DAgger episode: label every state with the expert, apply the mixture.

    The expert is stateful (warm start, delay compensation, disturbance estimate), so it
    runs on every step, also when the student's action is applied; it is then told which
    action was really sent (``record_applied``).
    """
    rng = np.random.default_rng([task.seed, 7919])
    obs, info = env.reset(seed=task.seed, options={"scenario": task.scenario})
    scenario = env.unwrapped.scenario
    expert = teacher.start_episode(env)
    memory = None if task.student is None else ObservationHistory(task.student.history_steps)
    observations, labels, ok, applied, compute = [], [], [], [], []
    min_sep = float(info["separation_m"])
    success = collision = crashed = False
    while True:
        label = np.asarray(expert.act(teacher.view(obs, info)), dtype=np.float32)
        diag = expert.diagnostics
        student_input = None if memory is None else memory.push(obs)  # every step
        use_expert = task.student is None or rng.random() < task.beta
        if use_expert:
            action = label
        else:
            action = task.student(student_input)
            expert.record_applied(action)
        observations.append(obs)
        labels.append(label)
        ok.append(diag.status == "ok")
        applied.append(use_expert)
        compute.append(diag.compute_ms)
        obs, _, terminated, truncated, info = env.step(action)
        min_sep = min(min_sep, float(info["separation_m"]))
        success = success or bool(info["is_success"])
        collision = collision or bool(info["collision"])
        crashed = crashed or bool(info["out_of_bounds"]) or bool(info["floor_contact"])
        if terminated or truncated:
            break
    return EpisodeRecord(
        task.iteration, task.episode, task.seed, task.scenario, scenario.name, task.beta,
        np.asarray(observations, dtype=np.float32), np.asarray(labels, dtype=np.float32),
        np.asarray(ok, dtype=bool), np.asarray(applied, dtype=bool),
        success and not collision, collision, crashed, len(labels), min_sep,
        float(np.median(compute)),
    )  # fmt: skip


def make_env(config: DistillConfig) -> Any:
    """A rollout env (its scenario is set per episode at reset)."""
    import gymnasium as gym

    import cf_overtake  # noqa: F401  (registers the env)

    return gym.make(
        "CfOvertake-v0",
        max_episode_steps=config.max_episode_steps,
        **{**config.env_kwargs(config.scenarios[0]), **config.rollout_env_overrides},
    )


def make_expert(config: DistillConfig, action_delay_steps: int | None = None) -> Any:
    """The labelling expert: the MPC (for the run's control mode) with
    ``label_iterations`` RTI iterations per step and the teacher's changes.

    :param action_delay_steps: the delay it compensates (control steps); None: the env's
        nominal ``action_delay_steps``."""
    from cf_overtake.mpc.config import ModelName
    from cf_overtake.policies import load_policy
    from cf_overtake.policies.iterated_mpc import iterated_expert
    from cf_overtake.policies.mpc_policy import MPCPolicy

    expert = load_policy(config.expert, config.env_kwargs(config.scenarios[0]))
    if not isinstance(expert, MPCPolicy):
        raise ValueError(f"the expert must be an MPC policy (.toml), got {config.expert!r}")
    changes: dict[str, Any] = {}
    if config.label_horizon is not None:
        changes["horizon"] = int(config.label_horizon)
    if config.label_safety_margin_m is not None:
        changes["safety_margin_m"] = float(config.label_safety_margin_m)
    if config.label_slack_l1 is not None:
        changes["slack_l1"] = float(config.label_slack_l1)
    if config.label_rate_weight is not None and expert.config.model != ModelName.ATTITUDE:
        q = list(expert.config.q_diag)
        q[RATE] = [float(config.label_rate_weight)] * 3
        changes["q_diag"] = tuple(q)
    if (config.label_attitude_change_weight is not None
            and expert.config.model == ModelName.ATTITUDE):  # fmt: skip
        s = float(config.label_attitude_change_weight)
        changes["attitude_change_r_diag"] = (s, s, *expert.config.attitude_change_r_diag[2:])
    env = expert.env
    if config.label_velocity_bound_mps is not None:
        params = replace(expert.env.params, velocity_bound_mps=config.label_velocity_bound_mps)
        env = replace(env, params=params)
    if action_delay_steps is not None:  # told the delay: nothing to estimate
        env = replace(
            env, action_delay_steps=int(action_delay_steps), action_delay_range_steps=None
        )
    return iterated_expert(expert, config.label_iterations, env, **changes)


def make_teacher(config: DistillConfig) -> Teacher:
    """The run's :class:`Teacher` (privileged if ``config.privileged_teacher``)."""
    return Teacher(partial(make_expert, config), config.privileged_teacher)


def _build_worker(
    config: DistillConfig, own_process: bool
) -> Callable[[RolloutTask], EpisodeRecord]:
    """A worker's env and labelling expert, built once; the function that flies one
    rollout on them."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    if own_process:
        # acados prints failed QPs from C straight to fd 1 (the label is then dropped as
        # not "ok"); a worker process has nothing else to say there.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 1)
        os.close(devnull)
    env, teacher = make_env(config), make_teacher(config)
    teacher.start_episode(env)  # the nominal expert now: a bad setting fails here, at once

    def rollout(task: RolloutTask) -> EpisodeRecord:
        return run_rollout(env, teacher, task)

    return rollout


class RolloutsFailedError(RuntimeError):
    """No rollout of an iteration came back (each failure names its seed)."""


class RolloutPool:
    """Workers, each with one env and one expert, kept for a whole run: processes on
    this machine (``config.workers``; 1: in this process) or Ray actors
    (``config.backend == "ray"`` or ``config.ray_address``).

    :param config: the run (its ``workers``, ``backend``, ``ray_address``, env, expert).
    :ivar failures: the rollouts that came back without a record (worker died twice,
        or the rollout raised), over the pool's life.
    """

    def __init__(self, config: DistillConfig) -> None:
        self.config = config
        spec = config.executor_spec()
        own_process = not (spec.backend is Backend.POOL and config.workers == 1)
        self._executor: Executor | None = Executor(partial(_build_worker, config, own_process),
                                                   spec)  # fmt: skip
        self.failures: list[TaskFailure] = []

    def map(self, tasks: list[RolloutTask]) -> Iterator[EpisodeRecord]:
        """The tasks' records, in completion order; a rollout without a record goes to
        :attr:`failures` (and a warning naming its seed)."""
        if self._executor is None:
            raise RuntimeError("the RolloutPool is closed")
        for outcome in self._executor.map(tasks):
            if isinstance(outcome, TaskFailure):
                self.failures.append(outcome)
                error = (outcome.error.strip().splitlines() or [""])[-1]
                warnings.warn(f"rollout seed {outcome.task.seed} failed after "
                              f"{outcome.attempts} attempt(s): {error}", stacklevel=2)  # fmt: skip
                continue
            yield outcome

    def close(self) -> None:
        """Stop the workers."""
        if self._executor is not None:
            self._executor.close()
            self._executor = None

    def __enter__(self) -> RolloutPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def rollout_tasks(
    config: DistillConfig, iteration: int, student: StudentNetwork | None
) -> list[RolloutTask]:
    """The rollouts of one iteration: seeds, scenarios and the mixture's beta."""
    beta = 1.0 if student is None else beta_schedule(config, iteration)
    names = config.scenarios
    return [
        RolloutTask(iteration, j, config.seed_base + 10_000 * iteration + j,
                    names[j % len(names)], beta, student)
        for j in range(config.episodes_per_iteration)
    ]  # fmt: skip


def collect(
    pool: RolloutPool,
    config: DistillConfig,
    iteration: int,
    student: StudentNetwork | None,
    progress: bool = True,
) -> list[EpisodeRecord]:
    """All rollouts of one iteration, sorted by episode (the same records whatever the
    backend and number of workers: each episode's randomness comes from its own seed).
    Rollouts that failed are left out (``pool.failures`` names them).

    :raises RolloutsFailedError: none came back.
    """
    tasks = rollout_tasks(config, iteration, student)
    bar = tqdm(total=len(tasks), desc=f"DAgger {iteration} rollouts (beta {tasks[0].beta:.2f})",
               unit="ep", disable=not progress)  # fmt: skip
    records: list[EpisodeRecord] = []
    try:
        for rec in pool.map(tasks):
            records.append(rec)
            bar.update()
            bar.set_postfix(success=f"{np.mean([r.success for r in records]):.2f}",
                            samples=sum(r.steps for r in records))  # fmt: skip
    finally:
        bar.close()
    if not records:
        seeds = [f.task.seed for f in pool.failures[-len(tasks) :]]
        last = pool.failures[-1].error.strip().splitlines()[-1] if pool.failures else ""
        raise RolloutsFailedError(
            f"DAgger {iteration}: every rollout failed (seeds {seeds}): {last}"
        )
    return sorted(records, key=lambda r: r.episode)
