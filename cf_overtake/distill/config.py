"""The configuration of a distillation run: one dataclass, every field a CLI flag."""

from __future__ import annotations

import copy
import json
import math
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

from cf_overtake.envs.actions import ControlMode
from cf_overtake.envs.realism import EKF_NOISE_STD, REAL_FLIGHT_CONDITIONS
from cf_overtake.envs.scenarios import SCENARIO_NAMES
from cf_overtake.evaluate import DEFAULT_ENV_OPTIONS
from cf_overtake.parallel import ExecutorSpec

__all__ = [
    "DistillConfig",
    "DATA_FIELDS",
    "DEFAULT_ENV_OPTIONS",
    "beta_schedule",
    "quick_config",
    "large_config",
    "robust_config",
    "TRAINING_ENV_OPTIONS",
]

TRAINING_ENV_OPTIONS: dict[str, Any] = {**DEFAULT_ENV_OPTIONS, **REAL_FLIGHT_CONDITIONS}
"""Env options of the rollouts and the card's evaluation: the evaluator's (start jitter,
nominal delay) with what a real flight varies (cf_overtake.envs.realism.
REAL_FLIGHT_CONDITIONS: delay 0-3 steps with jitter, mass, inertia, motors, onboard gains,
battery sag, estimator noise)."""

DEFAULT_SCENARIOS: tuple[str, ...] = (
    "mixed", "mixed", "mixed", "mixed", "mixed", "mixed", "seed", "overtake", "crossing",
)  # fmt: skip
"""Rollout scenarios: two thirds drawn anywhere in the room (``mixed``), one third the
report's geometries where they are (each also appears turned and moved in ``mixed``)."""

ROBUST_SCENARIOS: tuple[str, ...] = (
    "full", "full", "full", "full", "full", "full", "seed", "overtake", "crossing",
)  # fmt: skip
"""Rollout scenarios of :func:`robust_config`: the whole task space (``full``: the five
``mixed`` families and the vertical, anywhere and fast-crossing ones) and the report's
geometries."""


@dataclass
class DistillConfig:
    """One distillation run (every field is a flag of ``scripts/distill.py``)."""

    iterations: int = 10
    """DAgger iterations (iteration 0 is behaviour cloning: beta = 1)."""
    episodes_per_iteration: int = 90
    """Rollouts per iteration, spread evenly over ``scenarios``."""
    scenarios: tuple[str, ...] = DEFAULT_SCENARIOS
    """Env scenarios of the rollouts (episode j uses scenarios[j % len])."""
    beta0: float = 1.0
    """Probability of applying the expert's action in iteration 0."""
    beta_decay: float = 0.6
    """beta_i = beta0 * beta_decay**i."""
    env_options: dict[str, Any] = field(default_factory=lambda: dict(DEFAULT_ENV_OPTIONS))
    """Env keyword arguments of the rollouts and the evaluation (default: the evaluator's
    realism, cf_overtake.evaluate.DEFAULT_ENV_OPTIONS; :func:`robust_config`: the
    conditions of a real flight, :data:`TRAINING_ENV_OPTIONS`) (``control`` picks the
    student's control mode: ``rotor_speeds`` or ``attitude``)."""
    privileged_teacher: bool = False
    """The expert labels knowing each episode's true conditions (its drawn delay, the
    drone's hover error) and the true state (no estimator noise): cleaner labels of what
    the expert would do on the drone it flies (cf_overtake.distill.rollouts.Teacher)."""
    rollout_env_overrides: dict[str, Any] = field(
        default_factory=lambda: {"terminate_on_success": False}
    )
    """Env keyword arguments of the rollouts only (not of the evaluation): by default the
    drone keeps hovering at the target after the success, so the dataset holds the
    precise hover that success needs (episodes end at the target after ~0.2 s else)."""
    max_episode_steps: int = 400
    """Episode length cap of the rollouts (control steps; 8 s at 50 Hz)."""
    expert: str = "mpc"
    """The expert (a name or .toml path for ``load_policy``)."""
    label_iterations: int = 3
    """SQP real-time iterations per expert step in the rollouts (converged labels on the
    student's states; see cf_overtake.policies.iterated_mpc)."""
    label_horizon: int | None = None
    """Teacher: shooting intervals N of the OCP; None: the expert's (20, 0.4 s). A longer
    horizon sees the obstacle earlier and goes round it more gently."""
    label_safety_margin_m: float | None = 0.08
    """Teacher: keep-out margin beyond 3d (m); None: the expert's (1 cm). The expert
    grazes its margin; a student imitating it to ~1 cm would graze 3d itself (with 5 cm
    the DAgger students of one run still ended 43 % of mixed episodes in a collision)."""
    label_slack_l1: float | None = 0.0
    """Teacher: L1 penalty of the soft velocity / rate bounds; None: the expert's (1e4).
    The exact L1 penalty makes the expert chatter at the velocity bound (period-2 roll /
    pitch pulses, ~0.009 mean step change); with the L2 penalty alone ~0.002."""
    label_velocity_bound_mps: float | None = 0.22
    """Teacher: body velocity bound of the OCP (m/s); None: params' 0.25. Without the L1
    penalty the bound is exceeded a little: 0.22 flies at the expert's ~0.25 m/s."""
    label_rate_weight: float | None = 1.0
    """Teacher: Q weight of the body rates (rotor-speed model only); None: the report's
    1e-5. The expert brakes at the target with up to ~0.45 rad/s; with 1.0 ~0.24: a
    student's small errors in that manoeuvre then stay small (it tumbled otherwise)."""
    label_attitude_change_weight: float | None = 0.0
    """Teacher: weight S of the cost on the change of the roll and pitch setpoints
    (attitude model only; ``attitude_change_r_diag`` of the expert's OCP, docs/mpc.md §5);
    None: the expert's own (agents/mpc_expert.toml: 3e4). With 3e4 the labels change so
    little from the control in flight that the student learns to copy its last action
    and hovers short of the target (a robust attitude run: validation success 28-39 % at
    iterations 7-9, 68 % time-outs, where the run labelled with 0 reached 80-82 %); keep
    setpoints smooth with ``action_change_weight`` instead."""
    seed_base: int = 1_000_000
    """Rollout seeds are seed_base + 10000 * iteration + episode (kept off eval_seed's)."""
    seed: int = 0
    """Seed of the network's initialisation and of the minibatch order."""
    workers: int = 2
    """Rollout / evaluation processes or Ray actors (1 with the pool: in this process)."""
    backend: str = "pool"
    """Where rollouts and evaluations run: ``pool`` (processes on this machine) or
    ``ray`` (a local Ray, or $RAY_ADDRESS's cluster; cf_overtake.parallel)."""
    ray_address: str | None = None
    """A Ray cluster to join (host:port from ``ray start --head``); implies ``ray``."""
    features: str = "canonical"
    """The student's input: ``canonical`` (the observation in the ego's heading frame,
    cf_overtake.policies.canonical) or ``observation`` (the raw observation)."""
    history_steps: int = 0
    """Remembered steps the student reads besides the observation (body velocity, rates
    and action of each of the last H steps, cf_overtake.policies.history): what tells it
    the delay and the thrust-to-weight of the drone it flies."""
    previous_action_input: bool = True
    """Let the student read the previous action (the observation's last 4 entries; the
    shipped student does). With it a student can lean on copying its last action (the
    copycat shortcut of imitation learning): measured offline on one DAgger dataset of
    244k labels, 100 held-out mixed episodes, success 54 % with it and 60 % without; off,
    its first-layer weights for those inputs are zero (std = inf in the normaliser)."""
    action_change_weight: float = 0.0
    """Weight of the smoothness term of the loss: the mean squared change from the
    previous action (the observation's, as sent) to the student's, added to the error to
    the expert's action. Steps between setpoints are what a real attitude loop and its
    motors feel; the expert's own labels change little, a student's errors can jitter."""
    proximity_weight: float = 0.0
    """Extra loss weight of the labels near the other drone: a label's weight is
    1 + proximity_weight * clip((0.35 - d) / (0.35 - 3d), 0, 1), d the drones' distance
    (m): the avoidance manoeuvres are rare among the labels and sharp."""
    symmetry_augment: bool = True
    """Train on every label and its three images under the airframe's symmetries (mirror,
    turn, both; cf_overtake.policies.symmetry): 4x the labels, canonical features only."""
    net_arch: tuple[int, ...] = (256, 256)
    """Hidden layer widths of the actor (and of the critic)."""
    learning_rate: float = 1e-3
    """Adam's step size at the start of every iteration's training (cosine to 1/10)."""
    batch_size: int = 512
    """Minibatch size (samples)."""
    epochs_per_iteration: int = 4
    """Passes over the aggregated dataset (with its symmetric images) after each iteration."""
    final_epochs: int = 20
    """Passes after the last iteration."""
    holdout_every: int = 10
    """Every n-th episode is held out of training to measure the action error."""
    log_std_init: float = -3.0
    """Log std of the policy's Gaussian (only PPO fine-tuning samples from it)."""
    select_from_last: int = 3
    """Model selection: the students after the last n iterations are flown on validation
    seeds and the best is kept (1: the last one, no selection)."""
    validation_episodes: int = 60
    """Episodes of each candidate in the model selection, per validation scenario."""
    validation_scenarios: tuple[str, ...] = ("mixed",)
    """Scenarios of the model selection."""
    validation_seed: int = 900_000
    """First validation seed (off the training seeds and eval_seed's)."""
    eval_scenarios: tuple[str, ...] = ("mixed", "seed", "overtake", "crossing")
    """Scenarios of the final evaluation."""
    eval_episodes: tuple[int, ...] = (200, 50, 50, 50)
    """Student episodes per evaluation scenario (same order; 0: skip that scenario)."""
    eval_expert: bool = True
    """Fly the expert on the same evaluation seeds, for comparison."""
    eval_filter_episodes: int = 100
    """Episodes per evaluation scenario of the student with the safety filter (0: skip)."""
    eval_seed: int = 5000
    """First evaluation seed (not used in training)."""
    finetune_steps: int = 0
    """PPO fine-tuning env steps after distillation (0: none)."""
    finetune_learning_rate: float = 3e-5
    """PPO's step size when fine-tuning."""
    finetune_value_warmup: float = 0.3
    """Fraction of the fine-tuning steps that train the critic only (actor frozen)."""
    finetune_log_std: float = -4.5
    """Log std of PPO's exploration noise when fine-tuning (-4.5: ~0.011, ~120 RPM)."""

    def __post_init__(self) -> None:
        self.scenarios = tuple(self.scenarios)
        self.eval_scenarios = tuple(self.eval_scenarios)
        self.validation_scenarios = tuple(self.validation_scenarios)
        self.eval_episodes = tuple(int(n) for n in self.eval_episodes)
        self.net_arch = tuple(int(n) for n in self.net_arch)
        self.env_options = dict(self.env_options)
        self.rollout_env_overrides = dict(self.rollout_env_overrides)
        for name in ("iterations", "episodes_per_iteration", "max_episode_steps", "workers",
                     "batch_size", "holdout_every", "label_iterations", "select_from_last",
                     "final_epochs"):  # fmt: skip
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        for name in ("epochs_per_iteration", "validation_episodes", "eval_filter_episodes",
                     "finetune_steps"):  # fmt: skip
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"{name} must be an integer >= 0, got {value!r}")
        if not self.net_arch or min(self.net_arch) < 1:
            raise ValueError(f"net_arch needs >= 1 hidden layer of >= 1 unit, got {self.net_arch}")
        for name in ("beta0", "beta_decay", "finetune_value_warmup"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and 0.0 <= value <= 1.0):
                raise ValueError(f"{name} must lie in [0, 1], got {value!r}")
        for name in ("proximity_weight", "action_change_weight", "label_attitude_change_weight"):
            value = getattr(self, name)
            if value is None and name == "label_attitude_change_weight":
                continue
            if not (isinstance(value, int | float) and not isinstance(value, bool)
                    and math.isfinite(value) and value >= 0):  # fmt: skip
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        for name in ("learning_rate", "finetune_learning_rate"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        if not isinstance(self.previous_action_input, bool):
            raise ValueError(
                f"previous_action_input must be true or false, got {self.previous_action_input!r}"
            )
        from cf_overtake.policies.history import check_history_steps

        check_history_steps(self.history_steps)
        if not isinstance(self.privileged_teacher, bool):
            raise ValueError(
                f"privileged_teacher must be true or false, got {self.privileged_teacher!r}"
            )
        if not isinstance(self.symmetry_augment, bool):
            raise ValueError(
                f"symmetry_augment must be true or false, got {self.symmetry_augment!r}"
            )
        if self.features not in ("canonical", "observation"):
            raise ValueError(
                f"features must be 'canonical' or 'observation', got {self.features!r}"
            )
        if self.symmetry_augment and self.features != "canonical":
            raise ValueError("symmetry_augment needs features='canonical'")
        for name in ("seed", "seed_base", "validation_seed", "eval_seed"):
            value = getattr(self, name)  # numpy and torch take seeds in [0, 2**32)
            if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < 2**31:
                raise ValueError(f"{name} must be an integer in [0, 2**31), got {value!r}")
        for label, names in (("scenarios", self.scenarios),
                             ("validation_scenarios", self.validation_scenarios),
                             ("eval_scenarios", self.eval_scenarios)):  # fmt: skip
            if label != "eval_scenarios" and not names:
                raise ValueError(f"{label} must name at least one env scenario")
            unknown = [n for n in names if n not in SCENARIO_NAMES]
            if unknown:
                raise ValueError(f"unknown {label} {unknown}; choose from {list(SCENARIO_NAMES)}")
        if (
            len(self.eval_episodes) != len(self.eval_scenarios)
            or min(self.eval_episodes, default=0) < 0
        ):
            raise ValueError(
                f"eval_episodes needs one count >= 0 per eval scenario "
                f"({len(self.eval_scenarios)}), got {list(self.eval_episodes)}"
            )
        try:
            ControlMode(self.env_options.get("control", ControlMode.ROTOR_SPEEDS))
        except ValueError:
            raise ValueError(
                f"env_options['control'] must be one of {[m.value for m in ControlMode]}, "
                f"got {self.env_options.get('control')!r}"
            ) from None
        self._check_seed_ranges()
        self.executor_spec()  # an unknown backend: ValueError

    def _check_seed_ranges(self) -> None:
        lo, hi = self.seed_base, self.seed_base + 10_000 * (self.iterations + 1000)
        n_eval = max((*self.eval_episodes, self.eval_filter_episodes), default=0)
        ranges = {
            "eval": (self.eval_seed, self.eval_seed + n_eval),
            "validation": (self.validation_seed, self.validation_seed + self.validation_episodes),
            "training": (lo, hi),
        }
        for a, b in (("eval", "training"), ("validation", "training"), ("eval", "validation")):
            (a0, a1), (b0, b1) = ranges[a], ranges[b]
            if a0 < b1 and b0 < a1:
                raise ValueError(
                    f"{a} seeds [{a0}, {a1}) overlap the {b} seeds [{b0}, {b1}): move "
                    "eval_seed, validation_seed or seed_base"
                )

    def executor_spec(self) -> ExecutorSpec:
        """Where the rollouts and evaluations run."""
        return ExecutorSpec(self.backend, self.workers, self.ray_address)  # type: ignore[arg-type]

    @property
    def control(self) -> ControlMode:
        """The control mode of the student (and of the expert that labels it)."""
        return ControlMode(self.env_options.get("control", ControlMode.ROTOR_SPEEDS))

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


DATA_FIELDS = (
    "scenarios", "env_options", "rollout_env_overrides", "max_episode_steps", "expert",
    "label_iterations", "label_horizon", "label_safety_margin_m", "label_slack_l1",
    "label_velocity_bound_mps", "label_rate_weight", "label_attitude_change_weight",
    "seed_base", "features", "net_arch", "log_std_init", "previous_action_input",
    "privileged_teacher", "history_steps",
)  # fmt: skip
"""Fields a resumed run must keep (they shaped the dataset or the saved network)."""


def beta_schedule(config: DistillConfig, iteration: int) -> float:
    """Probability of applying the expert's action in ``iteration``."""
    return float(config.beta0 * config.beta_decay**iteration)


def quick_config(**overrides: Any) -> DistillConfig:
    """A run of ~20 s (tests, ``--quick``): 2 iterations of 6 two-second ``mixed``
    episodes, a small network, one process, the student's history and a delay drawn
    from 0-2 steps with estimator noise. The drone's mass is not randomised: with a
    handful of episodes the student cannot learn the mass."""
    base = DistillConfig(
        iterations=2, episodes_per_iteration=6, scenarios=("mixed",),
        env_options={"action_delay_steps": 1, "action_delay_range_steps": [0, 2],
                     "start_jitter_m": 0.05, "obs_noise_std": dict(EKF_NOISE_STD)},
        max_episode_steps=100, workers=1, net_arch=(64, 64), epochs_per_iteration=60,
        final_epochs=100, batch_size=64, holdout_every=3, eval_scenarios=("mixed",),
        eval_episodes=(2,), eval_expert=False, eval_filter_episodes=0, select_from_last=1,
        validation_episodes=0, history_steps=6, privileged_teacher=True,
    )  # fmt: skip
    return replace(base, **overrides)


def robust_config(**overrides: Any) -> DistillConfig:
    """The student for the conditions of a real flight (``--robust``, docs/student.md
    §8): rollouts and evaluation under :data:`TRAINING_ENV_OPTIONS` over the whole task
    space, a privileged teacher, six remembered steps. The shipped students are runs of
    it with more iterations and ``mixed`` in the scenarios (docs/student.md §10: 12
    iterations of 117 episodes); with its own 10 iterations of 90 episodes over ``full``
    the students stay below the expert on ``mixed``."""
    base = DistillConfig(
        env_options=copy.deepcopy(TRAINING_ENV_OPTIONS), scenarios=ROBUST_SCENARIOS,
        privileged_teacher=True, history_steps=6, validation_scenarios=("full",),
        eval_scenarios=("mixed", "full", "seed", "overtake", "crossing"),
        eval_episodes=(200, 200, 50, 50, 50),
    )  # fmt: skip
    return replace(base, **overrides)


def large_config(**overrides: Any) -> DistillConfig:
    """More data and a bigger network, for machines with more cores (``--large``):
    3x the episodes per iteration, 12 iterations, (512, 512) hidden units. Set
    ``workers`` to the machine's cores."""
    base = DistillConfig(
        iterations=12, episodes_per_iteration=270, net_arch=(512, 512), final_epochs=60
    )
    return replace(base, **overrides)
