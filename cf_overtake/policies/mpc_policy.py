"""The MPC expert as a policy of CfOvertake-v0.

Each ``act``:

1. reads the observation back into the model's state, the target and the obstacle
   (:func:`cf_overtake.envs.observation.split_observation`);
2. compensates the known delays (the report's predictor zeta_hat_{k+1}): the state is
   ``observation_delay_steps`` old, and the action computed now is applied
   ``action_delay_steps`` later, so the state is predicted with the model over those
   steps under the rotor speeds already sent;
3. estimates a constant world-frame acceleration disturbance from what the model
   mispredicted over the last step (offset-free MPC: a heavier or weaker drone than the
   model, measured to hover 5 cm low at +7 % mass without it); the OCP plans with it and
   measures its control cost from the hover of the model under it
   (``MPCConfig.offset_free_reference``, docs/mpc.md §6);
4. predicts the obstacle over the horizon (constant velocity from the observation, or
   the scenario's true motion when privileged);
5. solves the MPC and returns its first control as a normalised action, for either
   control mode of the env.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cf_overtake import quaternion as quat
from cf_overtake.dynamics import QUAT, VEL
from cf_overtake.envs.actions import (
    AttitudeCommand,
    ControlMode,
    action_to_attitude,
    action_to_rpm,
    attitude_to_action,
    rpm_to_action,
)
from cf_overtake.envs.observation import split_observation
from cf_overtake.envs.scenarios import Scenario
from cf_overtake.mpc.attitude_model import ATT_VEL, attitude_state_from_full
from cf_overtake.mpc.config import (
    ModelName,
    MPCConfig,
    MPCPolicySettings,
    ObstaclePrediction,
    load_expert_settings,
)
from cf_overtake.mpc.controller import MPC
from cf_overtake.mpc.solution import MPCSolution
from cf_overtake.params import DEFAULT_PARAMS, CrazyflieParams
from cf_overtake.policies.base import PolicyDiagnostics

__all__ = ["MPCPolicy", "ObstaclePrediction", "EnvSpec", "load_mpc_policy"]

_DELAY_EMA = 0.02
"""Per-step weight of the newest residual in the delay estimate (-): ~50 informative
steps, 1 s at 50 Hz (0.2, ~5 steps, let the estimator noise flip it at the target)."""
_DELAY_MIN_SPREAD = 1e-4
"""Least squared difference between the candidate delays' weighted predictions for a
step to count as evidence (a velocity of 1 mm/s or an angle of 1 mrad, weighted 10)."""
_DELAY_RESIDUAL_WEIGHTS = {
    # zeta: p, q, body v, body rates; a rotor speed acts on the rates within one step
    ModelName.ROTOR: np.r_[np.zeros(7), np.full(3, 10.0), np.ones(3)],
    # (p, v world, roll, pitch, yaw): a setpoint acts on roll and pitch within one step
    ModelName.ATTITUDE: np.r_[np.zeros(3), np.full(3, 10.0), np.full(3, 10.0)],
}
"""What the delay estimate compares (per unit of the model's state): the states the
last control moved within the step, velocity weighted 10 per m/s."""


@dataclass(frozen=True)
class EnvSpec:
    """What a policy must know of the env it acts in.

    :param control: the env's control mode.
    :param control_dt_s: env step (s).
    :param action_delay_steps: tau_t in control steps.
    :param observation_delay_steps: tau_r in control steps.
    :param params: the nominal drone (the model; the env may randomise its own).
    :param action_delay_range_steps: (low, high) when the env draws its action delay
        per episode from that range (control steps): the policy then estimates the
        episode's delay online within it (:class:`MPCPolicy`); None: the delay is
        ``action_delay_steps``.
    """

    control: ControlMode = ControlMode.ROTOR_SPEEDS
    control_dt_s: float = 0.02
    action_delay_steps: int = 0
    observation_delay_steps: int = 0
    params: CrazyflieParams = DEFAULT_PARAMS
    action_delay_range_steps: tuple[int, int] | None = None

    @classmethod
    def from_env_config(cls, env_config: Mapping[str, Any] | None) -> EnvSpec:
        """From the keyword arguments given to the env (those the MPC does not need are
        ignored).

        :raises SettingsError: a key that is not a ``CfOvertakeEnv`` keyword argument
            (a typo such as ``action_delay_step`` would plan for no delay).
        """
        from cf_overtake.envs.realism import DelayRange
        from cf_overtake.policies.env_config import check_env_config

        check_env_config(env_config, "MPC env config")
        cfg = env_config or {}
        delay_range = DelayRange.coerce(cfg.get("action_delay_range_steps"))
        return cls(
            control=ControlMode(cfg.get("control", ControlMode.ROTOR_SPEEDS)),
            control_dt_s=float(cfg.get("control_dt_s", 0.02)),
            action_delay_steps=int(cfg.get("action_delay_steps", 0)),
            observation_delay_steps=int(cfg.get("observation_delay_steps", 0)),
            params=cfg.get("params", DEFAULT_PARAMS),
            action_delay_range_steps=(
                None if delay_range is None else (delay_range.low, delay_range.high)
            ),
        )


class MPCPolicy:
    """The MPC expert behind the :class:`cf_overtake.policies.base.Policy` interface.

    :param config: the MPC's settings (its dt_s is set to the env's control period).
    :param env: the env it acts in.
    :param prediction: how the obstacle is predicted.
    :param compensate_delay: predict the state over the known delays.
    :param disturbance_gain: per-step gain of the disturbance estimate in [0, 1] (0: off);
        0.05 at 50 Hz is a 0.4 s time constant.
    :param disturbance_limit_mps2: bound on each component of the estimate (m/s^2).
    """

    def __init__(
        self,
        config: MPCConfig | None = None,
        env: EnvSpec | None = None,
        prediction: str | ObstaclePrediction = ObstaclePrediction.CONSTANT_VELOCITY,
        compensate_delay: bool = True,
        disturbance_gain: float = 0.05,
        disturbance_limit_mps2: float = 3.0,
    ) -> None:
        self.settings = MPCPolicySettings(
            obstacle_prediction=ObstaclePrediction.parse(prediction).value,
            compensate_delay=compensate_delay,
            disturbance_gain=float(disturbance_gain),
            disturbance_limit_mps2=float(disturbance_limit_mps2),
        )
        self.env = env or EnvSpec()
        # The plan's model follows the env's control mode: rotor speeds are planned with
        # the report's model, attitude setpoints with the attitude-controlled drone
        # (taking a rotor-speed plan's next attitude as the setpoint left the bounds in
        # every seed episode: the onboard PID lags the plan by ~0.15 s).
        model = ModelName.ATTITUDE if self.env.control is ControlMode.ATTITUDE else ModelName.ROTOR
        self.config = (config or MPCConfig()).with_(dt_s=self.env.control_dt_s, model=model.value)
        self.prediction = ObstaclePrediction(self.settings.obstacle_prediction)
        self.compensate_delay = self.settings.compensate_delay
        self.disturbance_gain = self.settings.disturbance_gain
        self.disturbance_limit_mps2 = self.settings.disturbance_limit_mps2
        self.mpc = MPC(self.config, self.env.params)
        self._problem = self.mpc.problem
        self._model_step = self._problem.dynamics  # F(x, du, d), the plan's own model
        self._delay_range = self.env.action_delay_range_steps
        longest = self._delay_range[1] if self._delay_range else self.env.action_delay_steps
        self._delay_steps = self.env.action_delay_steps  # the estimate, with a range
        self._delay_cost = np.zeros(longest + 1)
        # Controls sent, oldest first: the last n_pending act between this observation
        # and the coming action, the one before them acted over the last step.
        self._sent: deque[np.ndarray] = deque(maxlen=longest + self.env.observation_delay_steps + 1)
        self._prev_state: np.ndarray | None = None
        self.disturbance_mps2 = np.zeros(3)
        self._scenario: Scenario | None = None
        self._steps = 0
        self._diag = PolicyDiagnostics()
        self.reset()

    # ------------------------------------------------------------------ interface
    def reset(self) -> None:
        """New episode: cold solver, hover assumed for the actions in flight."""
        self.mpc.reset()
        hover = self._problem.to_physical(np.zeros(4))
        self._sent.clear()
        for _ in range(self._sent.maxlen or 1):
            self._sent.append(hover)
        self._delay_steps = self.env.action_delay_steps
        if self._delay_range is not None:
            low, high = self._delay_range
            self._delay_steps = min(max(self._delay_steps, low), high)
        self._delay_cost[:] = 0.0
        self._prev_state = None
        self.disturbance_mps2 = np.zeros(3)
        self._steps = 0
        self._diag = PolicyDiagnostics()

    def set_scenario(self, scenario: Scenario) -> None:
        """The scenario of the coming episode (used by privileged prediction)."""
        self._scenario = scenario

    @classmethod
    def from_settings(
        cls, config: MPCConfig, settings: MPCPolicySettings, env: EnvSpec | None = None
    ) -> MPCPolicy:
        """The policy of validated settings (see ``load_expert_settings``)."""
        return cls(
            config,
            env,
            prediction=settings.obstacle_prediction,
            compensate_delay=settings.compensate_delay,
            disturbance_gain=settings.disturbance_gain,
            disturbance_limit_mps2=settings.disturbance_limit_mps2,
        )

    @property
    def diagnostics(self) -> PolicyDiagnostics:
        """Compute time, status and plan of the last action."""
        return self._diag

    @property
    def action_delay_steps(self) -> int:
        """The action delay the policy compensates (control steps): the env's, or, when
        the env draws it from a range, the current estimate."""
        return self._delay_steps

    @property
    def _n_pending(self) -> int:
        """Controls sent that act after this observation: action + observation delay."""
        return self._delay_steps + self.env.observation_delay_steps

    def record_applied(self, action: np.ndarray) -> None:
        """``action`` (normalised, in the env's action space), not this policy's own,
        was sent to the env after the last :meth:`act`.

        The delay compensation and the disturbance estimate use the controls the policy
        believes it sent; when another policy's action is applied (a safety filter, a
        DAgger rollout), that belief is corrected here. Rotor-speed actions become rotor
        speeds (RPM), attitude actions the attitude model's (roll, pitch, yaw rate, thrust).
        """
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (4,) or not np.all(np.isfinite(a)):
            raise ValueError(f"action must be 4 finite numbers, got {action!r}")
        if self._problem.is_rotor:
            u = action_to_rpm(a, self.env.params)
        else:
            c = action_to_attitude(a, self.env.params)
            u = np.array([c.roll_rad, c.pitch_rad, c.yaw_rate_radps, c.thrust_n])
        self._sent[-1] = np.asarray(u, dtype=np.float64)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The normalised action (float32, 4) for this observation."""
        t0 = time.perf_counter()
        o = np.asarray(obs, dtype=np.float64)
        if o.shape != (26,) or not np.all(np.isfinite(o)):
            raise ValueError(
                f"observation must be 26 finite numbers (CfOvertake-v0 layout), got "
                f"shape {o.shape} with {int(np.sum(~np.isfinite(o)))} non-finite entries"
            )
        parts = split_observation(o)
        full = parts["ego_state"]
        full[QUAT] = quat.normalize(full[QUAT])
        measured = full if self._problem.is_rotor else attitude_state_from_full(full)
        prev, self._prev_state = self._prev_state, measured
        if prev is not None:
            predicted = self._predict_last_step(prev)
            self._update_delay(measured, predicted)
            self._update_disturbance(measured, predicted)
        state = self._predict_state(measured)
        obstacle = self._predict_obstacle(parts["obstacle_pos"], parts["obstacle_vel"])
        sol = self.mpc.solve(
            state, parts["target"], obstacle, self.disturbance_mps2, previous_control=self._sent[-1]
        )
        action = self._to_action(sol)
        self._sent.append(sol.u0)
        self._steps += 1
        self._diag = PolicyDiagnostics(
            compute_ms=1e3 * (time.perf_counter() - t0),
            status=sol.status.value,
            plan_states=sol.states,
            plan_controls=sol.controls if self._problem.is_rotor else None,
            extra={
                "solve_ms": sol.solve_ms,
                "message": sol.message,
                "disturbance_mps2": self.disturbance_mps2.copy(),
                "action_delay_steps": self._delay_steps,
                "model": self._problem.model.value,
                "plan_controls_physical": sol.controls,
                "obstacle_plan_m": obstacle,
            },
        )
        return action

    # ------------------------------------------------------------------ internals
    def _step_model(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """One step of the plan's model under the physical control u."""
        du = self._problem.to_du(u)
        return np.asarray(self._model_step(x, du, self.disturbance_mps2)).ravel()

    def _world_velocity(self, x: np.ndarray) -> np.ndarray:
        if self._problem.is_rotor:
            return quat.rotate(quat.normalize(x[QUAT]), x[VEL])
        return x[ATT_VEL]

    def _predict_last_step(self, prev: np.ndarray) -> dict[int, np.ndarray]:
        """The model's state now from ``prev`` (the last measured) under the control that
        acted over the last step, for each action delay in question (control steps): the
        env's range when the delay is estimated, else the one compensated; none when
        neither the delay nor the disturbance is estimated."""
        if self._delay_range is not None:
            delays = range(self._delay_range[0], self._delay_range[1] + 1)
        elif self.disturbance_gain != 0.0:
            delays = range(self._delay_steps, self._delay_steps + 1)
        else:
            return {}
        lag = self.env.observation_delay_steps
        return {d: self._step_model(prev, self._sent[-1 - (d + lag)]) for d in delays}

    def _update_disturbance(self, measured: np.ndarray, predicted: dict[int, np.ndarray]) -> None:
        """d <- d + gain * (world-velocity residual of the last step) / dt, bounded; the
        prediction is the one under the delay compensated (after this step's estimate)."""
        if self.disturbance_gain == 0.0:
            return
        residual = self._world_velocity(measured) - self._world_velocity(
            predicted[self._delay_steps]
        )
        d = self.disturbance_mps2 + self.disturbance_gain * residual / self.env.control_dt_s
        lim = self.disturbance_limit_mps2
        self.disturbance_mps2 = np.clip(d, -lim, lim)

    def _update_delay(self, measured: np.ndarray, predicted: dict[int, np.ndarray]) -> None:
        """The action delay of this episode, when the env draws it from a range: for each
        delay d of the range, how well the model under the control that d implies for the
        last step predicted ``measured`` (the response to the controls: rates and
        velocity for the rotor model, attitude and velocity for the attitude model),
        averaged over ~50 informative steps (EMA 0.02); the estimate moves to the best d
        when it predicts strictly better. A step is informative when the delays' own
        predictions differ by more than :data:`_DELAY_MIN_SPREAD`: while the controls
        sent barely change (a hover, the hold at the target) the model's small errors
        would otherwise decide, so the evidence of the last manoeuvre is kept."""
        if self._delay_range is None:
            return
        weights = _DELAY_RESIDUAL_WEIGHTS[self._problem.model]
        weighted = {d: weights * x for d, x in predicted.items()}
        first = weighted[self._delay_range[0]]
        spread = max(float(np.sum((p - first) ** 2)) for p in weighted.values())
        if spread < _DELAY_MIN_SPREAD:
            return
        target = weights * measured
        for d, p in weighted.items():
            error = float(np.sum((target - p) ** 2))
            self._delay_cost[d] += _DELAY_EMA * (error - self._delay_cost[d])
        low, high = self._delay_range
        best = low + int(np.argmin(self._delay_cost[low : high + 1]))
        if self._delay_cost[best] < self._delay_cost[self._delay_steps]:  # ties: keep
            self._delay_steps = best

    def _predict_state(self, state: np.ndarray) -> np.ndarray:
        """zeta at the time the coming action takes effect (delay compensation)."""
        if not (self.compensate_delay and self._n_pending):
            return state
        x = state
        for u in list(self._sent)[len(self._sent) - self._n_pending :]:
            x = self._step_model(x, u)
        if self._problem.is_rotor:
            x[QUAT] = quat.normalize(x[QUAT])
        return x

    def _lookahead_s(self) -> float:
        """How far ahead of the observation the plan starts (s)."""
        return (self._n_pending if self.compensate_delay else 0) * self.env.control_dt_s

    def _predict_obstacle(self, position: np.ndarray, velocity: np.ndarray) -> np.ndarray:
        """The obstacle's positions at the N+1 stages (N+1, 3) (m)."""
        N, dt = self.config.horizon, self.config.dt_s
        t = self._lookahead_s() + dt * np.arange(N + 1)
        if self.prediction is ObstaclePrediction.PRIVILEGED:
            if self._scenario is None:
                raise RuntimeError(
                    "privileged obstacle prediction needs the scenario: call "
                    "policy.set_scenario(env.unwrapped.scenario) after each reset"
                )
            now = self._steps * self.env.control_dt_s
            return np.array([self._scenario.obstacle_state(now + tk)[0] for tk in t])
        return position + velocity * t[:, None]

    def _to_action(self, sol: MPCSolution) -> np.ndarray:
        """The first control in the env's action space."""
        params = self.env.params
        if self._problem.is_rotor:
            return np.clip(rpm_to_action(sol.u0, params), -1.0, 1.0)
        roll, pitch, yaw_rate, thrust = (float(v) for v in sol.u0)
        command = AttitudeCommand(roll, pitch, yaw_rate, thrust)
        return np.clip(attitude_to_action(command, params), -1.0, 1.0)


def load_mpc_policy(
    path: str | Path, env_config: Mapping[str, Any] | None = None, **overrides: Any
) -> MPCPolicy:
    """The MPC expert of a settings file (``[mpc]`` and ``[policy]`` tables).

    :param env_config: the env's keyword arguments (control mode, period, delays, params).
    :param overrides: ``[policy]`` or ``[mpc]`` names, checked like the file's keys.
    :raises SettingsError: a bad file, an unknown option or a wrong type (file and key named).
    """
    settings = load_expert_settings(path)
    if overrides:
        settings = settings.with_overrides(overrides, f"load_policy option for {path}")
    return MPCPolicy.from_settings(
        settings.mpc, settings.policy, EnvSpec.from_env_config(env_config)
    )
