"""CfOvertake-v0 as a native batched Gymnasium ``VectorEnv``: N worlds stepped together.

``gym.make_vec("CfOvertake-v0", num_envs=N, vectorization_mode="vector_entry_point")``
returns :class:`CfOvertakeVectorEnv`. The N drones are the state rows of one batched
physics: ``mujoco.batch.Batch`` (MuJoCo >= 4; in ``attitude`` mode every world carries
its onboard PID in its ``userdata`` row and MuJoCo runs it inside each substep,
:mod:`cf_overtake.envs.attitude_native`), or with ``physics="native"`` the compiled
physics of :mod:`cf_overtake.envs.native` over the same rows.

Around the physics, both backends run one compiled env step
(:class:`~cf_overtake.envs.native.env_step.EnvKernel`, ``cf_env.c``): the action delay
and action map, the obstacle's path, the ego state, the events, the reward terms and the
observation of every world, the compiled form of the env core the single env runs
(:mod:`~cf_overtake.envs.core`, :mod:`~cf_overtake.envs.events`,
:mod:`~cf_overtake.envs.rewards`, :mod:`~cf_overtake.envs.observation`; pinned to them by
tests/test_env_kernel.py). With ``physics="native"`` a step is one C call. Python keeps
what needs MuJoCo or a world's generator: the contact check of the shapes of the few
worlds the kernel flags as near, the resets, late-command and observation-noise draws,
the observation delay lines. World i reproduces
:class:`~cf_overtake.envs.cf_overtake_env.CfOvertakeEnv` seeded with ``seed + i`` and
given the same actions (tests/test_vector_env.py: <= 1e-9). The batched env needs a C
compiler (it is built at first use, as the native physics).

Everything the single env takes is accepted here with the same meaning (scenarios,
jitter, domain randomisation, motor lag, action / observation delay, observation
noise, downwash, both control modes, success and penalty settings). Per world and only
at its reset, Python draws the scenario (:func:`~cf_overtake.envs.scenarios.make_scenario`)
and the randomised parameters from that world's generator, as the single env does;
observation noise, when enabled, is drawn per world and step from the same generator.
A world whose state stops being finite (only the native physics lets it; MuJoCo resets
such a world itself) ends at once as out of bounds, with finite rewards and
observation (cf_env.c).

Autoreset follows Gymnasium: ``autoreset_mode="NextStep"`` (default; the step after a
world ends returns its reset observation, reward 0) or ``"SameStep"`` (the reset
observation at once, the last one in ``info["final_obs"]``, its info in
``info["final_info"]``). Episodes are truncated at ``max_episode_steps``. Every info
entry is a fresh array, with its ``"_key"`` mask (all worlds).
"""

from __future__ import annotations

import copy
import math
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
from cf_overtake.envs.attitude_native import install_callback
from cf_overtake.envs.cf_overtake_env import CfOvertakeEnv
from cf_overtake.envs.core_episode import apply_conditions, check_reset_options, episode_scenario
from cf_overtake.envs.downwash import DownwashModel
from cf_overtake.envs.events import EventDetector
from cf_overtake.envs.native import NativeBatch, PhysicsBackend
from cf_overtake.envs.native.env_step import BadActionsError, EnvKernel, Phase
from cf_overtake.envs.native.step_layout import FLAG_ROWS, INFO_COLUMNS, NEAR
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
_FLOOR_BAND_M = 1e-9
"""Heights of the ego cylinder's lowest point (m) within which MuJoCo's check, not the
kernel's plane-cylinder distance, decides a floor contact (they agree to ~1e-16 m)."""
_INFO_FLAGS = ("is_success", "collision", "out_of_bounds", "floor_contact")
_INFO_ROWS = tuple(
    (key, start if width == 1 else slice(start, start + width), width > 1)
    for key, (start, width) in INFO_COLUMNS.items()
)
_EGO, _OBSTACLE_POS, _OBSTACLE_VEL = (
    slice(INFO_COLUMNS[key][0], sum(INFO_COLUMNS[key]))
    for key in ("ego_state", "obstacle_pos", "obstacle_vel")
)
_FLAG_INFO = tuple((key, FLAG_ROWS[key]) for key in _INFO_FLAGS)
_TERMINATED, _TRUNCATED = FLAG_ROWS["terminated"], FLAG_ROWS["truncated"]
_COLLISION, _FLOOR = FLAG_ROWS["collision"], FLAG_ROWS["floor_contact"]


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


def _floor_test(model: Any, ids: scene.SceneIds) -> dict[str, float]:
    """The ego's collision cylinder for the kernel's floor test, and the band (m) of
    its lowest point's height where MuJoCo's check decides; with another scene (not
    a cylinder at the body's origin over a plane at z = 0), MuJoCo decides always."""
    g, floor = ids.ego_geom, ids.floor_geom
    radius, half_height = (float(x) for x in model.geom_size[g][0:2])
    identity = (1.0, 0.0, 0.0, 0.0)
    simple = (
        model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CYLINDER
        and model.geom_type[floor] == mujoco.mjtGeom.mjGEOM_PLANE
        and model.geom_bodyid[floor] == 0
        and not model.geom_pos[[g, floor]].any()
        and np.array_equal(model.geom_quat[g], identity)
        and np.array_equal(model.geom_quat[floor], identity)
        and model.geom_margin[[g, floor]].sum() == 0.0
    )
    band = _FLOOR_BAND_M if simple else math.inf
    return {"ego_radius": radius, "ego_half_height": half_height, "floor_band": band}


class CfOvertakeVectorEnv(VectorEnv):
    """``num_envs`` CfOvertake-v0 worlds in one batched simulation.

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
        self._observation_delay_steps = int(k["observation_delay_steps"])
        self._ideal_sensing = not self._noisy and self._observation_delay_steps == 0

        model = t.model
        ids = scene.SceneIds.of(model)
        self._ids = ids
        n = self.num_envs
        self._batch = b = self._make_batch(model, num_threads)
        self._qpos, self._act, self._mocap = b.bind("qpos"), b.bind("act"), b.bind("mocap_pos")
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
        self._scratch_qpos, self._scratch_mocap = self._scratch.qpos, self._scratch.mocap_pos
        hold_steps = max(1, round(k["success_hold_s"] / self.control_dt_s))
        self._events = EventDetector(
            model, self._scratch, ids, self.params,
            k["success_radius_m"], k["success_speed_mps"], hold_steps,
        )  # fmt: skip
        if not self._rotor_mode:
            controller = AttitudeController(self.params, k["firmware"], t.physics_dt_s)
            self._userdata_row = controller_userdata(controller, model, ids.ego_body)
        self._hover_act = scene.rotor_ctrl(np.full(4, self._hover_rpm), self.params)
        self._kernel = self._make_kernel(k, hold_steps)
        self._phase = Phase.ALL if self.physics is PhysicsBackend.NATIVE else Phase.BEFORE
        self._action_head = 0

        # per-world episode state besides the kernel's
        self._rngs: list[np.random.Generator] = [seeding.np_random(None)[0] for _ in range(n)]
        self._scenarios: list[Scenario] = [t.scenario] * n
        self._conditions: list[EpisodeConditions] = [t.conditions] * n
        # what every reset draws when nothing is randomised: nothing (one shared copy)
        self._fixed_conditions = (
            None
            if self._randomization.active or self._delay_range is not None
            else draw_conditions(self.params, self._randomization, None, self._action_delay_steps,
                                 np.random.default_rng(0))
        )  # fmt: skip
        self._observation_delay: list[DelayLine[tuple[Any, ...]]] = [
            DelayLine(self._observation_delay_steps) for _ in range(n)
        ]
        self._no_world = np.zeros(n, dtype=bool)  # never written: the "no world" mask
        self._needs_reset, self._restarts = self._no_world, 0
        self._has_reset = False  # step() before the first reset() is refused, as gym.make's
        keys = (*(key for key in INFO_COLUMNS if key != "reward"), *_INFO_FLAGS)
        self._masks = {f"_{key}": np.ones(n, dtype=bool) for key in keys}
        self._reset_worlds(np.arange(n), {})

    def _make_batch(self, model: Any, num_threads: int | None) -> Any:
        """The worlds' batched physics of :attr:`physics` (its threads: one per CPU, at
        most one per world, unless ``num_threads``)."""
        n = self.num_envs
        threads = int(num_threads if num_threads is not None else min(n, os.cpu_count() or 1))
        match self.physics:
            case PhysicsBackend.MUJOCO:
                Batch = _batch_class()
                if not self._rotor_mode:
                    install_callback()  # the batch runs the compiled PID; no fallback
                return Batch(model, n, threads)
            case PhysicsBackend.NATIVE:  # the same rows and PID, integrated in C
                return NativeBatch(model, n, threads, control=self.control)
            case other:  # pragma: no cover - coerce() admits only the above
                raise ValueError(f"unknown physics backend {other!r}")

    def _make_kernel(self, k: Mapping[str, Any], hold_steps: int) -> EnvKernel:
        """The compiled env step over this batch's state rows (``k``: the template's
        validated arguments)."""
        ids, p, b = self._ids, self.params, self._batch
        has_sag = self._randomization.battery_sag > 0
        ring = 1 + (
            self._delay_range.high if self._delay_range is not None else self._action_delay_steps
        )
        a0 = ids.actuators[0]
        settings = {
            "control_dt": self.control_dt_s, "rpm_max": p.rpm_max, "hover_rpm": self._hover_rpm,
            "thrust_max_n": p.thrust_max_n, "max_tilt": MAX_TILT_RAD,
            "max_yaw_rate": MAX_YAW_RATE_RADPS, "safety_radius": p.safety_radius_m,
            "bound": p.position_bound_m, "contact_check": ids.contact_check_distance_m,
            "floor_check": ids.floor_check_height_m, **_floor_test(self._template.model, ids),
            "success_radius": k["success_radius_m"],
            "success_speed": k["success_speed_mps"], "success_bonus": k["success_bonus"],
            "collision_penalty": k["collision_penalty"], "crash_penalty": k["crash_penalty"],
            "action_tolerance": _ACTION_TOLERANCE, "hold_steps": hold_steps,
            "terminate_on_success": k["terminate_on_success"],
            "max_episode_steps": self.max_episode_steps, "has_sag": has_sag,
        }  # fmt: skip
        views = {
            "qpos": self._qpos,
            "qvel": b.bind("qvel"),
            "ctrl": b.bind("ctrl"),
            "userdata": None if self._rotor_mode else self._userdata,
            "gain": self._randomised["actuator_gainprm"][:, a0 : a0 + 4, 0] if has_sag else None,
            "obstacle_mocap": self._mocap[:, ids.obstacle_mocap],
        }
        simulator = b.simulator if isinstance(b, NativeBatch) else None
        n = self.num_envs
        return EnvKernel(n, self.control, self.n_substeps, ring, settings, views, simulator)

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
            observation (Gymnasium's sync vector env would return their last one); their
            info describes their current state.
        """
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        n = self.num_envs
        worlds = np.arange(n) if mask is None else np.flatnonzero(mask)
        if seed is not None:
            seeds = (
                [seed + i for i in range(n)] if isinstance(seed, int | np.integer) else list(seed)
            )
            if len(seeds) != n:
                raise ValueError(f"seed must be an int or {n} seeds, got {seed!r}")
            for i in worlds:
                self._rngs[i] = seeding.np_random(seeds[i])[0]
        check_reset_options(options)
        self._reset_worlds(worlds, options)
        others = np.setdiff1d(np.arange(n), worlds)
        if len(others):  # their info as a reset reports it: their state, no events
            self._kernel.observe(others)
        obs, _, _, _, info = self._outputs()
        obs[others] = 0.0
        for key in INFO_COLUMNS:  # a reset reports no reward terms
            if key.startswith("reward_"):
                del info[key], info[f"_{key}"]
        self._needs_reset, self._restarts = self._no_world, 0
        self._has_reset = True
        return obs, info

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Step every world by one control period under ``actions`` (N, 4).

        :raises gymnasium.error.ResetNeeded: before the first :meth:`reset`.
        """
        if not self._has_reset:
            raise gym.error.ResetNeeded("call reset() before step() (as with gym.make's envs)")
        kernel = self._kernel
        a = np.asarray(actions)
        if a.shape != kernel.actions.shape:
            self._check_actions(actions)  # raises, naming the shape
        kernel.actions[...] = a
        # NextStep: the worlds that ended last step start afresh in this one
        restarting = self._needs_reset if self._restarts else None
        if self._jitter_prob:  # the draws come after the check, as the single env's
            self._check_actions(actions)
            self._draw_late_commands(restarting)
        if self._downwash is not None:  # the single env's force, held over the substeps
            ids = self._ids
            down = self._downwash.force_n(self._qpos[:, 0:3], self._mocap[:, ids.obstacle_mocap])
            self._xfrc[:, ids.ego_body, 2] = -down
        try:
            ended, near = kernel.step(self._action_head, self._phase)
        except BadActionsError:
            self._check_actions(actions)  # raises, naming the world and the reason
            raise
        self._action_head = (self._action_head + 1) % kernel.ring.shape[0]
        if self._phase is Phase.BEFORE:  # MuJoCo's batch between the kernel's halves
            self._batch.step(nstep=self.n_substeps)
            ended, near = kernel.step(self._action_head, Phase.AFTER)
        if near:
            ended += self._check_contacts()
        if not self._ideal_sensing:
            self._observe_measured(restarting)
        if restarting is not None:
            self._reset_worlds(np.flatnonzero(restarting), {})
        obs, reward, terminated, truncated, info = self._outputs()
        done = terminated | truncated if ended else self._no_world
        if self.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP:
            self._needs_reset = done
            self._restarts = int(np.count_nonzero(done)) if ended else 0
        elif ended and done.any():  # SameStep: reset now, the last observation in the info
            ids = np.flatnonzero(done)
            info["final_obs"] = obs.copy()
            info["_final_obs"] = done
            info["final_info"] = {k: v.copy() for k, v in info.items() if k[0] != "_"}
            info["_final_info"] = done
            self._reset_worlds(ids, {})
            obs[ids] = kernel.obs[ids]
        return obs, reward, terminated, truncated, info

    def close_extras(self, **kwargs: Any) -> None:
        self._template.close()

    # ------------------------------------------------------------------ outputs
    def _outputs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Fresh copies of the kernel's outputs, as a step returns them."""
        kernel = self._kernel
        obs, values, flags = kernel.obs.copy(), kernel.info.copy(), kernel.flags.copy()
        info = {key: values[row].T if wide else values[row] for key, row, wide in _INFO_ROWS}
        reward = info.pop("reward")
        for key, row in _FLAG_INFO:
            info[key] = flags[row]
        info.update(self._masks)
        return obs, reward, flags[_TERMINATED], flags[_TRUNCATED], info

    # ------------------------------------------------------------------ reset
    def _reset_worlds(self, worlds: np.ndarray, options: Mapping[str, Any]) -> None:
        """Reset the worlds ``worlds`` as the single env's reset does; their rows of the
        kernel's outputs become what the reset reports."""
        if len(worlds) == 0:
            return
        ids, kernel = self._ids, self._kernel
        # mj_resetData of each world: its state row back to the model's defaults (a copy
        # is ~100x cheaper than Batch.reset on a few worlds)
        self._state[worlds] = self._default_state
        scenarios = []
        for i in worlds.tolist():
            rng = self._rngs[i]
            scenario = episode_scenario(
                options, self._scenario_spec, self._jitter_m, rng, self.params.safety_radius_m
            )
            if type(scenario).obstacle_state is not Scenario.obstacle_state:
                raise TypeError("the batched env computes the obstacle path of Scenario only")
            self._scenarios[i] = scenario
            scenarios.append(scenario)
            conditions = self._fixed_conditions or draw_conditions(
                self.params, self._randomization, self._delay_range, self._action_delay_steps, rng
            )
            self._conditions[i] = conditions
            if self._randomised:
                self._apply_conditions(i, conditions)
        kernel.target[worlds] = [s.target_m for s in scenarios]
        kernel.obstacle_start[worlds] = [s.obstacle_start_m for s in scenarios]
        kernel.obstacle_velocity[worlds] = [s.obstacle_velocity_mps for s in scenarios]
        kernel.obstacle_duration[worlds] = [s.obstacle_duration_s for s in scenarios]
        kernel.delay[worlds] = [self._conditions[i].action_delay_steps for i in worlds]
        self._qpos[worlds, 0:3] = [s.start_m for s in scenarios]
        self._qpos[worlds, 3:7] = (1.0, 0.0, 0.0, 0.0)
        if self._act.shape[1]:
            self._act[worlds] = self._hover_act
        if not self._rotor_mode:
            self._write_attitude_rows(worlds)
        self._mocap[worlds, ids.target_mocap] = kernel.target[worlds]
        kernel.steps[worlds] = 0
        kernel.hold[worlds] = 0
        kernel.prev_action[worlds] = self._hover_action
        kernel.applied[worlds] = self._hover_action
        kernel.ring[:, worlds] = self._hover_action
        kernel.observe(worlds)  # the obstacle at time 0 into its mocap; the start's rows
        if not self._ideal_sensing:
            state, pos, vel = self._true_state()
            for i in worlds:
                self._observation_delay[i].reset(self._measure(int(i), state, pos, vel))
            kernel.obs[worlds] = self._observe(state, pos, vel, worlds)[worlds]

    def _apply_conditions(self, i: int, conditions: EpisodeConditions) -> None:
        """World i's drawn drone into its per-world model fields and rotor gains."""
        ids, model = self._ids, self._scratch_model
        apply_conditions(model, ids, conditions, self._scratch, self._randomization.varies_rotors)
        for name, values in self._randomised.items():
            values[i] = getattr(model, name)
        self._kernel.gain0[i] = model.actuator_gainprm[ids.actuators, 0]
        self._kernel.sag_per_s[i] = conditions.battery_sag_per_s

    def _write_attitude_rows(self, worlds: np.ndarray) -> None:
        """The onboard loop's rows of the worlds ``worlds`` (gains scaled as drawn)."""
        row = self._userdata_row
        scales = [self._conditions[i].attitude_gain_scale for i in worlds]
        if all(k == 1.0 for k in scales):
            self._userdata[worlds, : row.size] = row
            return
        for i, k in zip(worlds, scales, strict=True):
            self._userdata[i, : row.size] = row if k == 1.0 else scaled_gain_userdata(row, k)

    # ------------------------------------------------------------------ step parts
    def _check_actions(self, actions: np.ndarray) -> None:
        """Raise ValueError naming what is wrong with ``actions`` (shape, values)."""
        a = np.array(actions, dtype=np.float64)
        if a.shape != (self.num_envs, 4):
            raise ValueError(f"actions must have shape ({self.num_envs}, 4), got {a.shape}")
        if not np.isfinite(a).all():
            raise ValueError("actions contain NaN or inf; actions must be finite in [-1, 1]")
        if np.abs(a).max() > _ACTION_TOLERANCE:
            bad = int(np.flatnonzero(np.abs(a).max(axis=1) > _ACTION_TOLERANCE)[0])
            raise ValueError(
                f"action {a[bad]!r} of world {bad} is outside the action space "
                "Box(-1, 1, (4,)); clip or rescale it"
            )

    def _draw_late_commands(self, restarting: np.ndarray | None) -> None:
        """Each world's late-command draw, as the single env's (none for the worlds
        ``restarting`` now): a late world keeps the command it has."""
        late = self._kernel.late
        late[:] = 0
        worlds = range(self.num_envs) if restarting is None else np.flatnonzero(~restarting)
        for i in worlds:
            if self._rngs[i].random() < self._jitter_prob:
                late[i] = 1
        self._kernel.set_late(True)

    def _check_contacts(self) -> int:
        """MuJoCo's shape checks of the worlds the kernel flagged near, as
        :meth:`EventDetector.detect` does them; return how many of them now end."""
        kernel, events = self._kernel, self._events
        flags, ended = kernel.flags, 0
        for i in np.flatnonzero(kernel.near).tolist():
            bits = int(kernel.near[i])
            self._scratch_qpos[:] = self._qpos[i]
            self._scratch_mocap[:] = self._mocap[i]
            touched = False
            if bits & NEAR["obstacle"] and events.touches_obstacle():
                flags[_COLLISION, i] = touched = True
            if bits & NEAR["floor"] and events.touches_floor():
                flags[_FLOOR, i] = touched = True
            if touched:
                kernel.finish(i)
                ended += 1
        return ended

    # ------------------------------------------------------------------ sensing
    def _true_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The true ego states, obstacle positions and velocities of the kernel's last
        call (views: (N, 13), (N, 3), (N, 3))."""
        values = self._kernel.info
        return values[_EGO].T, values[_OBSTACLE_POS].T, values[_OBSTACLE_VEL].T

    def _observe_measured(self, restarting: np.ndarray | None) -> None:
        """The kernel's observations replaced by the measured ones (noise, delay lines;
        worlds restarting now draw no noise before their reset's draws)."""
        worlds = np.arange(self.num_envs) if restarting is None else np.flatnonzero(~restarting)
        self._kernel.obs[:] = self._observe(*self._true_state(), worlds)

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
        """:func:`build_observation` of the measured states, those of ``worlds`` drawn
        and pushed through their delay lines now (the others' true)."""
        state, obstacle_pos, obstacle_vel = state.copy(), obstacle_pos.copy(), obstacle_vel.copy()
        for i in worlds:
            measured = self._measure(int(i), state, obstacle_pos, obstacle_vel)
            ego, pos, vel = self._observation_delay[i].push(measured)
            state[i], obstacle_pos[i], obstacle_vel[i] = ego, pos, vel
        k = self._kernel
        return build_observation(state, k.target, obstacle_pos, obstacle_vel, k.prev_action)
