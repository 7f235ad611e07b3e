"""CfOvertake-v0: a Crazyflie 2.1 in MuJoCo flies to a target past another drone."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from cf_overtake.envs import model as scene
from cf_overtake.envs.actions import (
    AttitudeCommand,
    ControlMode,
    action_to_attitude,
    attitude_to_action,
    check_action,
    rpm_to_action,
)
from cf_overtake.envs.attitude_controller import AttitudeController, AttitudeLoop
from cf_overtake.envs.attitude_native import USERDATA_SIZE
from cf_overtake.envs.core import ego_state
from cf_overtake.envs.core_episode import apply_conditions, episode_scenario, step_info
from cf_overtake.envs.decorations import Decorations
from cf_overtake.envs.downwash import DownwashModel
from cf_overtake.envs.events import EventDetector, Events, distances
from cf_overtake.envs.observation import OBS_HIGH, OBS_LOW, build_observation
from cf_overtake.envs.realism import (
    DEFAULT_MOTOR_TIME_CONSTANT_S,
    DelayLine,
    DelayRange,
    DomainRandomization,
    EpisodeConditions,
    ObservationNoise,
    check_probability,
    draw_conditions,
)
from cf_overtake.envs.rendering import SceneView, camera_name
from cf_overtake.envs.rewards import RewardConfig, reward_terms
from cf_overtake.envs.scenarios import Scenario
from cf_overtake.params import DEFAULT_FIRMWARE, DEFAULT_PARAMS, CrazyflieParams, FirmwareParams

__all__ = ["CfOvertakeEnv"]

mujoco = scene.mujoco  # imported by the model module, after MUJOCO_GL is defaulted


class CfOvertakeEnv(gym.Env[np.ndarray, np.ndarray]):
    r"""
    ## Description
    A Crazyflie 2.1 (the model of "Optimal drone overtaking using Model Predictive
    Control", Table I, with its typos corrected: docs/model.md) starts hovering and must
    reach a target while another Crazyflie flies in its way. The ego drone is a MuJoCo
    free body with four rotor actuators, each giving thrust Ct Omega^2 along body z at
    its rotor and the reaction torque ±Cd Omega^2 (M1 front-right, M2 back-right, M3
    back-left, M4 front-left; M1 and M3 counter-clockwise), and no other aerodynamics:
    the same physics as :mod:`cf_overtake.dynamics`, to which a test pins it. The other
    drone is moved kinematically along the scenario's path.

    Physics run at 500 Hz and the agent acts at 50 Hz by default.

    ## Action Space
    `Box(-1, 1, (4,), float32)`. With `control="rotor_speeds"` (default):

    | Num | Action               | Min | Max | Map                              | Unit |
    |-----|----------------------|-----|-----|----------------------------------|------|
    | 0   | rotor M1 speed       | -1  | 1   | Omega_1 = (a_0 + 1) / 2 * 22000  | RPM  |
    | 1   | rotor M2 speed       | -1  | 1   | Omega_2 = (a_1 + 1) / 2 * 22000  | RPM  |
    | 2   | rotor M3 speed       | -1  | 1   | Omega_3 = (a_2 + 1) / 2 * 22000  | RPM  |
    | 3   | rotor M4 speed       | -1  | 1   | Omega_4 = (a_3 + 1) / 2 * 22000  | RPM  |

    With `control="attitude"` the command set of the drone's `send_setpoint`, tracked by
    an onboard-like cascaded attitude / rate PID with the Crazyflie's gains and power
    distribution at the physics rate (:mod:`cf_overtake.envs.attitude_controller`):

    | Num | Action               | Min | Max | Map                               | Unit  |
    |-----|----------------------|-----|-----|-----------------------------------|-------|
    | 0   | roll setpoint        | -1  | 1   | a_0 * 30 deg                      | rad   |
    | 1   | pitch setpoint       | -1  | 1   | a_1 * 30 deg                      | rad   |
    | 2   | yaw-rate setpoint    | -1  | 1   | a_2 * 200 deg/s                   | rad/s |
    | 3   | collective thrust    | -1  | 1   | (a_3 + 1) / 2 * 4 Ct U_max^2      | N     |

    Roll and pitch are Z-Y-X Euler angles, positive by the right-hand rule about body x
    (forward) and y (left). Actions outside the space or not finite raise `ValueError`.

    ## Observation Space
    `Box(low, high, (26,), float32)`, built by
    :func:`cf_overtake.envs.observation.build_observation` (the hardware wrapper uses the
    same function). Values beyond the bounds are clipped.

    | Num   | Observation                                    | Min  | Max | Unit  |
    |-------|------------------------------------------------|------|-----|-------|
    | 0-2   | ego position p (world)                         | -2   | 2   | m     |
    | 3-5   | target minus ego position (world)              | -4   | 4   | m     |
    | 6-9   | ego quaternion (qw, qx, qy, qz), qw >= 0       | -1   | 1   | -     |
    | 10-12 | ego velocity, body frame                       | -20  | 20  | m/s   |
    | 13-15 | ego body rates                                 | -100 | 100 | rad/s |
    | 16-18 | obstacle position minus ego position (world)   | -4   | 4   | m     |
    | 19-21 | obstacle velocity minus ego velocity (world)   | -25  | 25  | m/s   |
    | 22-25 | previous action                                | -1   | 1   | -     |

    The ego and obstacle states may be delayed (`observation_delay_steps`) and noisy
    (`obs_noise_std`); the previous action is always the one the agent sent last.
    `info` carries the truth: `ego_state` (13: p, q, body v, omega), `obstacle_pos`,
    `obstacle_vel` (world), `target_pos`, `separation_m` (centre to centre),
    `distance_to_target_m`, `rotor_rpm` (mean applied this step), `time_s`, `is_success`,
    `collision`, `out_of_bounds`, `floor_contact`, and the reward terms.

    ## Rewards
    The negative of the report's stage cost (1) with its Q and R (R per kRPM^2),
    divided by 245 (the position cost at the seed start), plus events
    (:mod:`cf_overtake.envs.rewards`):
    *reward = reward_position + reward_attitude + reward_velocity + reward_rate +
    reward_control + reward_success + reward_collision + reward_crash*,
    every term in `info`. `reward_success` = +`success_bonus` when the success hold
    completes; `reward_collision` = -`collision_penalty`; `reward_crash` =
    -`crash_penalty` on leaving the bounds or touching the floor.

    ## Starting State
    Hovering level and at rest at the scenario's start (jittered by up to
    `start_jitter_m` per axis), rotors at the nominal hover speed (and the previous
    action, the delay buffers and, with lag, the motor states with them). Scenarios
    (:mod:`cf_overtake.envs.scenarios`): `"seed"` (the report's), `"overtake"`,
    `"crossing"`, `"random"`; `reset(options=...)` may set `scenario` (a name or a
    `Scenario`), `jitter_m`, `start_m`, `target_m`, `obstacle_start_m`,
    `obstacle_velocity_mps` and `obstacle_duration_s`. With `randomize`, mass, inertia,
    Ct and Cd (`env.unwrapped.physical_params`), each motor's strength, the onboard PID's
    gains and the battery sag are drawn anew at every reset, and with
    `action_delay_range_steps` the action delay; `env.unwrapped.conditions`
    (:class:`~cf_overtake.envs.realism.EpisodeConditions`) holds what was drawn.
    Every option is off by default: the report's physics.

    ## Episode End
    ### Termination
    1. Collision: centre distance to the other drone < 3d = `params.safety_radius_m`
       (0.138 m), or the drones' collision shapes touch (flat cylinders of radius
       d + propeller radius = 0.0685 m, so they touch only inside 3d).
    2. Leaving the position bounds: |p_i| > 1.5 m for any axis.
    3. Touching the floor (the collision cylinder meets the floor plane, or z <= 0).
    4. Success (if `terminate_on_success`): within `success_radius_m` (5 cm) of the
       target at a speed below `success_speed_mps` (0.05 m/s) for `success_hold_s`
       (0.2 s) in a row; `info["is_success"]` is True on that step.

    Contacts are detected at the control rate and end the episode; they are not
    simulated (no bounce).

    ### Truncation
    By the TimeLimit of the registration: 500 steps (10 s at 50 Hz).

    ## Arguments
    | Parameter                 | Type                | Default            | Description           |
    |---------------------------|---------------------|--------------------|-----------------------|
    | `scenario`                | str, Scenario       | `"seed"`           | scenario name or      |
    |                           |                     |                    | geometry              |
    | `control`                 | str                 | `"rotor_speeds"`   | or `"attitude"`       |
    | `physics_dt_s`            | float               | `0.002`            | MuJoCo step (s)       |
    | `control_dt_s`            | float               | `0.02`             | env step tau_s (s), a |
    |                           |                     |                    | whole multiple of     |
    |                           |                     |                    | `physics_dt_s`        |
    | `motor_time_constant_s`   | float               | `0.0`              | first-order rotor lag |
    |                           |                     |                    | (s)                   |
    | `action_delay_steps`      | int                 | `0`                | tau_t, in control     |
    |                           |                     |                    | steps (the nominal    |
    |                           |                     |                    | delay policies plan   |
    |                           |                     |                    | for)                  |
    | `action_delay_range_steps`| (int, int) or dict  | `None`             | (low, high): the      |
    |                           |                     |                    | episode's delay drawn |
    |                           |                     |                    | from low..high steps  |
    | `action_jitter_prob`      | float               | `0.0`              | per step, probability |
    |                           |                     |                    | the command is late   |
    |                           |                     |                    | (the last one held)   |
    | `observation_delay_steps` | int                 | `0`                | tau_r, in control     |
    |                           |                     |                    | steps                 |
    | `obs_noise_std`           | float, dict or      | `0.0`              | noise std (m, rad,    |
    |                           | ObservationNoise    |                    | m/s, rad/s), per      |
    |                           |                     |                    | component by name     |
    | `randomize`               | dict or             | `None`             | fractions of `mass`,  |
    |                           | DomainRandomization |                    | `inertia`, `ct`, `cd`,|
    |                           |                     |                    | `motor` (per rotor),  |
    |                           |                     |                    | `attitude_gains`,     |
    |                           |                     |                    | `battery_sag`         |
    | `start_jitter_m`          | float               | `0.0`              | start jitter per axis |
    |                           |                     |                    | (m)                   |
    | `downwash`                | bool, dict or       | `None`             | the other drone's     |
    |                           | DownwashModel       |                    | downwash on the ego   |
    |                           |                     |                    | below it (True: the   |
    |                           |                     |                    | fitted model, docs/   |
    |                           |                     |                    | downwash.md)          |
    | `params`                  | CrazyflieParams     | `DEFAULT_PARAMS`   | the nominal drone     |
    | `firmware`                | FirmwareParams      | `DEFAULT_FIRMWARE` | PID gains, motor      |
    |                           |                     |                    | thrust                |
    | `success_radius_m`        | float               | `0.05`             | success distance (m)  |
    | `success_speed_mps`       | float               | `0.05`             | success speed (m/s)   |
    | `success_hold_s`          | float               | `0.2`              | how long both must    |
    |                           |                     |                    | hold (s)              |
    | `terminate_on_success`    | bool                | `True`             | end the episode on    |
    |                           |                     |                    | success               |
    | `success_bonus`           | float               | `100.0`            | see Rewards           |
    | `collision_penalty`       | float               | `100.0`            | see Rewards           |
    | `crash_penalty`           | float               | `100.0`            | see Rewards           |
    | `render_mode`             | str or None         | `None`             | `"rgb_array"`,        |
    |                           |                     |                    | `"human"` or None     |
    | `width`, `height`         | int                 | `640`, `480`       | frame size (pixels)   |
    | `camera`                  | str                 | `"chase"`          | `"chase"`, `"wide"`,  |
    |                           |                     |                    | `"overview"`          |
    | `decorations`             | bool or Decorations | `False`            | trail, target, plan   |
    |                           |                     |                    | (`env.view`), text    |

    `env.unwrapped.scenario` and `env.unwrapped.time_s` expose the current scenario and
    time, so a privileged planner can predict the other drone's true motion.

    ## Version History
    * v0: initial version.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 50}

    def __init__(
        self,
        scenario: str | Scenario = "seed",
        control: str | ControlMode = ControlMode.ROTOR_SPEEDS,
        physics_dt_s: float = 0.002,
        control_dt_s: float = 0.02,
        motor_time_constant_s: float = DEFAULT_MOTOR_TIME_CONSTANT_S,
        action_delay_steps: int = 0,
        action_delay_range_steps: tuple[int, int] | Mapping[str, int] | None = None,
        action_jitter_prob: float = 0.0,
        observation_delay_steps: int = 0,
        obs_noise_std: float | Mapping[str, float] | ObservationNoise = 0.0,
        randomize: DomainRandomization | Mapping[str, float] | None = None,
        start_jitter_m: float = 0.0,
        downwash: bool | Mapping[str, float] | DownwashModel | None = None,
        params: CrazyflieParams = DEFAULT_PARAMS,
        firmware: FirmwareParams = DEFAULT_FIRMWARE,
        success_radius_m: float = 0.05,
        success_speed_mps: float = 0.05,
        success_hold_s: float = 0.2,
        terminate_on_success: bool = True,
        success_bonus: float = 100.0,
        collision_penalty: float = 100.0,
        crash_penalty: float = 100.0,
        render_mode: str | None = None,
        width: int = 640,
        height: int = 480,
        camera: str = "chase",
        decorations: bool | Decorations = False,
    ) -> None:
        self._config: dict[str, Any] = {
            "scenario": scenario,
            "control": _control_mode(control).value,
            "physics_dt_s": physics_dt_s,
            "control_dt_s": control_dt_s,
            "motor_time_constant_s": motor_time_constant_s,
            "action_delay_steps": action_delay_steps,
            "action_delay_range_steps": action_delay_range_steps,
            "action_jitter_prob": action_jitter_prob,
            "observation_delay_steps": observation_delay_steps,
            "obs_noise_std": obs_noise_std,
            "randomize": randomize,
            "start_jitter_m": start_jitter_m,
            "downwash": downwash,
            "params": params,
            "firmware": firmware,
            "success_radius_m": success_radius_m,
            "success_speed_mps": success_speed_mps,
            "success_hold_s": success_hold_s,
            "terminate_on_success": terminate_on_success,
            "success_bonus": success_bonus,
            "collision_penalty": collision_penalty,
            "crash_penalty": crash_penalty,
        }
        if not isinstance(params, CrazyflieParams):
            raise ValueError(
                f"params must be a cf_overtake.params.CrazyflieParams (e.g. "
                f"DEFAULT_PARAMS.scaled(mass_kg=1.1)), got {params!r}"
            )
        if not isinstance(firmware, FirmwareParams):
            raise ValueError(
                f"firmware must be a cf_overtake.params.FirmwareParams (e.g. DEFAULT_FIRMWARE), "
                f"got {firmware!r}"
            )
        self.control = _control_mode(control)
        self._rotor_mode = self.control is ControlMode.ROTOR_SPEEDS
        self.params = params
        self.n_substeps = _substeps(physics_dt_s, control_dt_s)
        self.physics_dt_s, self.control_dt_s = float(physics_dt_s), float(control_dt_s)
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(
                f"render_mode {render_mode!r} not supported; use None, 'rgb_array' "
                "(offscreen) or 'human' (a window)"
            )
        if not (int(width) > 0 and int(height) > 0):
            raise ValueError(f"width and height must be positive pixels, got {width}x{height}")
        self.render_mode, self.width, self.height = render_mode, int(width), int(height)
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.control_dt_s)}
        for name, value in (
            ("start_jitter_m", start_jitter_m),
            ("success_radius_m", success_radius_m),
            ("success_speed_mps", success_speed_mps),
            ("success_hold_s", success_hold_s),
        ):
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if not isinstance(terminate_on_success, bool | np.bool_):
            raise ValueError(
                f"terminate_on_success must be True or False, got {terminate_on_success!r}"
            )
        self.terminate_on_success = bool(terminate_on_success)
        self._reward_config = RewardConfig(success_bonus, collision_penalty, crash_penalty)

        self._scenario_spec = scenario
        self._start_jitter_m = float(start_jitter_m)
        # the scenario before the first reset (whose draw checks that it can be flown)
        self._scenario = episode_scenario(
            {}, scenario, self._start_jitter_m, np.random.default_rng(0), None
        )
        self._randomization = DomainRandomization.coerce(randomize)
        self._noise = ObservationNoise.coerce(obs_noise_std)
        self._noisy = self._noise.active
        self._action_delay: DelayLine[np.ndarray] = DelayLine(
            action_delay_steps, "action_delay_steps"
        )
        self._nominal_delay_steps = self._action_delay.steps
        self._delay_range = DelayRange.coerce(action_delay_range_steps)
        self._jitter_prob = check_probability("action_jitter_prob", action_jitter_prob)
        self._observation_delay: DelayLine[tuple[Any, ...]] = DelayLine(
            observation_delay_steps, "observation_delay_steps"
        )
        self._ideal_sensing = not self._noisy and self._observation_delay.steps == 0
        self._downwash = DownwashModel.coerce(downwash)

        self._model, self._ids = scene.load_scene(
            params,
            physics_dt_s,
            motor_time_constant_s,
            (self.width, self.height),
            nuserdata=0 if self._rotor_mode else USERDATA_SIZE,  # the compiled PID's state
        )
        self._data = mujoco.MjData(self._model)
        # Views into MjData's buffers, fetched once (each attribute access builds a new view).
        self._qpos, self._qvel, self._ctrl = self._data.qpos, self._data.qvel, self._data.ctrl
        self._obstacle_mocap_pos = self._data.mocap_pos[self._ids.obstacle_mocap]
        self._ego_xfrc = self._data.xfrc_applied[self._ids.ego_body]
        self._events = EventDetector(
            self._model,
            self._data,
            self._ids,
            params,
            success_radius_m,
            success_speed_mps,
            max(1, round(success_hold_s / self.control_dt_s)),
        )
        self._controller = AttitudeLoop(
            AttitudeController(params, firmware, self.physics_dt_s),
            self._model,
            self._data,
            self._ids.ego_body,
            compiled=False if self._rotor_mode else None,
        )
        self._physical_params = params
        self._conditions = EpisodeConditions(
            params, action_delay_steps=self._nominal_delay_steps, nominal_params=params
        )
        self._hover_rpm = params.hover_rpm
        if self.control is ControlMode.ROTOR_SPEEDS:
            hover_action = rpm_to_action(np.full(4, self._hover_rpm), params)
        else:
            hover = AttitudeCommand(0.0, 0.0, 0.0, params.weight_n)
            hover_action = attitude_to_action(hover, params)
        self._hover_action = hover_action.astype(np.float64)
        self._camera, self._decorations = camera_name(camera), Decorations.coerce(decorations)
        self._view: SceneView | None = None

        self.action_space = spaces.Box(-1.0, 1.0, (4,), dtype=np.float32)
        self.observation_space = spaces.Box(OBS_LOW, OBS_HIGH, dtype=np.float32)
        self._steps = 0
        self._target = np.array(self._scenario.target_m)
        self._target_list = self._target.tolist()
        self._prev_action = self._hover_action
        self._applied_action = self._hover_action

    # ------------------------------------------------------------------ properties
    @property
    def config(self) -> dict[str, Any]:
        """The keyword arguments this env was built with (rendering options excepted):
        ``CfOvertakeEnv(**env.config)`` builds the same task, and
        ``load_policy("mpc", env)`` reads its control mode, period and delays here."""
        return dict(self._config)

    @property
    def scenario(self) -> Scenario:
        """The current episode's scenario."""
        return self._scenario

    @property
    def time_s(self) -> float:
        """Simulated time since the reset (s)."""
        return self._steps * self.control_dt_s

    @property
    def dt(self) -> float:
        """Duration of one env step (s)."""
        return self.control_dt_s

    @property
    def physical_params(self) -> CrazyflieParams:
        """The parameters the physics use this episode (randomised, if enabled)."""
        return self._physical_params

    @property
    def conditions(self) -> EpisodeConditions:
        """What this episode drew (the drone, its motors and onboard loop, the action
        delay): what a privileged teacher may read; the policy under test does not."""
        return self._conditions

    @property
    def hover_action(self) -> np.ndarray:
        """The action that hovers the nominal drone in this control mode (4,)."""
        return self._hover_action.copy()

    @property
    def model(self) -> Any:
        """The compiled ``mujoco.MjModel``."""
        return self._model

    @property
    def data(self) -> Any:
        """The ``mujoco.MjData``."""
        return self._data

    # ------------------------------------------------------------------ gym API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self._scenario = episode_scenario(
            options or {}, self._scenario_spec, self._start_jitter_m, self.np_random,
            self.params.safety_radius_m,
        )  # fmt: skip
        self._conditions = draw_conditions(
            self.params, self._randomization, self._delay_range, self._nominal_delay_steps,
            self.np_random,
        )  # fmt: skip
        if self._randomization.active:
            self._physical_params = self._conditions.params
            apply_conditions(
                self._model, self._ids, self._conditions, self._data,
                self._randomization.varies_rotors,
            )  # fmt: skip
            if not self._rotor_mode:
                self._controller.scale_gains(self._conditions.attitude_gain_scale)

        m, d = self._model, self._data
        mujoco.mj_resetData(m, d)
        d.qpos[0:3] = self._scenario.start_m
        d.qpos[3:7] = (1.0, 0.0, 0.0, 0.0)
        if m.na:  # motors spinning at the nominal hover speed
            d.act[:] = scene.rotor_ctrl(np.full(4, self._hover_rpm), self.params)
        self._target = np.array(self._scenario.target_m)
        self._target_list = self._target.tolist()
        d.mocap_pos[self._ids.target_mocap] = self._target
        obstacle_pos, obstacle_vel = self._scenario.obstacle_state(0.0)
        self._obstacle_mocap_pos[:] = obstacle_pos
        mujoco.mj_forward(m, d)

        self._steps = 0
        self._events.reset()
        self._controller.reset(0.0)
        self._prev_action = self._applied_action = self._hover_action
        self._action_delay.reset(self._hover_action, self._conditions.action_delay_steps)
        state = self._ego_state()
        self._observation_delay.reset(self._measure(state, obstacle_pos, obstacle_vel))
        obs = self._observe(state, obstacle_pos, obstacle_vel)
        ev = Events.at_start(*distances(state, obstacle_pos, self._target_list))
        rpm = np.full(4, self._hover_rpm)
        info = step_info(state, obstacle_pos, obstacle_vel, self._target, rpm, 0.0, ev, {})
        if self.render_mode == "human":
            self.render()
        return obs, info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = check_action(action)
        applied = self._action_delay.push(a)
        if self._jitter_prob and self.np_random.random() < self._jitter_prob:
            applied = self._applied_action  # late: the drone keeps the command it has
        self._applied_action = applied
        if self._conditions.battery_sag_per_s:
            scene.set_rotor_gains(
                self._model,
                self._ids,
                self._physical_params,
                self._conditions.thrust_scale(self._steps * self.control_dt_s),
            )
        if self._downwash is not None:  # held over the step's substeps
            self._ego_xfrc[2] = -self._downwash.force_n(self._qpos[0:3], self._obstacle_mocap_pos)
        rpm = self._actuate(applied)
        self._prev_action = a
        self._steps += 1
        time_s = self._steps * self.control_dt_s

        state = self._ego_state()  # plain floats on the hot path; arrays for the caller
        obstacle_pos, obstacle_vel = self._scenario.obstacle_state(time_s)
        self._obstacle_mocap_pos[:] = obstacle_pos
        ev = self._events.detect(state, obstacle_pos.tolist(), self._target_list)
        crash = ev.out_of_bounds or ev.floor_contact
        terms = reward_terms(
            state,
            self._target_list,
            rpm,
            self._hover_rpm,
            success=ev.success_completed,
            collision=ev.collision,
            crash=crash,
            config=self._reward_config,
        )
        reward = sum(terms.values())
        terminated = ev.collision or crash or (ev.is_success and self.terminate_on_success)
        obs = self._observe(state, obstacle_pos, obstacle_vel)
        info = step_info(state, obstacle_pos, obstacle_vel, self._target, rpm, time_s, ev, terms)
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, False, info

    @property
    def view(self) -> SceneView:
        """What renders the scene (:mod:`cf_overtake.envs.rendering`); ``view.show_plan``
        sets the plan the decorations draw."""
        if self._view is None:
            self._view = SceneView(
                self._model, self._ids, render_mode=self.render_mode or "rgb_array",
                width=self.width, height=self.height, camera=self._camera,
                decorations=self._decorations, keepout_radius_m=self.params.safety_radius_m,
            )  # fmt: skip
        return self._view

    def render(self, camera: str | None = None) -> np.ndarray | None:
        """An RGB frame (height, width, 3) uint8 from ``camera`` (default: the env's), or
        None in ``human`` mode (drawn in a window, also after each reset and step)."""
        if self.render_mode is None:
            gym.logger.warn("render() called with render_mode=None; pass render_mode='rgb_array'")
            return None
        mujoco.mj_forward(self._model, self._data)  # mocap poses -> body poses
        return self.view.render(self._data, self._scenario, camera)

    def close(self) -> None:
        if self._view is not None:
            self._view.close()
            self._view = None

    # ------------------------------------------------------------------ physics
    def _actuate(self, action: np.ndarray) -> list[float]:
        """Run the physics for one control step; return the mean rotor speeds (RPM, 4)."""
        m, d = self._model, self._data
        if self._rotor_mode:
            # action_to_rpm and rotor_ctrl in plain floats (a test pins them equal): on
            # 4 numbers this is ~4x faster than the NumPy versions, and it runs every step.
            u0, u1, u2, u3 = ((x + 1.0) * 0.5 for x in action.tolist())  # Omega / U_max
            self._ctrl[:] = (u0 * u0, u1 * u1, u2 * u2, u3 * u3)
            mujoco.mj_step(m, d, nstep=self.n_substeps)
            rpm_max = self.params.rpm_max
            return [u0 * rpm_max, u1 * rpm_max, u2 * rpm_max, u3 * rpm_max]
        # the onboard PID at every substep, compiled inside mj_step when it can be
        return self._controller.run(action_to_attitude(action, self.params), self.n_substeps)

    def _ego_state(self) -> list[float]:
        """The true 13-state (p, q with qw >= 0, body velocity, body rates) as floats."""
        return ego_state(self._qpos[0:7], self._qvel[0:6])

    # ------------------------------------------------------------------ observation
    def _measure(
        self, state: list[float], obstacle_pos: np.ndarray, obstacle_vel: np.ndarray
    ) -> tuple[Any, np.ndarray, np.ndarray]:
        if self._noisy:
            return self._noise.apply(np.array(state), obstacle_pos, obstacle_vel, self.np_random)
        return state, obstacle_pos, obstacle_vel

    def _observe(
        self, state: list[float], obstacle_pos: np.ndarray, obstacle_vel: np.ndarray
    ) -> np.ndarray:
        if self._ideal_sensing:  # the default: skip the noise and delay machinery
            return build_observation(
                state, self._target_list, obstacle_pos, obstacle_vel, self._prev_action
            )
        measured = self._measure(state, obstacle_pos, obstacle_vel)
        ego, pos, vel = self._observation_delay.push(measured)
        return build_observation(ego, self._target_list, pos, vel, self._prev_action)


def _control_mode(control: str | ControlMode) -> ControlMode:
    try:
        return ControlMode(control)
    except ValueError:
        raise ValueError(
            f"unknown control mode {control!r}; choose from {[m.value for m in ControlMode]}"
        ) from None


def _substeps(physics_dt_s: float, control_dt_s: float) -> int:
    for name, value in (("physics_dt_s", physics_dt_s), ("control_dt_s", control_dt_s)):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a positive time step in seconds, got {value!r}")
    ratio = control_dt_s / physics_dt_s
    n = round(ratio)
    if n < 1 or abs(ratio - n) > 1e-6:
        raise ValueError(
            f"control_dt_s ({control_dt_s}) must be a whole multiple of "
            f"physics_dt_s ({physics_dt_s})"
        )
    return n
