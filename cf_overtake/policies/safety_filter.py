"""A model-predictive safety filter for the student: the expert steps in before the
student's action would break the obstacle margin or the bounds.

Each ``act``:

1. the expert acts on the observation too (it runs every step, in the shadow, so its
   warm start, delay compensation and disturbance estimate stay current: an expert
   woken up only when needed would plan from a stale estimate); the student acts on
   every finite observation too, so a student with a memory of past steps
   (``history_steps`` > 0) remembers the steps the expert flew;
2. the student's action is checked by prediction with the model of the env's control
   mode (:mod:`cf_overtake.policies.prediction`: the report's rotor-speed model
   :func:`cf_overtake.dynamics.rk4_step` for ``control="rotor_speeds"``, the attitude
   MPC's model of the attitude-controlled drone for ``control="attitude"``; the nominal
   drone plus the expert's disturbance estimate): the actions already in flight (the
   known delay), then the student's candidate, then the student rolled out in closed
   loop on the predicted states (``rollout="student"``, its memory carried along) or
   the candidate held (``rollout="hold"``), for ``horizon_steps`` control steps; the
   other drone moves at its observed velocity;
3. if a predicted position comes into the expert's keep-out around the other drone
   (the sphere of radius ``params.safety_radius_m``, or the expert's ellipsoid
   ``keep_out_radii_m`` when it has one, each radius widened by
   ``separation_margin_m``) or closer to the position bounds (or the floor) than
   ``bound_margin_m``, or a predicted velocity or rate leaves ``envelope_factor`` times
   its bound of constraint (6) as the expert's OCP bounds it (the expert itself rides
   the bounds, which are soft in its OCP; far beyond them the drone is tumbling, long
   before it reaches a position bound): the body velocity and body rates in rotor-speed
   mode, the world velocity in attitude mode (the attitude OCP bounds no rate:
   :meth:`~cf_overtake.policies.prediction.AttitudePredictor.envelope`), or anything in
   the prediction is not finite (a NaN candidate, state, rolled-out action or
   disturbance estimate: fail closed), the expert's action is applied instead.

The student monitor (:mod:`cf_overtake.policies.monitor`, ``monitor=``, on by default)
hands the step to the expert before that check when the student is out of its training
distribution (``"ood"``) or makes no progress towards the target (``"no_progress"``);
the prediction is then skipped (the expert's action is applied anyway).

Interventions are counted per episode, in all and by reason (``"safety"``, ``"ood"``,
``"no_progress"``: :class:`~cf_overtake.policies.monitor.Reason`);
``diagnostics.status`` is ``"ok"`` for the student's action and ``"filtered"`` for the
expert's (so the evaluator's status counts report the intervention rate),
``diagnostics.extra`` carries the counts, the reason of the step
(``intervention_reason``, None for the student's action), the check that failed
(``predicted_violation``: :class:`Violation`, None when safe or not predicted), the
monitor's scores and the predicted minimum separation (NaN when not predicted).

The filtered student costs what the expert costs (plus ~1 ms of prediction): it is a
safety layer for evaluation and flight, not the fast path.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable, Mapping
from enum import StrEnum
from typing import Any, Protocol, runtime_checkable

import numpy as np

from cf_overtake.envs.actions import ControlMode
from cf_overtake.envs.observation import OBS_SIZE, build_observation, split_observation
from cf_overtake.mpc.config import MPCConfig
from cf_overtake.policies.base import (
    EstimatesDelay,
    Policy,
    PolicyDiagnostics,
    RecordsApplied,
    ScenarioAware,
    ShadowExpert,
)
from cf_overtake.policies.history import ObservationHistory
from cf_overtake.policies.monitor import (
    REASONS,
    FeatureStats,
    MonitorConfig,
    Reason,
    StudentMonitor,
    feature_stats_for,
    monitor_config,
)
from cf_overtake.policies.mpc_policy import EnvSpec
from cf_overtake.policies.prediction import StatePredictor, predictor_for

__all__ = [
    "SafetyFilter",
    "FilterRollout",
    "Violation",
    "record_applied_action",
    "predict_positions",
]


class FilterRollout(StrEnum):
    """What the student is assumed to do after its candidate action."""

    STUDENT = "student"
    """Roll the student's network on the predicted states (what it will really do)."""
    HOLD = "hold"
    """Hold the candidate action over the horizon (cheaper, cruder)."""


class Violation(StrEnum):
    """Which check a predicted step failed."""

    KEEP_OUT = "keep_out"
    """Inside the (margin-widened) keep-out around the other drone."""
    BOUNDS = "bounds"
    """Within ``bound_margin_m`` of a position bound."""
    FLOOR = "floor"
    """Within ``bound_margin_m`` of the floor."""
    SPEED = "speed"
    """A velocity component beyond ``envelope_factor`` times its bound."""
    RATE = "rate"
    """A body rate beyond ``envelope_factor`` times its bound (rotor-speed mode)."""
    NOT_FINITE = "not_finite"
    """A NaN or inf in the candidate, the disturbance estimate, a state or an action."""


@runtime_checkable
class HasNetwork(Protocol):
    """A student whose network can be rolled out on predicted observations."""

    network: Callable[[np.ndarray], np.ndarray]
    """Its input (the observation (26,), or the extended input of a student with
    history) -> normalised action (4,)."""


@runtime_checkable
class RemembersSteps(Protocol):
    """A student network that reads the last ``history_steps`` steps besides the
    observation (:mod:`cf_overtake.policies.history`)."""

    history_steps: int


@runtime_checkable
class HasMPCConfig(Protocol):
    """An expert that says how it plans (its keep-out shape)."""

    config: MPCConfig


def record_applied_action(expert: Any, action: np.ndarray) -> None:
    """Tell a shadow expert that ``action`` (normalised), not its own first control, was
    sent this step: :meth:`MPCPolicy.record_applied
    <cf_overtake.policies.mpc_policy.MPCPolicy.record_applied>` for policies that have it
    (:class:`~cf_overtake.policies.base.RecordsApplied`), nothing for others."""
    if isinstance(expert, RecordsApplied):
        expert.record_applied(action)


def predict_positions(
    step: Any,
    state: np.ndarray,
    queued_rpm: list[np.ndarray],
    disturbance_mps2: np.ndarray,
) -> np.ndarray:
    """Positions (len(queued_rpm), 3) (m) after each of the queued rotor speeds (RPM)."""
    x = np.asarray(state, dtype=np.float64)
    out = np.empty((len(queued_rpm), 3))
    for k, u in enumerate(queued_rpm):
        x = np.asarray(step(x, u, disturbance_mps2)).ravel()
        out[k] = x[0:3]
    return out


def _finite(values: np.ndarray) -> bool:
    # the sum of floats is finite iff every one is (inf - inf is NaN); a Python sum of
    # a short list costs a third of np.sum's call
    return math.isfinite(sum(np.ravel(values).tolist()))


class SafetyFilter:
    """The student, with the MPC expert's action whenever the student's is predicted unsafe.

    :param student: the student (a :class:`~cf_overtake.policies.student.StudentPolicy`;
        ``rollout="student"`` needs its ``network``), of either control mode.
    :param expert: the MPC expert (acts every step, see the module docstring), of the
        same control mode.
    :param env: the env both act in (default: the expert's ``env``); its ``control``
        picks the prediction model (:func:`~cf_overtake.policies.prediction.predictor_for`).
    :param horizon_steps: control steps predicted after the actions in flight.
    :param separation_margin_m: extra distance to keep beyond the keep-out (m): added to
        ``params.safety_radius_m``, or to each of the expert's ``keep_out_radii_m``.
    :param bound_margin_m: distance to keep from the position bounds and the floor (m).
    :param envelope_factor: predicted |v_i| and |omega_i| must stay within this many
        times ``params.velocity_bound_mps`` / ``params.rate_bound_radps`` (-), in the
        frames the expert's OCP bounds them (the predictor's ``envelope``).
    :param rollout: ``"student"`` or ``"hold"`` (:class:`FilterRollout`).
    :param monitor: the student monitor's settings
        (:class:`~cf_overtake.policies.monitor.MonitorConfig`, or a dict of its fields);
        None or False: no monitor (the expert steps in for safety only). Default: on,
        with the defaults.
    :param feature_stats: the student's training-feature statistics for the monitor's
        out-of-distribution test (a :class:`~cf_overtake.policies.monitor.FeatureStats`,
        or the path of the student zip to read them from); None: found by
        :func:`~cf_overtake.policies.monitor.feature_stats_for` (the shipped students),
        and if not found only non-finite features count as out of distribution
        (``diagnostics.extra["ood_stats"]`` is False).
    """

    def __init__(
        self,
        student: Policy,
        expert: Policy,
        env: EnvSpec | None = None,
        *,
        horizon_steps: int = 10,
        separation_margin_m: float = 0.01,
        bound_margin_m: float = 0.03,
        envelope_factor: float = 1.5,
        rollout: str | FilterRollout = FilterRollout.STUDENT,
        monitor: MonitorConfig | Mapping[str, Any] | bool | None = True,
        feature_stats: FeatureStats | str | Any | None = None,
    ) -> None:
        if not isinstance(expert, ShadowExpert):
            raise TypeError(
                "the safety filter's expert must be an MPC policy (act, reset, diagnostics, "
                f"record_applied, disturbance_mps2, env), got {type(expert).__name__}"
            )
        self.student, self.expert = student, expert
        self.env = env or expert.env
        expert_control = ControlMode(expert.env.control)
        if ControlMode(self.env.control) is not expert_control:
            raise ValueError(
                f"the safety filter's expert acts in control mode {expert_control.value!r}, "
                f"the env in {ControlMode(self.env.control).value!r}: load the expert for the "
                "env's mode"
            )
        if isinstance(horizon_steps, bool) or not isinstance(horizon_steps, int | np.integer):
            raise ValueError(
                f"horizon_steps must be a whole number of steps, got {horizon_steps!r}"
            )
        if horizon_steps < 1:
            raise ValueError(f"horizon_steps must be >= 1, got {horizon_steps!r}")
        for name, value in (("separation_margin_m", separation_margin_m),
                            ("bound_margin_m", bound_margin_m)):  # fmt: skip
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite distance >= 0 (m), got {value!r}")
        if not (math.isfinite(envelope_factor) and envelope_factor >= 1.0):
            raise ValueError(f"envelope_factor must be finite and >= 1, got {envelope_factor!r}")
        self.horizon_steps = int(horizon_steps)
        self.separation_margin_m = float(separation_margin_m)
        self.bound_margin_m = float(bound_margin_m)
        self.rollout = FilterRollout(rollout)
        self._network = student.network if isinstance(student, HasNetwork) else None
        if self.rollout is FilterRollout.STUDENT and self._network is None:
            raise ValueError("rollout='student' needs a student with a `network`; use 'hold'")
        self._history_steps = (
            int(self._network.history_steps) if isinstance(self._network, RemembersSteps) else 0
        )
        params = self.env.params
        radii = None
        if isinstance(expert, HasMPCConfig) and expert.config.keep_out_radii_m is not None:
            radii = expert.config.keep_out_radii_m
        self.keep_out_radii_m = (
            np.full(3, params.safety_radius_m) if radii is None else np.asarray(radii, float)
        ) + self.separation_margin_m
        """Radii (3,) (m) of the keep-out the prediction must stay out of (x, y, z)."""
        self._inv_radii = 1.0 / self.keep_out_radii_m
        self._bound = params.position_bound_m - self.bound_margin_m
        self._floor = self.bound_margin_m
        self._max_speed = envelope_factor * params.velocity_bound_mps
        self._max_rate = envelope_factor * params.rate_bound_radps
        self.predictor: StatePredictor = predictor_for(
            self.env.control, params, self.env.control_dt_s
        )
        delay_range = self.env.action_delay_range_steps
        longest = delay_range[1] if delay_range else self.env.action_delay_steps
        self._longest_pending = longest + self.env.observation_delay_steps
        self._hover_action = np.asarray(self.predictor.hover_action, dtype=np.float32)
        # the actions sent, the last n_pending of them still to act (oldest first)
        self._sent: deque[np.ndarray] = deque(maxlen=max(self._longest_pending, 1))
        self._memory = ObservationHistory(self._history_steps)
        self._expert_wants_scenario = isinstance(expert, ScenarioAware)
        self._expert_estimates_delay = isinstance(expert, EstimatesDelay)
        self.monitor_config = monitor_config(monitor)
        self.monitor: StudentMonitor | None = None
        if self.monitor_config is not None:
            if feature_stats is None:
                stats = feature_stats_for(student)
            elif isinstance(feature_stats, FeatureStats):
                stats = feature_stats
            else:
                stats = FeatureStats.from_student_zip(feature_stats)
            self.monitor = StudentMonitor(self.monitor_config, stats, self.env.control_dt_s)
        self.interventions = 0
        self.interventions_by_reason = dict.fromkeys(REASONS, 0)
        self.steps = 0
        self._violation: Violation | None = None
        self._diag = PolicyDiagnostics()
        self.reset()

    # ------------------------------------------------------------------ interface
    def reset(self) -> None:
        """New episode: both policies reset, the counts zeroed, hover assumed in flight."""
        self.student.reset()
        self.expert.reset()
        self._memory.reset()
        self._sent.clear()
        for _ in range(self._longest_pending):
            self._sent.append(self._hover_action)
        if self.monitor is not None:
            self.monitor.reset()
        self.interventions = 0
        self.interventions_by_reason = dict.fromkeys(REASONS, 0)
        self.steps = 0
        self._diag = PolicyDiagnostics()

    def set_scenario(self, scenario: Any) -> None:
        """Passed on to the expert (privileged obstacle prediction)."""
        if self._expert_wants_scenario:
            self.expert.set_scenario(scenario)

    @property
    def diagnostics(self) -> PolicyDiagnostics:
        """Compute time, ``"ok"`` / ``"filtered"``, intervention counts in ``extra``."""
        return self._diag

    @property
    def intervention_rate(self) -> float:
        """Fraction of this episode's steps on which the expert's action was applied."""
        return self.interventions / self.steps if self.steps else 0.0

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The student's action if the monitor lets it fly and it is predicted safe, else
        the expert's (float32, 4)."""
        t0 = time.perf_counter()
        expert_action = np.asarray(self.expert.act(obs), dtype=np.float32)
        expert_diag = self.expert.diagnostics
        t1 = time.perf_counter()
        o = np.asarray(obs)
        candidate: np.ndarray | None = None
        if o.shape == (OBS_SIZE,) and _finite(o):
            # every step, so that a student with history remembers the expert's steps too;
            # the filter's own copy of that memory carries the rollout
            candidate = np.asarray(self.student.act(obs), dtype=np.float32)
            if self._history_steps:
                self._memory.push(o)
        reason = self.monitor.update(obs) if self.monitor is not None else None
        min_sep = math.nan
        self._violation = None
        if reason is None:
            min_sep, safe = (
                self.check(obs, candidate) if candidate is not None else (math.nan, False)
            )
            if not safe:
                reason = Reason.SAFETY
                self._violation = self._violation or Violation.NOT_FINITE
        safe = reason is None
        if safe:
            action = candidate
            self.expert.record_applied(action)
        else:
            action = expert_action
            self.interventions += 1
            self.interventions_by_reason[reason] += 1
        if self._longest_pending:
            self._sent.append(np.asarray(action, dtype=np.float32))
        self.steps += 1
        status = "ok" if safe else "filtered"
        if not safe and expert_diag.status != "ok":
            status = f"filtered_{expert_diag.status}"
        self._diag = PolicyDiagnostics(
            compute_ms=1e3 * (time.perf_counter() - t0),
            status=status,
            plan_states=None if safe else expert_diag.plan_states,
            plan_controls=None if safe else expert_diag.plan_controls,
            extra={
                "intervened": not safe,
                "intervention_reason": None if reason is None else reason.value,
                "predicted_violation": None if self._violation is None else self._violation.value,
                "interventions": self.interventions,
                "interventions_by_reason": dict(self.interventions_by_reason),
                "steps": self.steps,
                "predicted_min_separation_m": min_sep,
                **self._monitor_extra(),
                "expert_ms": 1e3 * (t1 - t0),
                "filter_ms": 1e3 * (time.perf_counter() - t1),
            },
        )
        return action

    def _monitor_extra(self) -> dict[str, Any]:
        if self.monitor is None:
            return {"monitor": False}
        return {"monitor": True, "ood_stats": self.monitor.stats is not None,
                **self.monitor.scores}  # fmt: skip

    # ------------------------------------------------------------------ prediction
    @property
    def _n_pending(self) -> int:
        """Actions sent that act after this observation: the action delay (the expert's
        estimate when the env draws it from a range, :class:`MPCPolicy`) plus the
        observation delay."""
        delay = (
            self.expert.action_delay_steps
            if self._expert_estimates_delay
            else self.env.action_delay_steps
        )
        return min(int(delay) + self.env.observation_delay_steps, self._longest_pending)

    def check(self, obs: np.ndarray, candidate: np.ndarray) -> tuple[float, bool]:
        """Predict the candidate's consequences: (min predicted separation (m), safe?).

        Call after the student acted on ``obs`` (a student with history: after its
        memory took ``obs``). The failed check, if any, is :attr:`last_violation`.
        """
        self._violation = None
        d = np.asarray(self.expert.disturbance_mps2, dtype=np.float64)
        a0 = np.asarray(candidate, dtype=np.float64)
        o = np.asarray(obs, dtype=np.float64)
        if not (a0.shape == (4,) and _finite(a0) and _finite(d) and _finite(o)):
            self._violation = Violation.NOT_FINITE
            return math.nan, False
        parts = split_observation(o)
        pred = self.predictor
        x = pred.start(parts["ego_state"])
        target = parts["target"]
        p_obst, v_obst = parts["obstacle_pos"], parts["obstacle_vel"]
        n_pending = self._n_pending
        sent = list(self._sent)[len(self._sent) - n_pending :] if n_pending else []
        queue = deque(np.asarray(a, dtype=np.float64) for a in sent)
        queue.append(a0)
        memory = (
            self._memory.copy()
            if self._history_steps and self.rollout is FilterRollout.STUDENT
            else None
        )
        dt = self.env.control_dt_s
        min_sep = math.inf
        for k in range(1, n_pending + self.horizon_steps + 1):
            a = queue.popleft()
            if not _finite(a):
                self._violation = Violation.NOT_FINITE
                return min_sep, False
            x = pred.step(x, a, d)
            p = pred.position(x)
            o_pos = p_obst + v_obst * (k * dt)
            offset = p - o_pos
            sep = float(np.linalg.norm(offset))
            min_sep = min(min_sep, sep)
            velocity, rates = pred.envelope(x, a)
            self._violation = self._violated(x, p, offset, velocity, rates)
            if self._violation is not None:
                return min_sep, False
            last = queue[-1] if queue else a
            if self.rollout is FilterRollout.STUDENT:
                o_k = build_observation(pred.ego_state(x, a), target, o_pos, v_obst, last)
                student_input = o_k if memory is None else memory.push(o_k)
                queue.append(np.asarray(self._network(student_input), dtype=np.float64))
            else:
                queue.append(a0)
        return min_sep, True

    @property
    def last_violation(self) -> Violation | None:
        """The check the last prediction failed (None: it passed, or none was made)."""
        return self._violation

    def _violated(
        self,
        x: np.ndarray,
        p: np.ndarray,
        offset: np.ndarray,
        velocity: np.ndarray,
        rates: np.ndarray,
    ) -> Violation | None:
        """The first check one predicted step fails (None: it passes all)."""
        if not (_finite(x) and _finite(velocity) and _finite(rates)):
            return Violation.NOT_FINITE
        scaled = offset * self._inv_radii
        if float(scaled @ scaled) < 1.0:
            return Violation.KEEP_OUT
        if float(np.max(np.abs(p))) > self._bound:
            return Violation.BOUNDS
        if p[2] < self._floor:
            return Violation.FLOOR
        if float(np.max(np.abs(velocity))) > self._max_speed:
            return Violation.SPEED
        if rates.size and float(np.max(np.abs(rates))) > self._max_rate:
            return Violation.RATE
        return None
