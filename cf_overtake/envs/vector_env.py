"""CfOvertake-v0 as a native batched Gymnasium ``VectorEnv``: N worlds stepped together.

``gym.make_vec("CfOvertake-v0", num_envs=N, vectorization_mode="vector_entry_point")``
returns :class:`CfOvertakeVectorEnv`. The N drones are the simulations of one
``mujoco.batch.Batch`` (MuJoCo >= 4), stepped ``n_substeps`` at a time on a thread pool;
in ``attitude`` mode every world carries its onboard PID in its ``userdata`` row and
MuJoCo runs it inside each substep (:mod:`cf_overtake.envs.attitude_native`).
Observations, rewards and events are NumPy operations over all worlds, with the single
env's formulas in the single env's order, so world i reproduces
:class:`~cf_overtake.envs.cf_overtake_env.CfOvertakeEnv` seeded with ``seed + i`` and
given the same actions (tests/test_vector_env.py: <= 1e-9).

Everything the single env takes is accepted here with the same meaning (scenarios,
jitter, domain randomisation, motor lag, action / observation delay, observation
noise, both control modes, success and penalty settings). Per world and only at its
reset, Python draws the scenario (:func:`~cf_overtake.envs.scenarios.make_scenario`) and
the randomised parameters from that world's generator, as the single env does;
observation noise, when enabled, is drawn per world and step from the same generator.

Autoreset follows Gymnasium: ``autoreset_mode="NextStep"`` (default; the step after a
world ends returns its reset observation, reward 0) or ``"SameStep"`` (the reset
observation at once, the last one in ``info["final_obs"]``, its info in
``info["final_info"]``). Episodes are truncated at ``max_episode_steps``.
"""

from __future__ import annotations

import copy
import os
from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv

from cf_overtake.envs import model as scene
from cf_overtake.envs.actions import MAX_TILT_RAD, MAX_YAW_RATE_RADPS, ControlMode
from cf_overtake.envs.attitude_controller import (
    AttitudeController,
    controller_userdata,
    scaled_gain_userdata,
)
from cf_overtake.envs.attitude_native import USERDATA_LAYOUT, install_callback
from cf_overtake.envs.cf_overtake_env import CfOvertakeEnv
from cf_overtake.envs.core import ego_state
from cf_overtake.envs.core_episode import (
    apply_conditions,
    check_reset_options,
    episode_scenario,
    step_info,
)
from cf_overtake.envs.downwash import DownwashModel
from cf_overtake.envs.events import EventDetector, Events, distances
from cf_overtake.envs.native import NativeBatch, PhysicsBackend
from cf_overtake.envs.observation import build_observation
from cf_overtake.envs.realism import (
    DelayLine,
    DelayRange,
    DomainRandomization,
    EpisodeConditions,
    ObservationNoise,
    draw_conditions,
)
from cf_overtake.envs.registration import MAX_EPISODE_STEPS
from cf_overtake.envs.rewards import RewardConfig, reward_terms
from cf_overtake.envs.scenarios import Scenario

__all__ = ["CfOvertakeVectorEnv"]

mujoco = scene.mujoco

_ACTION_TOLERANCE = 1.0 + 1e-6
_RANDOMISED_FIELDS = (
    "body_mass",
    "body_inertia",
    "actuator_gainprm",
    "actuator_gear",
    # derived by mj_setConst from the mass and inertia (scene.set_physical_params)
    "body_subtreemass",
    "dof_M0",
    "dof_invweight0",
    "body_invweight0",
    "actuator_acc0",
)


def _batch_class() -> Any:
    try:
        from mujoco.batch import Batch
    except ImportError:  # MuJoCo < 4
        raise ImportError(
            f"the batched CfOvertake env needs mujoco>=4.0 (mujoco.batch); found "
            f"{mujoco.__version__}. Upgrade mujoco, or use gym.make_vec(..., "
            "vectorization_mode='sync')"
        ) from None
    return Batch


class CfOvertakeVectorEnv(VectorEnv):
    """``num_envs`` CfOvertake-v0 worlds in one batched MuJoCo simulation.

    :param num_envs: number of worlds N.
    :param num_threads: threads of the batch (the caller's included); None: one per
        CPU, at most N.
    :param physics: ``"mujoco"`` (default: ``mujoco.batch.Batch``) or ``"native"`` (the
        compiled physics of :mod:`cf_overtake.envs.native` over the same state rows,
        equal to MuJoCo's to rounding: tests/test_native_physics.py).
    :param max_episode_steps: truncation length (control steps), as the registration's.
    :param autoreset_mode: ``"NextStep"`` (default) or ``"SameStep"`` (see module doc).
    :param env_kwargs: the single env's keyword arguments (scenario, control, delays,
        noise, randomize, ...), validated by building one single env.
    """

    def __init__(
        self,
        num_envs: int,
        *,
        num_threads: int | None = None,
        physics: PhysicsBackend | str = PhysicsBackend.MUJOCO,
        max_episode_steps: int = MAX_EPISODE_STEPS,
        autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
        **env_kwargs: Any,
    ) -> None:
        if not (isinstance(num_envs, int | np.integer) and num_envs >= 1):
            raise ValueError(f"num_envs must be a whole number >= 1, got {num_envs!r}")
        if not (isinstance(max_episode_steps, int | np.integer) and max_episode_steps >= 1):
            raise ValueError(f"max_episode_steps must be >= 1 steps, got {max_episode_steps!r}")
        mode = AutoresetMode(autoreset_mode)
        if mode is AutoresetMode.DISABLED:
            raise ValueError("autoreset_mode must be 'NextStep' or 'SameStep'")
        if env_kwargs.get("render_mode") is not None:
            raise ValueError("the batched env does not render; use gym.make for videos")
        self.physics = PhysicsBackend.coerce(physics)
        Batch = _batch_class()
        # The single env validates the arguments and holds the scene, settings and the
        # scratch MjData the contact checks run on.
        self._template = CfOvertakeEnv(**env_kwargs)
        t = self._template
        self.num_envs = int(num_envs)
        self.max_episode_steps = int(max_episode_steps)
        self.metadata = {"autoreset_mode": mode, "render_fps": t.metadata["render_fps"]}
        self.single_action_space = t.action_space
        self.single_observation_space = t.observation_space
        self.action_space = gym.vector.utils.batch_space(t.action_space, self.num_envs)
        self.observation_space = gym.vector.utils.batch_space(t.observation_space, self.num_envs)
        self.render_mode = None

        self.params = t.params
        self.control = t.control
        self._rotor_mode = self.control is ControlMode.ROTOR_SPEEDS
        self.n_substeps = t.n_substeps
        self.control_dt_s = t.control_dt_s
        self._hover_rpm = self.params.hover_rpm
        self._hover_action = t.hover_action.astype(np.float64)
        k = t.config  # the constructor's arguments with its defaults (validated)
        self._scenario_spec = k["scenario"]
        self._jitter_m = float(k["start_jitter_m"])
        self._randomization = DomainRandomization.coerce(k["randomize"])
        self._noise = ObservationNoise.coerce(k["obs_noise_std"])
        self._noisy = self._noise.active
        self._action_delay_steps = int(k["action_delay_steps"])
        self._delay_range = DelayRange.coerce(k["action_delay_range_steps"])
        self._jitter_prob = float(k["action_jitter_prob"])
        self._downwash = DownwashModel.coerce(k["downwash"])
        max_delay = (
            self._delay_range.high if self._delay_range is not None else self._action_delay_steps
        )
        self._observation_delay_steps = int(k["observation_delay_steps"])
        self._ideal_sensing = not self._noisy and self._observation_delay_steps == 0
        self._rewards = RewardConfig(k["success_bonus"], k["collision_penalty"], k["crash_penalty"])
        self._terminate_on_success = bool(k["terminate_on_success"])
        self._success_radius_m = float(k["success_radius_m"])
        self._success_speed_mps = float(k["success_speed_mps"])
        self._success_hold_steps = max(1, round(k["success_hold_s"] / self.control_dt_s))

        model = t.model
        ids = scene.SceneIds.of(model)
        self._ids = ids
        n = self.num_envs
        threads = num_threads if num_threads is not None else min(n, os.cpu_count() or 1)
        match self.physics:
            case PhysicsBackend.MUJOCO:
                if not self._rotor_mode:
                    install_callback()  # the batch runs the compiled PID; no fallback
                self._batch = Batch(model, n, int(threads))
            case PhysicsBackend.NATIVE:  # the same rows and PID, integrated in C
                self._batch = NativeBatch(model, n, int(threads), control=self.control)
            case other:  # pragma: no cover - coerce() admits only the above
                raise ValueError(f"unknown physics backend {other!r}")
        b = self._batch
        self._qpos, self._qvel, self._act = b.bind("qpos"), b.bind("qvel"), b.bind("act")
        self._ctrl, self._mocap = b.bind("ctrl"), b.bind("mocap_pos")
        self._userdata = b.bind("userdata")
        self._xfrc = b.bind("xfrc_applied") if self._downwash is not None else None
        self._state = b.state
        default = mujoco.MjData(model)
        self._default_state = np.empty(b.nstate)
        mujoco.mj_getState(model, default, self._default_state, mujoco.mjtState.mjSTATE_INTEGRATION)
        self._randomised = (
            {name: b.expand(name) for name in _RANDOMISED_FIELDS}
            if self._randomization.active
            else {}
        )
        self._scratch_model = copy.copy(model) if self._randomised else None
        self._scratch = mujoco.MjData(model)
        self._events = EventDetector(
            model, self._scratch, ids, self.params,
            self._success_radius_m, self._success_speed_mps, self._success_hold_steps,
            num_worlds=n, load_world=self._load_world,
        )  # fmt: skip
        if not self._rotor_mode:
            controller = AttitudeController(self.params, k["firmware"], t.physics_dt_s)
            self._userdata_row = controller_userdata(controller, model, ids.ego_body)
        self._hover_act = scene.rotor_ctrl(np.full(4, self._hover_rpm), self.params)

        # per-world episode state
        self._rngs: list[np.random.Generator] = [seeding.np_random(None)[0] for _ in range(n)]
        self._scenarios: list[Scenario] = [t.scenario] * n
        self._obstacle_start = np.zeros((n, 3))
        self._obstacle_velocity = np.zeros((n, 3))
        self._obstacle_duration = np.zeros(n)
        self._target = np.zeros((n, 3))
        self._steps = np.zeros(n, dtype=np.int64)
        self._prev_action = np.tile(self._hover_action, (n, 1))
        self._applied_action = self._prev_action.copy()
        # the last max_delay + 1 actions of every world, a ring: world i applies the one
        # sent delay[i] steps ago (the single env's DelayLine)
        self._action_buffer = np.zeros((max_delay + 1, n, 4))
        self._action_head = 0
        self._delay = np.full(n, self._action_delay_steps, dtype=np.int64)
        self._conditions: list[EpisodeConditions] = [t.conditions] * n
        self._sag_per_s = np.zeros(n)
        self._rotor_gain0 = np.zeros((n, 4))
        self._observation_delay: list[DelayLine[tuple[Any, ...]]] = [
            DelayLine(self._observation_delay_steps) for _ in range(n)
        ]
        self._needs_reset = np.zeros(n, dtype=bool)
        self._has_reset = False  # step() before the first reset() is refused, as gym.make's
        self._all = np.ones(n, dtype=bool)
        self._reset_worlds(np.arange(n), {})

    # ------------------------------------------------------------------ properties
    @property
    def scenarios(self) -> tuple[Scenario, ...]:
        """The current scenario of each world."""
        return tuple(self._scenarios)

    @property
    def conditions(self) -> tuple[EpisodeConditions, ...]:
        """What each world's current episode drew (see the single env's ``conditions``)."""
        return tuple(self._conditions)

    @property
    def hover_action(self) -> np.ndarray:
        """The action that hovers the nominal drone in this control mode (4,)."""
        return self._hover_action.copy()

    @property
    def batch(self) -> Any:
        """The ``mujoco.batch.Batch`` of the worlds (a :class:`NativeBatch` with
        ``physics="native"``)."""
        return self._batch

    # ------------------------------------------------------------------ gym API
    def reset(
        self,
        *,
        seed: int | Sequence[int | None] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every world (or those of ``options["reset_mask"]``).

        :param seed: world i gets ``seed + i`` (or ``seed[i]`` from a sequence), as
            Gymnasium's sync vector env seeds its sub-envs.
        :param options: the single env's reset options, for every reset world. With
            ``reset_mask``, the rows of the worlds not reset are zeros in the returned
            observation (Gymnasium's sync vector env would return their last one).
        """
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        worlds = np.arange(self.num_envs) if mask is None else np.flatnonzero(mask)
        if seed is not None:
            seeds = (
                [seed + i for i in range(self.num_envs)]
                if isinstance(seed, int | np.integer)
                else list(seed)
            )
            if len(seeds) != self.num_envs:
                raise ValueError(f"seed must be an int or {self.num_envs} seeds, got {seed!r}")
            for i in worlds:
                self._rngs[i] = seeding.np_random(seeds[i])[0]
        check_reset_options(options)
        obs = np.zeros((self.num_envs, *self.single_observation_space.shape), np.float32)
        obs[worlds] = self._reset_worlds(worlds, options)
        self._needs_reset[worlds] = False
        self._has_reset = True
        info = self._start_info(np.arange(self.num_envs))
        info.update({f"_{k}": self._all for k in info})
        return obs, info

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Step every world by one control period under ``actions`` (N, 4).

        :raises gymnasium.error.ResetNeeded: before the first :meth:`reset`.
        """
        if not self._has_reset:
            raise gym.error.ResetNeeded("call reset() before step() (as with gym.make's envs)")
        a = self._check_actions(actions)
        n = self.num_envs
        restarting = (
            self._needs_reset.copy()
            if self.metadata["autoreset_mode"] is (AutoresetMode.NEXT_STEP)
            else np.zeros(n, dtype=bool)
        )
        applied = self._delay_actions(a, restarting)
        rpm = self._step_physics(applied)
        self._prev_action = a
        self._steps += 1
        time_s = self._steps * self.control_dt_s

        state = self._ego_state()
        obstacle_pos, obstacle_vel = self._obstacle_state(time_s)
        self._mocap[:, self._ids.obstacle_mocap] = obstacle_pos
        ev = self._events.detect(state, obstacle_pos, self._target)
        crash = ev.out_of_bounds | ev.floor_contact
        terms = reward_terms(
            state, self._target, rpm, self._hover_rpm,
            success=ev.success_completed, collision=ev.collision, crash=crash,
            config=self._rewards,
        )  # fmt: skip
        reward = sum(terms.values())
        terminated = ev.collision | crash
        if self._terminate_on_success:
            terminated = terminated | ev.is_success
        truncated = (self._steps >= self.max_episode_steps) & ~terminated
        # worlds restarting now draw no observation noise before their reset's draws
        obs = self._observe(state, obstacle_pos, obstacle_vel, np.flatnonzero(~restarting))
        info = step_info(state, obstacle_pos, obstacle_vel, self._target, rpm, time_s, ev, terms)
        info.update({f"_{k}": self._all for k in info})
        done = terminated | truncated

        if restarting.any():  # NextStep: the worlds that ended last step start afresh
            ids = np.flatnonzero(restarting)
            obs[ids] = self._reset_worlds(ids, {})
            reward[ids] = 0.0
            terminated[ids] = truncated[ids] = done[ids] = False
            self._reset_info_rows(info, ids)
        if self.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP:
            self._needs_reset = done
        elif done.any():  # SameStep: reset now, the last observation in the info
            ids = np.flatnonzero(done)
            info["final_obs"] = obs.copy()
            info["_final_obs"] = done
            info["final_info"] = {k: v.copy() for k, v in info.items() if k[0] != "_"}
            info["_final_info"] = done
            obs[ids] = self._reset_worlds(ids, {})
        return obs, reward, terminated, truncated, info

    def close_extras(self, **kwargs: Any) -> None:
        self._template.close()

    # ------------------------------------------------------------------ reset
    def _reset_worlds(self, worlds: np.ndarray, options: Mapping[str, Any]) -> np.ndarray:
        """Reset the worlds ``worlds`` as the single env's reset does; return the
        observations of all worlds (N, 26), valid for ``worlds``."""
        ids = self._ids
        # mj_resetData of each world: its state row back to the model's defaults (a copy
        # is ~100x cheaper than Batch.reset on a few worlds)
        self._state[worlds] = self._default_state
        for i in worlds:
            rng = self._rngs[i]
            scenario = episode_scenario(
                options, self._scenario_spec, self._jitter_m, rng, self.params.safety_radius_m
            )
            if type(scenario).obstacle_state is not Scenario.obstacle_state:
                raise TypeError("the batched env computes the obstacle path of Scenario only")
            self._scenarios[i] = scenario
            conditions = draw_conditions(
                self.params, self._randomization, self._delay_range, self._action_delay_steps, rng
            )
            self._conditions[i] = conditions
            self._delay[i] = conditions.action_delay_steps
            if self._randomised:
                apply_conditions(
                    self._scratch_model, ids, conditions, self._scratch,
                    self._randomization.varies_rotors,
                )  # fmt: skip
                for name, values in self._randomised.items():
                    values[i] = getattr(self._scratch_model, name)
                self._rotor_gain0[i] = self._scratch_model.actuator_gainprm[ids.actuators, 0]
                self._sag_per_s[i] = conditions.battery_sag_per_s
            self._qpos[i, 0:3] = scenario.start_m
            self._qpos[i, 3:7] = (1.0, 0.0, 0.0, 0.0)
            self._obstacle_start[i] = scenario.obstacle_start_m
            self._obstacle_velocity[i] = scenario.obstacle_velocity_mps
            self._obstacle_duration[i] = scenario.obstacle_duration_s
            self._target[i] = scenario.target_m
        if self._act.shape[1]:
            self._act[worlds] = self._hover_act
        if not self._rotor_mode:
            for i in worlds:
                row, k = self._userdata_row, self._conditions[i].attitude_gain_scale
                self._userdata[i, : row.size] = row if k == 1.0 else scaled_gain_userdata(row, k)
        self._mocap[worlds, ids.target_mocap] = self._target[worlds]
        self._steps[worlds] = 0
        self._events.reset(worlds)
        self._prev_action[worlds] = self._hover_action
        self._applied_action[worlds] = self._hover_action
        self._action_buffer[:, worlds] = self._hover_action
        start_pos, start_vel = self._obstacle_state(np.zeros(self.num_envs))
        self._mocap[worlds, ids.obstacle_mocap] = start_pos[worlds]
        if self._ideal_sensing:  # only the reset rows (autoresets are every step at 1024)
            rows = self._ego_state(worlds)
            return build_observation(
                rows, self._target[worlds], start_pos[worlds], start_vel[worlds],
                self._prev_action[worlds],
            )  # fmt: skip
        state = self._ego_state()
        for i in worlds:
            measured = self._measure(int(i), state, start_pos, start_vel)
            self._observation_delay[i].reset(measured)
        return self._observe(state, start_pos, start_vel, worlds)[worlds]

    # ------------------------------------------------------------------ physics
    def _check_actions(self, actions: np.ndarray) -> np.ndarray:
        a = np.array(actions, dtype=np.float64)
        if a.shape != (self.num_envs, 4):
            raise ValueError(f"actions must have shape ({self.num_envs}, 4), got {a.shape}")
        if not np.isfinite(a).all():
            raise ValueError("actions contain NaN or inf; actions must be finite in [-1, 1]")
        if np.abs(a).max() > 1.0:
            if np.abs(a).max() > _ACTION_TOLERANCE:
                bad = int(np.flatnonzero(np.abs(a).max(axis=1) > _ACTION_TOLERANCE)[0])
                raise ValueError(
                    f"action {a[bad]!r} of world {bad} is outside the action space "
                    "Box(-1, 1, (4,)); clip or rescale it"
                )
            np.clip(a, -1.0, 1.0, out=a)
        return a

    def _delay_actions(self, a: np.ndarray, restarting: np.ndarray) -> np.ndarray:
        """The actions (N, 4) the worlds apply this step: world i the one sent delay[i]
        steps ago, or, on a late command, the one it has (the single env's DelayLine and
        jitter draw; no draw for the worlds ``restarting`` now)."""
        n = self.num_envs
        buffer, size = self._action_buffer, self._action_buffer.shape[0]
        if size > 1:
            head = self._action_head
            buffer[head] = a
            applied = buffer[(head - self._delay) % size, np.arange(n)]
            self._action_head = (head + 1) % size
        else:
            applied = a
        if self._jitter_prob:  # a late command: the drone keeps the one it has
            for i in np.flatnonzero(~restarting):
                if self._rngs[i].random() < self._jitter_prob:
                    applied[i] = self._applied_action[i]
        self._applied_action = applied
        return applied

    def _step_physics(self, applied: np.ndarray) -> np.ndarray:
        """Advance every world's physics by one control step under ``applied`` (N, 4);
        return the mean rotor speeds over it (N, 4) (RPM).

        The physics seam: the battery sag and the downwash (held over the substeps), the
        actuation (the rotor map, or the onboard PID run by MuJoCo inside each substep)
        and ``n_substeps`` MuJoCo steps. Everything else reads the worlds' qpos / qvel.
        """
        ids = self._ids
        if self._sag_per_s.any():
            gains = self._randomised["actuator_gainprm"]
            sag = np.maximum(0.0, 1.0 - self._sag_per_s * (self._steps * self.control_dt_s))
            gains[:, ids.actuators, 0] = self._rotor_gain0 * sag[:, None]
        if self._downwash is not None:  # the single env's force, per world
            down = self._downwash.force_n(self._qpos[:, 0:3], self._mocap[:, ids.obstacle_mocap])
            self._xfrc[:, ids.ego_body, 2] = -down
        if self._rotor_mode:  # the single env's plain-float map, in the same order
            u = (applied + 1.0) * 0.5
            self._ctrl[:] = u * u
            self._batch.step(nstep=self.n_substeps)
            return u * self.params.rpm_max
        ud = self._userdata
        cmd, _ = USERDATA_LAYOUT["COMMAND"]
        rpm_sum, _ = USERDATA_LAYOUT["RPM_SUM"]
        # action_to_attitude, elementwise
        ud[:, cmd] = applied[:, 0] * MAX_TILT_RAD
        ud[:, cmd + 1] = applied[:, 1] * MAX_TILT_RAD
        ud[:, cmd + 2] = applied[:, 2] * MAX_YAW_RATE_RADPS
        ud[:, cmd + 3] = (applied[:, 3] + 1.0) * 0.5 * self.params.thrust_max_n
        ud[:, rpm_sum : rpm_sum + 4] = 0.0
        self._batch.step(nstep=self.n_substeps)
        return ud[:, rpm_sum : rpm_sum + 4] / self.n_substeps

    def _ego_state(self, rows: np.ndarray | None = None) -> np.ndarray:
        """The true 13-states (N, 13), or those of ``rows``
        (:func:`~cf_overtake.envs.core.ego_state`)."""
        qpos, qvel = self._qpos, self._qvel
        if rows is not None:
            qpos, qvel = qpos[rows], qvel[rows]
        return ego_state(qpos[:, 0:7], qvel[:, 0:6])

    def _obstacle_state(self, time_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`Scenario.obstacle_state` of every world at its time (N, 3) x 2."""
        duration = self._obstacle_duration
        tau = np.minimum(np.maximum(time_s, 0.0), duration)
        position = self._obstacle_start + self._obstacle_velocity * tau[:, None]
        moving = (time_s < duration)[:, None]
        return position, np.where(moving, self._obstacle_velocity, 0.0)

    def _load_world(self, i: int) -> None:
        """World i's pose into the scratch MjData the contact checks run on."""
        self._scratch.qpos[:] = self._qpos[i]
        self._scratch.mocap_pos[:] = self._mocap[i]

    # ------------------------------------------------------------------ observation
    def _measure(
        self, i: int, state: np.ndarray, obstacle_pos: np.ndarray, obstacle_vel: np.ndarray
    ) -> tuple[Any, np.ndarray, np.ndarray]:
        if self._noisy:
            return self._noise.apply(state[i], obstacle_pos[i], obstacle_vel[i], self._rngs[i])
        return state[i], obstacle_pos[i], obstacle_vel[i]

    def _observe(
        self,
        state: np.ndarray,
        obstacle_pos: np.ndarray,
        obstacle_vel: np.ndarray,
        worlds: np.ndarray,
    ) -> np.ndarray:
        if not self._ideal_sensing:  # per world: noise draws and delay lines
            state, obstacle_pos, obstacle_vel = state.copy(), obstacle_pos.copy(), obstacle_vel
            obstacle_vel = obstacle_vel.copy()
            for i in worlds:
                measured = self._measure(int(i), state, obstacle_pos, obstacle_vel)
                ego, pos, vel = self._observation_delay[i].push(measured)
                state[i], obstacle_pos[i], obstacle_vel[i] = ego, pos, vel
        return build_observation(state, self._target, obstacle_pos, obstacle_vel, self._prev_action)

    def _start_info(self, rows: np.ndarray) -> dict[str, Any]:
        """The info of the worlds ``rows`` as a reset reports it (their current state, no
        events, no reward terms)."""
        state = self._ego_state(rows)
        time_s = self._steps[rows] * self.control_dt_s
        obstacle_pos, obstacle_vel = self._obstacle_state(self._steps * self.control_dt_s)
        obstacle_pos, obstacle_vel = obstacle_pos[rows], obstacle_vel[rows]
        target = self._target[rows]
        ev = Events.at_start(*distances(state, obstacle_pos, target))
        rpm = np.full((len(rows), 4), self._hover_rpm)
        return step_info(state, obstacle_pos, obstacle_vel, target, rpm, time_s, ev, {})

    def _reset_info_rows(self, info: dict[str, Any], ids: np.ndarray) -> None:
        """Overwrite the rows ``ids`` of a step's ``info`` with what a reset reports (the
        new episode's state, no events, no reward terms), for worlds reset in that step."""
        fresh = self._start_info(ids)
        for key, value in info.items():
            if key[0] == "_" or np.ndim(value) == 0:
                continue
            value[ids] = fresh.get(key, False if value.dtype == bool else 0.0)
