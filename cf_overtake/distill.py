"""Distil the MPC expert into a small network by DAgger (Ross et al., 2011).

Iteration i rolls out the mixture policy pi_i = beta_i expert + (1 - beta_i) student
(per step: the expert's action with probability beta_i, else the student's), labels
*every* visited state with the expert's action, aggregates the labels, and retrains
the student on all of them. Iteration 0 has beta = 1 (plain behaviour cloning); the
later ones visit the states the student itself drives into, which is what cures the
covariate shift of behaviour cloning.

- The expert is stateful (warm start, delay compensation, disturbance estimate), so it
  runs in the loop on every step of every rollout, also when the student's action is
  applied; it is then told which rotor speeds were really sent
  (:func:`cf_overtake.policies.safety_filter.record_applied_action`).
- Rollouts run in parallel over spawned processes (each builds one env and one expert
  once); the student travels to them as NumPy weights (no torch in the workers).
- The dataset (observations, expert actions, iteration, episode, labels' solver status)
  and the configuration that made it are saved in the run folder after every
  iteration, with the latest student: :func:`distill` with ``resume=True`` continues
  or extends a run.
- The student is an SB3 ``ActorCriticPolicy`` inside a ``PPO`` model (so ``PPO.load``
  opens it and PPO can fine-tune it) with a fixed observation normalisation
  (:class:`~cf_overtake.policies.student_network.ObservationNormalizer`), trained by
  mean-squared error on the expert's actions in a short torch loop of our own.
- The result: ``student.zip`` (SB3) and ``student_card.json`` (training configuration,
  dataset size, evaluation metrics on held-out seeds, inference time).
"""

from __future__ import annotations

import contextlib
import json
import math
import multiprocessing as mp
import os
import platform
import shutil
import subprocess
import time
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from cf_overtake.dynamics import RATE
from cf_overtake.envs.observation import (
    OBS_OBST_REL_POS,
    OBS_OBST_REL_VEL,
    OBS_POS,
    OBS_PREV_ACTION,
    OBS_QUAT,
    OBS_RATE,
    OBS_SIZE,
    OBS_TARGET_REL,
    OBS_VEL,
)
from cf_overtake.evaluate import DEFAULT_ENV_OPTIONS
from cf_overtake.policies.student import STUDENT_META_KEY, StudentNetwork, StudentPolicy

__all__ = [
    "DistillConfig",
    "Dataset",
    "EpisodeRecord",
    "RolloutTask",
    "beta_schedule",
    "collect",
    "distill",
    "install",
    "make_student_model",
    "train_student",
    "action_mse",
]

CARD_NAME = "student_card.json"
STUDENT_NAME = "student.zip"
_FORMAT = "cf-overtake student card v1"

# Floors of the normalisation's std, per observation block (m, -, m/s, rad/s, -): the
# expert's own data barely vary in some components (qw, rates), and dividing by a
# tiny std would blow up the student's inputs on the states it drives into itself.
_STD_FLOOR = np.zeros(OBS_SIZE)
for _block, _floor in (
    (OBS_POS, 0.05), (OBS_TARGET_REL, 0.05), (OBS_QUAT, 0.02), (OBS_VEL, 0.02),
    (OBS_RATE, 0.05), (OBS_OBST_REL_POS, 0.05), (OBS_OBST_REL_VEL, 0.02),
    (OBS_PREV_ACTION, 0.01),
):  # fmt: skip
    _STD_FLOOR[_block] = _floor
del _block, _floor


@dataclass
class DistillConfig:
    """One distillation run (every field is a flag of ``scripts/distill.py``)."""

    iterations: int = 10
    """DAgger iterations (iteration 0 is behaviour cloning: beta = 1)."""
    episodes_per_iteration: int = 48
    """Rollouts per iteration, spread evenly over ``scenarios``."""
    scenarios: tuple[str, ...] = ("seed", "overtake", "crossing", "overtake")
    """Env scenarios of the rollouts (episode j uses scenarios[j % len]; the overtake,
    the tightest pass, twice as often)."""
    beta0: float = 1.0
    """Probability of applying the expert's action in iteration 0."""
    beta_decay: float = 0.5
    """beta_i = beta0 * beta_decay**i."""
    env_options: dict[str, Any] = field(default_factory=lambda: dict(DEFAULT_ENV_OPTIONS))
    """Env keyword arguments of the rollouts (default: the evaluator's realism)."""
    rollout_env_overrides: dict[str, Any] = field(
        default_factory=lambda: {"terminate_on_success": False}
    )
    """Env keyword arguments of the rollouts only (not of the evaluation): by default the
    drone keeps hovering at the target after the success, so the dataset holds the
    precise hover that success needs (episodes end at the target after ~0.2 s else)."""
    max_episode_steps: int = 350
    """Episode length cap of the rollouts (control steps)."""
    expert: str = "mpc"
    """The expert (a name or .toml path for ``load_policy``)."""
    label_iterations: int = 3
    """SQP real-time iterations per expert step in the rollouts (converged labels on the
    student's states; see cf_overtake.policies.iterated_mpc)."""
    label_safety_margin_m: float | None = 0.05
    """Teacher: keep-out margin beyond 3d (m); None: the expert's (1 cm). The expert
    grazes its margin; a student imitating it to ~1 cm would graze 3d itself."""
    label_slack_l1: float | None = 0.0
    """Teacher: L1 penalty of the soft velocity / rate bounds; None: the expert's (1e4).
    The exact L1 penalty makes the expert chatter at the velocity bound (period-2 roll /
    pitch pulses, ~0.009 mean step change); with the L2 penalty alone ~0.002."""
    label_velocity_bound_mps: float | None = 0.22
    """Teacher: body velocity bound of the OCP (m/s); None: params' 0.25. Without the L1
    penalty the bound is exceeded a little: 0.22 flies at the expert's ~0.25 m/s."""
    label_rate_weight: float | None = 1.0
    """Teacher: Q weight of the body rates; None: the report's 1e-5. The expert brakes at
    the target with up to ~0.45 rad/s; with 1.0 ~0.24 (+0.06 s to the target): a
    student's small errors in that manoeuvre then stay small (it tumbled otherwise)."""
    seed_base: int = 1_000_000
    """Rollout seeds are seed_base + 10000 * iteration + episode (kept off eval_seed's)."""
    seed: int = 0
    """Seed of the network's initialisation and of the minibatch order."""
    workers: int = 2
    """Rollout / evaluation processes (1: in this process)."""
    net_arch: tuple[int, ...] = (128, 128)
    """Hidden layer widths of the actor (and of the critic)."""
    learning_rate: float = 1e-3
    """Adam's step size at the start of every iteration's training (cosine to 1/10)."""
    batch_size: int = 512
    """Minibatch size (samples)."""
    epochs_per_iteration: int = 15
    """Passes over the aggregated dataset after each iteration."""
    final_epochs: int = 80
    """Passes after the last iteration."""
    holdout_every: int = 10
    """Every n-th episode is held out of training to measure the action error."""
    log_std_init: float = -3.0
    """Log std of the policy's Gaussian (only PPO fine-tuning samples from it)."""
    select_from_last: int = 3
    """Model selection: the students after the last n iterations are flown on validation
    seeds and the best is kept (1: the last one, no selection)."""
    validation_episodes: int = 20
    """Episodes per training scenario of each candidate in the model selection."""
    validation_seed: int = 900_000
    """First validation seed (off the training seeds and eval_seed's)."""
    eval_scenarios: tuple[str, ...] = ("seed", "overtake", "crossing", "random")
    """Scenarios of the final evaluation ("random" was not trained on: generalisation)."""
    eval_episodes: int = 50
    """Student episodes per evaluation scenario (0: no evaluation)."""
    eval_expert_episodes: int = 50
    """Expert episodes per scenario on the same seeds, for comparison (0: skip)."""
    eval_filter_episodes: int = 20
    """Episodes per scenario of the student with the safety filter (0: skip)."""
    eval_seed: int = 5000
    """First evaluation seed (not used in training)."""
    finetune_steps: int = 0
    """PPO fine-tuning env steps after distillation (0: none)."""
    finetune_learning_rate: float = 3e-5
    """PPO's step size when fine-tuning."""
    finetune_value_warmup: float = 0.3
    """Fraction of the fine-tuning steps that train the critic only (actor frozen)."""
    finetune_log_std: float = -4.5
    """Log std of PPO's exploration noise when fine-tuning (-4.5: ~0.011, ~120 RPM; the
    attitude reacts to ~100 RPM of differential speed within a few steps)."""

    def __post_init__(self) -> None:
        self.scenarios = tuple(self.scenarios)
        self.eval_scenarios = tuple(self.eval_scenarios)
        self.net_arch = tuple(int(n) for n in self.net_arch)
        for name in ("iterations", "episodes_per_iteration", "max_episode_steps", "workers",
                     "batch_size", "holdout_every"):  # fmt: skip
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)!r}")
        if not (0.0 <= self.beta0 <= 1.0 and 0.0 <= self.beta_decay <= 1.0):
            raise ValueError("beta0 and beta_decay must lie in [0, 1]")
        if not self.scenarios:
            raise ValueError("scenarios must name at least one env scenario")
        lo, hi = self.seed_base, self.seed_base + 10_000 * (self.iterations + 1000)
        n_eval = max(self.eval_episodes, self.eval_expert_episodes, self.eval_filter_episodes)
        ranges = {"eval": (self.eval_seed, self.eval_seed + n_eval),
                  "validation": (self.validation_seed,
                                 self.validation_seed + self.validation_episodes),
                  "training": (lo, hi)}  # fmt: skip
        for a, b in (("eval", "training"), ("validation", "training"), ("eval", "validation")):
            (a0, a1), (b0, b1) = ranges[a], ranges[b]
            if a0 < b1 and b0 < a1:
                raise ValueError(
                    f"{a} seeds [{a0}, {a1}) overlap the {b} seeds [{b0}, {b1}): move "
                    "eval_seed, validation_seed or seed_base"
                )

    def env_kwargs(self, scenario: str) -> dict[str, Any]:
        """Keyword arguments of an env of this run."""
        return {"scenario": scenario, **self.env_options}

    def to_json(self) -> dict[str, Any]:
        """A JSON-able dict (tuples as lists)."""
        return json.loads(json.dumps(asdict(self)))

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> DistillConfig:
        """The inverse of :meth:`to_json`; unknown keys raise ``ValueError``."""
        names = {f.name for f in fields(cls)}
        unknown = set(data) - names
        if unknown:
            raise ValueError(f"unknown DistillConfig field(s) {sorted(unknown)}")
        return cls(**data)


DATA_FIELDS = ("scenarios", "env_options", "rollout_env_overrides", "max_episode_steps",
               "expert", "label_iterations", "label_safety_margin_m", "label_slack_l1",
               "label_velocity_bound_mps", "label_rate_weight", "seed_base", "net_arch",
               "log_std_init")  # fmt: skip
"""Fields a resumed run must keep (they shaped the dataset or the saved network)."""


def beta_schedule(config: DistillConfig, iteration: int) -> float:
    """Probability of applying the expert's action in ``iteration``."""
    return float(config.beta0 * config.beta_decay**iteration)


# ====================================================================== rollouts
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
    """

    iteration: int
    episode: int
    seed: int
    scenario: str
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
            "scenario": self.scenario, "beta": self.beta, "success": self.success,
            "collision": self.collision, "crashed": self.crashed, "steps": self.steps,
            "min_separation_m": self.min_separation_m,
            "student_fraction": float(1.0 - np.mean(self.expert_applied)),
            "label_failures": int(np.sum(~self.label_ok)),
            "expert_ms_median": self.expert_ms_median,
        }  # fmt: skip


def run_rollout(env: Any, expert: Any, task: RolloutTask) -> EpisodeRecord:
    """Fly one DAgger episode: label every state with the expert, apply the mixture."""
    from cf_overtake.policies.safety_filter import record_applied_action

    rng = np.random.default_rng([task.seed, 7919])
    obs, info = env.reset(seed=task.seed, options={"scenario": task.scenario})
    expert.reset()
    if hasattr(expert, "set_scenario"):
        expert.set_scenario(env.unwrapped.scenario)
    observations, labels, ok, applied, compute = [], [], [], [], []
    min_sep = float(info["separation_m"])
    success = collision = crashed = False
    while True:
        label = np.asarray(expert.act(obs), dtype=np.float32)
        diag = expert.diagnostics
        use_expert = task.student is None or rng.random() < task.beta
        if use_expert:
            action = label
        else:
            action = task.student(obs)
            record_applied_action(expert, action)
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
        task.iteration, task.episode, task.seed, task.scenario, task.beta,
        np.asarray(observations, dtype=np.float32), np.asarray(labels, dtype=np.float32),
        np.asarray(ok, dtype=bool), np.asarray(applied, dtype=bool),
        success and not collision, collision, crashed, len(labels), min_sep,
        float(np.median(compute)),
    )  # fmt: skip


_WORKER: dict[str, Any] = {}


def _make_env(config: DistillConfig) -> Any:
    import gymnasium as gym

    import cf_overtake  # noqa: F401  (registers the env)

    return gym.make(
        "CfOvertake-v0",
        max_episode_steps=config.max_episode_steps,
        **{**config.env_kwargs(config.scenarios[0]), **config.rollout_env_overrides},
    )


def _make_expert(config: DistillConfig) -> Any:
    """The labelling expert: the MPC with ``label_iterations`` RTI iterations per step."""
    from cf_overtake.policies import load_policy
    from cf_overtake.policies.iterated_mpc import iterated_expert
    from cf_overtake.policies.mpc_policy import MPCPolicy

    expert = load_policy(config.expert, config.env_kwargs(config.scenarios[0]))
    if not isinstance(expert, MPCPolicy):
        raise ValueError(f"the expert must be an MPC policy (.toml), got {config.expert!r}")
    changes: dict[str, Any] = {}
    if config.label_safety_margin_m is not None:
        changes["safety_margin_m"] = float(config.label_safety_margin_m)
    if config.label_slack_l1 is not None:
        changes["slack_l1"] = float(config.label_slack_l1)
    if config.label_rate_weight is not None:
        q = list(expert.config.q_diag)
        q[RATE] = [float(config.label_rate_weight)] * 3
        changes["q_diag"] = tuple(q)
    env = None
    if config.label_velocity_bound_mps is not None:
        params = replace(expert.env.params, velocity_bound_mps=config.label_velocity_bound_mps)
        env = replace(expert.env, params=params)
    return iterated_expert(expert, config.label_iterations, env, **changes)


def _worker_init(config: DistillConfig) -> None:
    os.environ.setdefault("MUJOCO_GL", "egl")
    # acados prints failed QPs from C straight to fd 1 (the label is then dropped as not
    # "ok"); the workers have nothing else to say there.
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    os.close(devnull)
    _WORKER["env"] = _make_env(config)
    _WORKER["expert"] = _make_expert(config)


def _worker_rollout(task: RolloutTask) -> EpisodeRecord:
    return run_rollout(_WORKER["env"], _WORKER["expert"], task)


class RolloutPool:
    """Worker processes (spawned), each with one env and one expert, kept for a whole run.

    :param config: the run (its ``workers``, env and expert).
    """

    def __init__(self, config: DistillConfig) -> None:
        self.config = config
        self._pool: ProcessPoolExecutor | None = None
        if config.workers > 1:
            self._pool = ProcessPoolExecutor(
                config.workers, mp_context=mp.get_context("spawn"),
                initializer=_worker_init, initargs=(config,),
            )  # fmt: skip
        else:
            _WORKER["env"], _WORKER["expert"] = _make_env(config), _make_expert(config)

    def map(self, tasks: list[RolloutTask]) -> Iterator[EpisodeRecord]:
        """The tasks' records, in completion order."""
        if self._pool is None:
            for task in tasks:
                yield _worker_rollout(task)
            return
        futures = [self._pool.submit(_worker_rollout, t) for t in tasks]
        for fut in as_completed(futures):
            yield fut.result()

    def close(self) -> None:
        """Stop the workers."""
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)
            self._pool = None

    def __enter__(self) -> RolloutPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def collect(
    pool: RolloutPool,
    config: DistillConfig,
    iteration: int,
    student: StudentNetwork | None,
    progress: bool = True,
) -> list[EpisodeRecord]:
    """All rollouts of one iteration (sorted by episode)."""
    beta = 1.0 if student is None else beta_schedule(config, iteration)
    n, names = config.episodes_per_iteration, config.scenarios
    tasks = [
        RolloutTask(iteration, j, config.seed_base + 10_000 * iteration + j,
                    names[j % len(names)], beta, student)
        for j in range(n)
    ]  # fmt: skip
    bar = tqdm(total=n, desc=f"DAgger {iteration} rollouts (beta {beta:.2f})", unit="ep",
               disable=not progress)  # fmt: skip
    records: list[EpisodeRecord] = []
    for rec in pool.map(tasks):
        records.append(rec)
        bar.update()
        bar.set_postfix(success=f"{np.mean([r.success for r in records]):.2f}",
                        samples=sum(r.steps for r in records))  # fmt: skip
    bar.close()
    return sorted(records, key=lambda r: r.episode)


# ====================================================================== dataset
@dataclass
class Dataset:
    """The aggregated DAgger dataset (one row per visited state).

    :param observations: (n, 26) float32.
    :param actions: expert actions (n, 4) float32.
    :param iteration: DAgger iteration of each row (n,).
    :param episode: global episode index of each row (n,).
    :param label_ok: the expert's solve succeeded (n,).
    :param episodes: per-episode summaries (JSON-able), in order.
    """

    observations: np.ndarray = field(default_factory=lambda: np.zeros((0, OBS_SIZE), np.float32))
    actions: np.ndarray = field(default_factory=lambda: np.zeros((0, 4), np.float32))
    iteration: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))
    episode: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))
    label_ok: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    episodes: list[dict[str, Any]] = field(default_factory=list)

    def __len__(self) -> int:
        return int(self.actions.shape[0])

    @property
    def iterations_done(self) -> int:
        """Number of DAgger iterations in the dataset."""
        return int(self.iteration.max()) + 1 if len(self) else 0

    def add(self, records: list[EpisodeRecord]) -> None:
        """Append one iteration's episodes."""
        first = len(self.episodes)
        obs, act, it, ep, ok = [self.observations], [self.actions], [self.iteration], \
            [self.episode], [self.label_ok]  # fmt: skip
        for k, r in enumerate(records):
            obs.append(r.observations)
            act.append(r.expert_actions)
            it.append(np.full(r.steps, r.iteration, np.int32))
            ep.append(np.full(r.steps, first + k, np.int32))
            ok.append(r.label_ok)
            self.episodes.append(r.summary())
        self.observations = np.concatenate(obs).astype(np.float32)
        self.actions = np.concatenate(act).astype(np.float32)
        self.iteration = np.concatenate(it)
        self.episode = np.concatenate(ep)
        self.label_ok = np.concatenate(ok)

    def split(self, holdout_every: int) -> tuple[np.ndarray, np.ndarray]:
        """Row masks (train, held out): every ``holdout_every``-th episode is held out,
        and rows whose label failed are in neither."""
        held = (self.episode % holdout_every) == holdout_every - 1
        return ~held & self.label_ok, held & self.label_ok

    def save(self, folder: Path, config: DistillConfig) -> None:
        """``dataset.npz`` and ``dataset.json`` (config, episode summaries), atomically."""
        folder.mkdir(parents=True, exist_ok=True)
        tmp = folder / "dataset.tmp.npz"
        np.savez_compressed(tmp, observations=self.observations, actions=self.actions,
                            iteration=self.iteration, episode=self.episode,
                            label_ok=self.label_ok)  # fmt: skip
        tmp.replace(folder / "dataset.npz")
        meta = {"config": config.to_json(), "samples": len(self),
                "iterations_done": self.iterations_done, "episodes": self.episodes}  # fmt: skip
        _write_json(folder / "dataset.json", meta)

    @classmethod
    def load(cls, folder: Path) -> tuple[Dataset, DistillConfig]:
        """The dataset and the configuration that made it."""
        path = folder / "dataset.npz"
        if not path.is_file():
            raise FileNotFoundError(f"no dataset in {folder}: start a run without resume")
        meta = json.loads((folder / "dataset.json").read_text())
        with np.load(path) as z:
            data = cls(z["observations"], z["actions"], z["iteration"], z["episode"],
                       z["label_ok"], meta["episodes"])  # fmt: skip
        return data, DistillConfig.from_json(meta["config"])


# ====================================================================== student
def _training_env(config: DistillConfig, n_envs: int = 1) -> Any:
    """A DummyVecEnv over the rollout scenarios (PPO wants an env to be built)."""
    import gymnasium as gym
    from stable_baselines3.common.vec_env import DummyVecEnv

    import cf_overtake  # noqa: F401

    def factory(name: str) -> Any:
        return lambda: gym.make("CfOvertake-v0", max_episode_steps=config.max_episode_steps,
                                **config.env_kwargs(name))  # fmt: skip

    names = [config.scenarios[i % len(config.scenarios)] for i in range(n_envs)]
    return DummyVecEnv([factory(n) for n in names])


def make_student_model(config: DistillConfig, data: Dataset) -> Any:
    """A fresh PPO model whose policy is the student, normalised on ``data``'s states."""
    import torch
    from stable_baselines3 import PPO

    from cf_overtake.policies.student_network import normalizer_stats, student_policy_kwargs

    train, _ = data.split(config.holdout_every)
    mean, std = normalizer_stats(data.observations[train], _STD_FLOOR)
    torch.manual_seed(config.seed)
    model = PPO(
        "MlpPolicy",
        _training_env(config, n_envs=len(config.scenarios)),
        learning_rate=config.finetune_learning_rate,
        n_steps=512,
        batch_size=256,
        n_epochs=5,
        gamma=0.99,
        gae_lambda=0.95,
        clip_range=0.1,
        ent_coef=0.0,
        target_kl=0.02,
        policy_kwargs=student_policy_kwargs(mean, std, config.net_arch, config.log_std_init),
        seed=config.seed,
        device="cpu",
        verbose=0,
    )
    # Start from the mean expert action (near hover) rather than from zero (RPM 11000).
    with torch.no_grad():
        model.policy.action_net.bias.copy_(torch.as_tensor(data.actions[train].mean(axis=0)))
    setattr(
        model,
        STUDENT_META_KEY,
        {
            "env_options": dict(config.env_options),
            "control": config.env_options.get("control", "rotor_speeds"),
        },
    )
    return model


def action_mse(network: StudentNetwork, observations: np.ndarray, actions: np.ndarray) -> float:
    """Mean squared error to the expert's actions (normalised action units^2)."""
    if len(actions) == 0:
        return float("nan")
    return float(np.mean((network.batch(observations) - actions) ** 2))


def train_student(
    policy: Any,
    data: Dataset,
    config: DistillConfig,
    epochs: int,
    *,
    progress: bool = True,
    desc: str = "train",
) -> dict[str, Any]:
    """Regress the policy's mean action on the expert's (MSE), Adam with a cosine step size.

    :returns: ``train_mse`` and ``holdout_mse`` per epoch, wall time.
    """
    import torch

    from cf_overtake.policies.student_network import mean_actions

    torch.set_num_threads(1)  # FACTS.md §4: 2 threads are ~20x slower here
    train, held = data.split(config.holdout_every)
    x = torch.as_tensor(data.observations[train])
    y = torch.as_tensor(data.actions[train])
    xh = torch.as_tensor(data.observations[held])
    yh = torch.as_tensor(data.actions[held])
    params = [*policy.mlp_extractor.policy_net.parameters(), *policy.action_net.parameters()]
    optimizer = torch.optim.Adam(params, lr=config.learning_rate)
    n = len(y)
    steps_per_epoch = max(1, math.ceil(n / config.batch_size))
    total = max(1, epochs * steps_per_epoch)
    schedule = torch.optim.lr_scheduler.LambdaLR(
        optimizer, lambda k: 0.1 + 0.9 * 0.5 * (1.0 + math.cos(math.pi * min(k / total, 1.0)))
    )
    generator = torch.Generator().manual_seed(config.seed)
    history: dict[str, list[float]] = {"train_mse": [], "holdout_mse": []}
    t0 = time.perf_counter()
    policy.set_training_mode(True)
    bar = tqdm(range(epochs), desc=desc, unit="epoch", disable=not progress)
    for _ in bar:
        order = torch.randperm(n, generator=generator)
        running = 0.0
        for k in range(steps_per_epoch):
            idx = order[k * config.batch_size : (k + 1) * config.batch_size]
            loss = torch.mean((mean_actions(policy, x[idx]) - y[idx]) ** 2)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            schedule.step()
            running += loss.item() * len(idx)
        with torch.no_grad():
            held_mse = float(torch.mean((mean_actions(policy, xh) - yh) ** 2)) if len(yh) \
                else float("nan")  # fmt: skip
        history["train_mse"].append(running / max(n, 1))
        history["holdout_mse"].append(held_mse)
        bar.set_postfix(train=f"{running / max(n, 1):.2e}", holdout=f"{held_mse:.2e}")
    policy.set_training_mode(False)
    return {"epochs": epochs, "samples": int(n), "held_out_samples": int(len(yh)),
            "wall_time_s": time.perf_counter() - t0, **history}  # fmt: skip


# ====================================================================== fine-tuning
def finetune(model: Any, config: DistillConfig, steps: int, progress: bool = True) -> dict:
    """PPO from the distilled student; the critic first learns alone (actor frozen) for
    ``finetune_value_warmup`` of the steps, so the first policy updates do not follow
    an untrained value function."""
    import torch

    torch.set_num_threads(1)
    p = model.policy
    actor = [*p.mlp_extractor.policy_net.parameters(), *p.action_net.parameters(), p.log_std]
    warm = int(steps * config.finetune_value_warmup)
    t0 = time.perf_counter()
    with torch.no_grad():
        p.log_std.fill_(config.finetune_log_std)
    for q in actor:
        q.requires_grad_(False)
    if warm:
        model.learn(warm, progress_bar=False, reset_num_timesteps=True)
    for q in actor:
        q.requires_grad_(True)
    if steps - warm > 0:
        model.learn(steps - warm, progress_bar=False, reset_num_timesteps=warm == 0)
    return {"steps": steps, "value_warmup_steps": warm, "wall_time_s": time.perf_counter() - t0}


# ====================================================================== evaluation
_EVAL_KEYS = ("episodes", "success_rate", "collision_rate", "crash_rate", "min_separation_m",
              "time_to_target_s", "compute_ms", "statuses", "failed_seeds")  # fmt: skip


def evaluate_policy_file(
    policy: str,
    config: DistillConfig,
    episodes: int,
    policy_options: dict[str, Any] | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """``cf_overtake.evaluate.evaluate`` on every eval scenario, held-out seeds."""
    from cf_overtake.evaluate import EvalConfig, evaluate

    out: dict[str, Any] = {}
    for name in config.eval_scenarios:
        cfg = EvalConfig(policy, name, episodes, config.eval_seed, config.workers,
                         dict(config.env_options), dict(policy_options or {}))  # fmt: skip
        metrics = evaluate(cfg, progress=progress)
        out[name] = {k: metrics[k] for k in _EVAL_KEYS}
    return out


def _mean_success(evaluation: dict[str, Any]) -> float:
    return float(np.mean([v["success_rate"] for v in evaluation.values()]))


# ====================================================================== the run
def _write_json(path: Path, data: Any) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, default=_json_default))
    tmp.replace(path)


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    return repr(obj)


def _git_commit() -> str | None:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], capture_output=True, text=True,
            cwd=Path(__file__).resolve().parent, timeout=5, check=False,
        )  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


def _resume_config(folder: Path, config: DistillConfig) -> tuple[Dataset, DistillConfig]:
    data, saved = Dataset.load(folder)
    changed = [f for f in DATA_FIELDS if getattr(saved, f) != getattr(config, f)]
    if changed:
        raise ValueError(
            f"cannot resume {folder} with different {changed}: they made its dataset and "
            "network; start a new run folder instead"
        )
    return data, config


def _load_latest(folder: Path, config: DistillConfig) -> Any:
    from stable_baselines3 import PPO

    return PPO.load(folder / "student_latest.zip", env=_training_env(config, len(config.scenarios)),
                    device="cpu")  # fmt: skip


def distill(
    config: DistillConfig,
    run_dir: str | Path,
    *,
    resume: bool = False,
    progress: bool = True,
) -> dict[str, Any]:
    """Run (or resume and extend) DAgger; save ``student.zip`` and ``student_card.json``
    in ``run_dir``; return the card.

    :param resume: continue from ``run_dir``'s dataset and latest student up to
        ``config.iterations`` (its data-shaping fields must be unchanged).
    """
    import torch

    torch.set_num_threads(1)  # FACTS.md §4
    folder = Path(run_dir)
    t_start = time.perf_counter()
    if resume:
        data, config = _resume_config(folder, config)
        model = _load_latest(folder, config)
    else:
        if (folder / "dataset.npz").exists():
            raise FileExistsError(f"{folder} holds a run already: resume it or choose a new folder")
        data, model = Dataset(), None
    folder.mkdir(parents=True, exist_ok=True)
    _write_json(folder / "config.json", config.to_json())
    log_path = folder / "iterations.json"
    log: list[dict[str, Any]] = json.loads(log_path.read_text()) if resume else []
    untrained_path = folder / "untrained_student.npz"
    todo = range(data.iterations_done, config.iterations)
    with RolloutPool(config) if len(todo) else contextlib.nullcontext() as pool:
        for it in todo:
            student = None if model is None else StudentNetwork.from_sb3(model.policy)
            t0 = time.perf_counter()
            records = collect(pool, config, it, student, progress)
            data.add(records)
            rollout_s = time.perf_counter() - t0
            if model is None:
                model = make_student_model(config, data)
                # The same network before any gradient step: the baseline of the card.
                StudentNetwork.from_sb3(model.policy).save_npz(untrained_path)
            last = it == config.iterations - 1
            epochs = config.final_epochs if last else config.epochs_per_iteration
            hist = train_student(model.policy, data, config, epochs, progress=progress,
                                 desc=f"DAgger {it} training")  # fmt: skip
            model.save(folder / "student_latest.zip")
            model.save(folder / f"student_iter{it}.zip")  # a candidate of the selection
            data.save(folder, config)
            log.append({
                "iteration": it, "beta": records[0].beta, "episodes": len(records),
                "samples": int(sum(r.steps for r in records)), "dataset_samples": len(data),
                "rollout_success_rate": float(np.mean([r.success for r in records])),
                "rollout_collision_rate": float(np.mean([r.collision for r in records])),
                "student_fraction": float(np.mean([1 - np.mean(r.expert_applied)
                                                   for r in records])),
                "label_failures": int(sum(np.sum(~r.label_ok) for r in records)),
                "rollout_s": rollout_s, "train_s": hist["wall_time_s"],
                "train_mse": hist["train_mse"][-1], "holdout_mse": hist["holdout_mse"][-1],
            })  # fmt: skip
            _write_json(log_path, log)
    if model is None:
        raise RuntimeError("no student was trained: config.iterations must be >= 1")
    _, held = data.split(config.holdout_every)
    network = StudentNetwork.from_sb3(model.policy)
    card: dict[str, Any] = {
        "format": _FORMAT,
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "git_commit": _git_commit(),
        "machine": {"processor": platform.processor() or platform.machine(),
                    "cpus": os.cpu_count(), "python": platform.python_version()},
        "training_config": config.to_json(),
        "student": {
            "file": STUDENT_NAME, "sb3_policy": "ActorCriticPolicy (PPO)",
            "net_arch": list(config.net_arch), "activation": "tanh",
            "actor_parameters": network.n_parameters,
            "observation_normalisation": "fixed mean/std (ObservationNormalizer features "
                                         "extractor, stored in policy_kwargs)",
            "control": config.env_options.get("control", "rotor_speeds"),
        },
        "teacher": {
            "expert": config.expert, "rti_iterations_per_step": config.label_iterations,
            "safety_margin_m": config.label_safety_margin_m,
            "slack_l1": config.label_slack_l1,
            "velocity_bound_mps": config.label_velocity_bound_mps,
            "rate_weight": config.label_rate_weight,
            "note": "the expert's OCP with these changes labels the states (None: the "
                    "expert's value); see DistillConfig and cf_overtake.policies.iterated_mpc",
        },
        "dataset": {
            "samples": len(data), "train_samples": int(data.split(config.holdout_every)[0].sum()),
            "held_out_samples": int(held.sum()), "episodes": len(data.episodes),
            "iterations": data.iterations_done, "label_failures": int(np.sum(~data.label_ok)),
        },
        "training": {
            "iterations": log,
            **_holdout_errors(network, StudentNetwork.load_npz(untrained_path), data, config),
        },
    }  # fmt: skip
    card["training"]["holdout_action_rms_rpm"] = 11000.0 * math.sqrt(
        card["training"]["holdout_action_mse"]
    )
    path = folder / STUDENT_NAME
    card["selection"] = _select(folder, config, progress)
    shutil.copy2(folder / card["selection"]["chosen"], path)
    if card["selection"]["chosen"] != f"student_iter{config.iterations - 1}.zip":
        from stable_baselines3 import PPO

        model = PPO.load(path, env=_training_env(config, len(config.scenarios)), device="cpu")
        network = StudentNetwork.from_sb3(model.policy)
        card["training"].update(
            _holdout_errors(network, StudentNetwork.load_npz(untrained_path), data, config)
        )
        card["training"]["holdout_action_rms_rpm"] = 11000.0 * math.sqrt(
            card["training"]["holdout_action_mse"]
        )
    card["evaluation"] = _evaluate_all(str(path), config, progress)
    if config.finetune_steps > 0:
        card["finetune"] = _finetune_and_compare(model, config, folder, card, progress)
    card["inference"] = _inference(path, data.observations[held][:2000])
    card["student"]["size_bytes"] = path.stat().st_size
    card["wall_time_s"] = time.perf_counter() - t_start
    _write_json(folder / CARD_NAME, card)
    return card


def _select(folder: Path, config: DistillConfig, progress: bool) -> dict[str, Any]:
    """Fly the last ``select_from_last`` students on validation seeds; name the best.

    Score: mean success over the training scenarios, then fewer collisions and crashes,
    then the later iteration. The validation seeds are disjoint from the training and
    the evaluation seeds, so the evaluation stays on unseen seeds.
    """
    from cf_overtake.evaluate import EvalConfig, evaluate

    last = config.iterations - 1
    names = [f"student_iter{it}.zip" for it in range(max(0, last - config.select_from_last + 1),
                                                     last + 1)]  # fmt: skip
    names = [n for n in names if (folder / n).is_file()] or ["student_latest.zip"]
    if len(names) == 1:
        return {"chosen": names[0], "candidates": {}}
    scenarios = list(dict.fromkeys(config.scenarios))
    scores: dict[str, dict[str, float]] = {}
    for name in names:
        results = [evaluate(EvalConfig(str(folder / name), sc, config.validation_episodes,
                                       config.validation_seed, config.workers,
                                       dict(config.env_options)), progress=progress)
                   for sc in scenarios]  # fmt: skip
        scores[name] = {
            "success_rate": float(np.mean([r["success_rate"] for r in results])),
            "collision_rate": float(np.mean([r["collision_rate"] for r in results])),
            "crash_rate": float(np.mean([r["crash_rate"] for r in results])),
        }
    chosen = max(names, key=lambda n: (scores[n]["success_rate"], -scores[n]["collision_rate"]
                                       - scores[n]["crash_rate"], names.index(n)))  # fmt: skip
    return {"chosen": chosen, "scenarios": scenarios, "episodes": config.validation_episodes,
            "seed": config.validation_seed, "candidates": scores}  # fmt: skip


def _holdout_errors(
    network: StudentNetwork, untrained: StudentNetwork, data: Dataset, config: DistillConfig
) -> dict[str, float]:
    """Action MSE of the student and of its untrained initialisation on the held-out
    episodes: all of them, and those of iteration 0 (the expert's own states)."""
    _, held = data.split(config.holdout_every)
    expert_states = held & (data.iteration == 0)
    out = {}
    for key, mask in (("", held), ("_expert_states", expert_states)):
        x, y = data.observations[mask], data.actions[mask]
        out[f"holdout_action_mse{key}"] = action_mse(network, x, y)
        out[f"untrained_holdout_action_mse{key}"] = action_mse(untrained, x, y)
    return out


def _evaluate_all(path: str, config: DistillConfig, progress: bool) -> dict[str, Any]:
    out: dict[str, Any] = {"seed": config.eval_seed, "env_options": dict(config.env_options)}
    if config.eval_episodes:
        out["student"] = evaluate_policy_file(path, config, config.eval_episodes,
                                              progress=progress)  # fmt: skip
    if config.eval_expert_episodes:
        out["expert"] = evaluate_policy_file(
            config.expert, config, config.eval_expert_episodes, progress=progress
        )
    if config.eval_filter_episodes:
        out["student_filtered"] = evaluate_policy_file(
            path, config, config.eval_filter_episodes, {"safety_filter": True}, progress
        )
    if "student" in out and "expert" in out:
        out["success_gap_pp"] = {
            name: 100.0 * (out["expert"][name]["success_rate"]
                           - out["student"][name]["success_rate"])
            for name in config.eval_scenarios
        }  # fmt: skip
    return out


def _finetune_and_compare(
    model: Any, config: DistillConfig, folder: Path, card: dict[str, Any], progress: bool
) -> dict[str, Any]:
    """Fine-tune with PPO, evaluate on the same seeds, keep whichever student is better."""
    distilled = folder / "student_distilled.zip"
    shutil.copy2(folder / STUDENT_NAME, distilled)
    info = finetune(model, config, config.finetune_steps, progress)
    tuned = folder / "student_finetuned.zip"
    model.save(tuned)
    episodes = config.eval_episodes or 20
    before = card["evaluation"].get("student") or evaluate_policy_file(
        str(distilled), config, episodes, progress=progress
    )
    after = evaluate_policy_file(str(tuned), config, episodes, progress=progress)
    helps = _mean_success(after) > _mean_success(before)
    if helps:
        shutil.copy2(tuned, folder / STUDENT_NAME)
    return {**info, "evaluation_before": before, "evaluation_after": after,
            "mean_success_before": _mean_success(before),
            "mean_success_after": _mean_success(after), "helps": helps,
            "kept": "finetuned" if helps else "distilled"}  # fmt: skip


def _inference(path: Path, observations: np.ndarray) -> dict[str, Any]:
    from cf_overtake.benchmark_policy import time_policy
    from cf_overtake.policies.student import load_student_policy

    policy = load_student_policy(path)
    if not isinstance(policy, StudentPolicy) or len(observations) == 0:
        return {}
    stats = time_policy(policy, observations, calls=20_000)
    return {"student_us": stats, "note": "batch 1 through StudentPolicy.act, this run's "
            "machine (the CPU may have been shared); scripts/benchmark.py policy is the "
            "reference measurement"}  # fmt: skip


def install(run_dir: str | Path, agents: str | Path | None = None) -> tuple[Path, Path]:
    """Copy a run's ``student.zip`` and ``student_card.json`` into ``agents/``."""
    from cf_overtake.policies.registry import agents_dir

    folder = Path(run_dir)
    target = Path(agents) if agents is not None else agents_dir()
    src_zip, src_card = folder / STUDENT_NAME, folder / CARD_NAME
    for p in (src_zip, src_card):
        if not p.is_file():
            raise FileNotFoundError(f"{p} is missing: the run in {folder} did not finish")
    target.mkdir(parents=True, exist_ok=True)
    dst_zip, dst_card = target / STUDENT_NAME, target / CARD_NAME
    shutil.copy2(src_zip, dst_zip)
    shutil.copy2(src_card, dst_card)
    return dst_zip, dst_card


def quick_config(**overrides: Any) -> DistillConfig:
    """A run of ~15 s (tests, ``--quick``): 2 iterations of 6 two-second seed episodes, a
    small network, one process. The drone's mass is not randomised: with a handful of
    episodes the student cannot learn the mass from the previous action (the expert's
    disturbance estimate is hidden from it), and held-out errors would measure that."""
    base = DistillConfig(
        iterations=2, episodes_per_iteration=6, scenarios=("seed",),
        env_options={"action_delay_steps": 1, "start_jitter_m": 0.05},
        max_episode_steps=100, workers=1, net_arch=(64, 64), epochs_per_iteration=60,
        final_epochs=100, batch_size=64, holdout_every=3, eval_scenarios=("seed",),
        eval_episodes=2, eval_expert_episodes=0, eval_filter_episodes=0, select_from_last=1,
    )  # fmt: skip
    return replace(base, **overrides)
