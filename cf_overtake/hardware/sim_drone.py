"""The simulated Crazyflie below the radio: MuJoCo drone, onboard attitude loop, the
firmware's commander and supervisor, estimator and battery.

Shared by the two simulated links: :class:`~cf_overtake.hardware.sim_link.SimLink`
(Python objects over a modelled radio, any clock, ``--fast``) and the virtual Crazyflie
behind cflib (:mod:`cf_overtake.hardware.virtual_cf`, CRTP packets, real time).

- **the drone**: the env's scene (:func:`cf_overtake.envs.model.load_scene`) with the
  drone's *real* parameters (:attr:`DroneConfig.mass_scale`, ``motor_scale``: a deck,
  a heavier battery, weaker motors the host does not know of) and the onboard-like
  attitude PID (:class:`~cf_overtake.envs.attitude_controller.AttitudeController`,
  with the nominal parameters, as the firmware has) at the physics rate, plus a floor;
- **the commander** (:class:`SimFirmware`): arming, the thrust lock (nothing until one
  zero-thrust setpoint), the stop setpoint, notify-setpoint-stop (locks the thrust
  again), the watchdog (level after ``watchdog_level_s``, motors off and the supervisor
  locked after ``watchdog_lock_s``, until reboot), the supervisor's state bits; the
  high-level commander (:mod:`~cf_overtake.hardware.sim_high_level`) below the
  low-level setpoints' priority, flown by an onboard position controller at 100 Hz;
- **the estimator**: the true state with Gaussian noise, encoded as ``stabilizer.c``
  does into ``stateEstimateZ`` integers;
- **the battery**: a resting voltage that sags with the electrical load.

A drone owns its MuJoCo world, or is one :class:`DroneBody` of a world shared with
another drone (:mod:`~cf_overtake.hardware.two_drone_world`), which steps them together.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import mujoco
import numpy as np

from cf_overtake import quaternion as quat
from cf_overtake.envs.actions import AttitudeCommand
from cf_overtake.envs.attitude_controller import AttitudeController
from cf_overtake.envs.model import load_scene, rotor_ctrl
from cf_overtake.envs.scenarios import Scenario
from cf_overtake.hardware.control import HoverController
from cf_overtake.hardware.conversions import (
    AttitudeSetpoint,
    encode_state_estimate,
    setpoint_to_attitude,
)
from cf_overtake.hardware.drone_config import ESTIMATOR_NOISE, DroneConfig
from cf_overtake.hardware.link import SimulationUnstableError
from cf_overtake.hardware.sim_high_level import HighLevelCommander
from cf_overtake.params import DEFAULT_FIRMWARE, DEFAULT_PARAMS, CrazyflieParams, FirmwareParams

__all__ = [
    "ESTIMATOR_NOISE",
    "DroneConfig",
    "DroneBody",
    "SimFirmware",
    "SimDrone",
    "AppSetpoint",
    "SimulationUnstableError",
    "PRIORITY_HIGH_LEVEL",
    "PRIORITY_CRTP",
    "POSITION_CONTROL_PERIOD_S",
]

logger = logging.getLogger(__name__)

_UNSTABLE_WARNINGS = ("mjWARN_BADQACC", "mjWARN_BADQPOS", "mjWARN_BADQVEL")
"""MuJoCo's warnings of a diverged simulation (it then resets the state to the model's
default, so the flight would go on from there as if nothing happened)."""
_UNSTABLE_WARNING_IDS = tuple((w, int(getattr(mujoco.mjtWarning, w))) for w in _UNSTABLE_WARNINGS)


def _mujoco_warning(message: str) -> None:
    """MuJoCo's warnings through ``logging`` (its default handler also appends them to
    ``MUJOCO_LOG.TXT`` in the working directory)."""
    logging.getLogger("mujoco").warning("%s", message)


mujoco.set_mju_user_warning(_mujoco_warning)

TUMBLED_TILT_RAD = math.radians(60.0)
"""Tilt above which the supervisor calls the drone tumbled."""

PRIORITY_HIGH_LEVEL = 1
"""``COMMANDER_PRIORITY_HIGHLEVEL`` (= the lowest): the firmware's commander at boot."""
PRIORITY_CRTP = 2
"""``COMMANDER_PRIORITY_CRTP``: a low-level setpoint from the radio wins over the
high-level commander (and stops its planner) until notify-setpoint-stop."""


POSITION_CONTROL_PERIOD_S = 0.01
"""The onboard position controller's period under the high-level commander (s)."""


@dataclass(frozen=True)
class AppSetpoint:
    """A setpoint an on-board app gives the commander (``commanderSetSetpoint`` at
    ``COMMANDER_PRIORITY_CRTP``), as :class:`SimFirmware` flies it.

    :param position_m: hold this position (world, m) with the onboard position
        controller, yaw rate 0; None: the attitude setpoint ``attitude``.
    :param attitude: roll, pitch (deg), yaw rate (deg/s) and thrust command in cflib's
        ``send_setpoint`` sense; not thrust-locked (the lock is the radio's RPYT decoder's).
    """

    position_m: tuple[float, float, float] | None = None
    attitude: AttitudeSetpoint | None = None

    def __post_init__(self) -> None:
        if (self.position_m is None) == (self.attitude is None):
            raise ValueError("an app setpoint is a position or an attitude, one of them")


class SimFirmware:
    """The parts of the firmware between the radio and the attitude controller.

    Messages: ``"arm"``, ``"disarm"``, ``"stop"``, ``"notify"``, ``"watchdog"`` (the
    emergency-stop watchdog fed: from then on a feed more than 1 s late stops the
    motors and locks, ``supervisor.c``), an
    :class:`~cf_overtake.hardware.conversions.AttitudeSetpoint` (cflib's arguments), or
    a high-level command ``("takeoff", height_m, duration_s)``, ``("land", height_m,
    duration_s)``, ``("go_to", (x, y, z) m, duration_s, relative, linear)``,
    ``("hl_stop",)``, ``("define_trajectory", id, location, type, offset, n_pieces)``,
    ``("start_trajectory", id, time_scale, relative, reversed)``; from an on-board app
    (:mod:`~cf_overtake.hardware.virtual_cf`): an :class:`AppSetpoint`, ``"relax"``
    (``commanderRelaxPriority``: the app lets go).

    :param params: the nominal parameters, of the onboard position controller.
    """

    def __init__(
        self,
        firmware: FirmwareParams,
        locked: bool = False,
        params: CrazyflieParams = DEFAULT_PARAMS,
    ) -> None:
        self.firmware = firmware
        self.armed = False
        self.thrust_locked = True
        self.shutdown = locked  # the supervisor's lock, until reboot
        self.command = AttitudeCommand(0.0, 0.0, 0.0, 0.0)
        self.last_setpoint_s = -math.inf
        self.streaming = False
        self.priority = PRIORITY_HIGH_LEVEL
        self.high_level = HighLevelCommander()
        self._position_controller = HoverController(params)
        self._next_position_control_s = -math.inf
        self._high_level_command = AttitudeCommand(0.0, 0.0, 0.0, 0.0)
        self.watchdog_fed_s: float | None = None
        """When the host last fed the emergency-stop watchdog (s); None: never (off)."""
        self.position_goal_m: np.ndarray | None = None
        """An on-board app's position setpoint (world, m) the commander flies; None: none."""

    def receive(self, t_s: float, message: object) -> None:
        """Act on one message from the host at firmware time t_s (s)."""
        match message:
            case "arm":
                self.armed = not self.shutdown  # a locked supervisor refuses
            case "disarm":
                self.armed = False
            case "stop":
                self.command = AttitudeCommand(0.0, 0.0, 0.0, 0.0)
                self.streaming = False
                self.position_goal_m = None
                self._take_priority()
            case "notify":
                # The low-level setpoint loses its priority: nothing commands the motors
                # any more, and the thrust is locked until a new zero setpoint.
                self.command = AttitudeCommand(0.0, 0.0, 0.0, 0.0)
                self.thrust_locked = True
                self.streaming = False
                self.position_goal_m = None
                self.priority = PRIORITY_HIGH_LEVEL
            case "relax":  # the on-board app lets go (its last setpoint stopped the motors)
                self.streaming = False
                self.position_goal_m = None
                self.priority = PRIORITY_HIGH_LEVEL
            case AppSetpoint(position_m=None, attitude=AttitudeSetpoint() as setpoint):
                roll, pitch, yaw_rate, thrust = setpoint_to_attitude(setpoint, self.firmware)
                self.command = AttitudeCommand(roll, pitch, yaw_rate, thrust)
                self._app_streams(t_s, None)
            case AppSetpoint(position_m=goal) if goal is not None:
                self._app_streams(t_s, np.asarray(goal, dtype=float))
            case AttitudeSetpoint() as setpoint:
                if setpoint.thrust == 0:
                    self.thrust_locked = False
                roll, pitch, yaw_rate, thrust = setpoint_to_attitude(setpoint, self.firmware)
                if self.thrust_locked:
                    thrust = 0.0
                self.command = AttitudeCommand(roll, pitch, yaw_rate, thrust)
                self.last_setpoint_s = t_s
                self.streaming = True
                self.position_goal_m = None
                self._take_priority()
            case ("takeoff", height_m, duration_s) if not self.shutdown:
                self.high_level.takeoff(t_s, float(height_m), float(duration_s))
            case ("land", height_m, duration_s) if not self.shutdown:
                self.high_level.land(t_s, float(height_m), float(duration_s))
            case ("go_to", goal_m, duration_s, relative, linear) if not self.shutdown:
                self.high_level.go_to(t_s, goal_m, float(duration_s), relative, linear)
            case ("hl_stop",):
                self.high_level.stop()
            case ("define_trajectory", *description):
                self.high_level.define_trajectory(*description)
            case ("start_trajectory", *how) if not self.shutdown:
                self.high_level.start_trajectory(t_s, *how)
            case "watchdog":
                self.watchdog_fed_s = t_s

    def _app_streams(self, t_s: float, goal_m: np.ndarray | None) -> None:
        """An app's setpoint arrived (the commander's watchdog counts it like the radio's)."""
        if goal_m is not None and self.position_goal_m is None:  # position control resumes:
            self._position_controller.reset()  # no integral or prediction from before
            self._next_position_control_s = -math.inf
        self.position_goal_m = goal_m
        self.last_setpoint_s = t_s
        self.streaming = True
        self._take_priority()

    def _take_priority(self) -> None:
        """A low-level setpoint wins over the high-level commander and stops its planner."""
        self.priority = PRIORITY_CRTP
        self.high_level.stop()

    def active_command(
        self, t_s: float, state: np.ndarray | Callable[[], np.ndarray] | None = None
    ) -> AttitudeCommand:
        """What the controller flies now, after the commander's watchdog.

        :param state: the state estimate (13,), or what gives it (called only when the
            onboard position controller runs), which the position controller flies the
            high-level commander's setpoint from (without it, nothing).
        """
        fed = self.watchdog_fed_s
        if fed is not None and t_s > fed + self.firmware.emergency_stop_watchdog_s:
            self.shutdown = True  # an emergency stop: motors off, locked until reboot
        if self.streaming:
            silence = t_s - self.last_setpoint_s
            if silence > self.firmware.watchdog_lock_s:
                self.shutdown = True
            elif silence > self.firmware.watchdog_level_s:
                return AttitudeCommand(0.0, 0.0, 0.0, self.command.thrust_n)
        if self.shutdown or not self.armed:
            return AttitudeCommand(0.0, 0.0, 0.0, 0.0)
        if self.priority == PRIORITY_HIGH_LEVEL and state is not None:
            return self._high_level_setpoint(t_s, state)
        if self.position_goal_m is not None and state is not None:
            goal = self.position_goal_m
            zero = np.zeros(3)
            self.command = self._position_setpoint(t_s, state, lambda: (goal, zero, zero))
        return self.command

    def _high_level_setpoint(
        self, t_s: float, state: np.ndarray | Callable[[], np.ndarray]
    ) -> AttitudeCommand:
        """The position controller on the planner's goal, at its own rate (held between)."""
        return self._position_setpoint(t_s, state, lambda: self.high_level.goal(t_s))

    def _position_setpoint(
        self,
        t_s: float,
        state: np.ndarray | Callable[[], np.ndarray],
        goal_now: Callable[[], tuple[np.ndarray, np.ndarray, np.ndarray] | None],
    ) -> AttitudeCommand:
        """The position controller on ``goal_now()`` (position m, velocity m/s,
        acceleration m/s^2; None: motors off), at its own rate (held between)."""
        if t_s + 1e-9 < self._next_position_control_s:
            return self._high_level_command
        if callable(state):
            state = state()
        self._next_position_control_s = t_s + POSITION_CONTROL_PERIOD_S
        goal = goal_now()
        if goal is None:  # stopped: the motors off
            self._position_controller.reset()
            self._high_level_command = AttitudeCommand(0.0, 0.0, 0.0, 0.0)
        else:
            position, velocity, accel = goal
            self._high_level_command = self._position_controller.command(
                state, position, velocity, POSITION_CONTROL_PERIOD_S, accel
            )
        return self._high_level_command

    @property
    def motors_enabled(self) -> bool:
        """Armed and not locked."""
        return self.armed and not self.shutdown

    def supervisor_bitfield(self, tumbled: bool) -> int:
        """The supervisor's state bits (see :class:`~cf_overtake.hardware.link.SupervisorState`)."""
        locked = self.shutdown
        bits = {
            0: not locked and not tumbled,  # can be armed
            1: self.armed and not locked,  # armed
            3: self.armed and not locked and not tumbled,  # can fly
            4: self.motors_enabled and self._flying(),  # flying
            5: tumbled,
            6: locked,
        }
        return sum(1 << bit for bit, on in bits.items() if on)

    def _flying(self) -> bool:
        if self.priority == PRIORITY_HIGH_LEVEL:
            return not self.high_level.stopped
        return self.command.thrust_n > 0


@dataclass(frozen=True)
class DroneBody:
    """One free drone in a compiled MuJoCo model: where its state and rotors are.

    :param model: the model.
    :param data: its data (shared by every drone of the world).
    :param body: the drone's body id.
    :param qpos_adr: first of its 7 ``qpos`` entries (position, quaternion w first).
    :param qvel_adr: first of its 6 ``qvel`` entries (world linear, body angular).
    :param actuators: its four rotor actuators, M1..M4.
    :param ground_z: its centre's height resting on the floor (m).
    :param shared: another drone is in the same world (the world steps the physics).
    """

    model: Any
    data: Any
    body: int
    qpos_adr: int
    qvel_adr: int
    actuators: tuple[int, ...]
    ground_z: float
    shared: bool = False


class SimDrone:
    """One simulated Crazyflie on the floor near ``scenario.start_m``.

    :param scenario: where it stands (below the start, plus the offset) and the obstacle.
    :param config: the drone's settings.
    :param params: the *nominal* parameters (the firmware's and the host's model).
    :param firmware: the firmware's constants.
    :param rng: the random generator of the estimator noise (shared with the radio's
        draws by :class:`~cf_overtake.hardware.sim_link.SimLink`).
    :param body: the drone in a world shared with another drone (built with
        :meth:`physical_params` by :mod:`~cf_overtake.hardware.two_drone_world`);
        None: its own world, the env's scene with the obstacle a mocap body.
    :param stands_below_m: where it stands (below this point, plus the offset; m);
        None = ``scenario.start_m``.
    """

    def __init__(
        self,
        scenario: Scenario,
        config: DroneConfig | None = None,
        params: CrazyflieParams = DEFAULT_PARAMS,
        firmware: FirmwareParams = DEFAULT_FIRMWARE,
        rng: np.random.Generator | None = None,
        *,
        body: DroneBody | None = None,
        stands_below_m: tuple[float, float, float] | None = None,
    ) -> None:
        self.config = cfg = config or DroneConfig()
        self.params = params
        self.firmware = firmware
        if body is None:
            model, ids = load_scene(
                self.physical_params(), cfg.physics_dt_s, cfg.motor_time_constant_s
            )
            data = mujoco.MjData(model)
            body = DroneBody(
                model,
                data,
                ids.ego_body,
                0,
                0,
                ids.actuators,
                float(model.geom_size[ids.ego_geom][2]),
            )
            data.mocap_pos[ids.obstacle_mocap] = scenario.obstacle_start_m
            data.mocap_pos[ids.target_mocap] = scenario.target_m
        self.body = body
        self._model, self._data = body.model, body.data
        self._q = slice(body.qpos_adr, body.qpos_adr + 7)
        self._v = slice(body.qvel_adr, body.qvel_adr + 6)
        self._actuators = list(body.actuators)
        self.ground_z = body.ground_z
        below = scenario.start_m if stands_below_m is None else stands_below_m
        x, y, _ = np.asarray(below) + (*cfg.start_offset_m, 0.0)
        self._data.qpos[self._q] = (x, y, self.ground_z, 1.0, 0.0, 0.0, 0.0)
        self._data.qvel[self._v] = 0.0
        mujoco.mj_forward(self._model, self._data)
        self._controller = AttitudeController(params, firmware, cfg.physics_dt_s)
        self._rpm = np.zeros(4)
        self.fw = SimFirmware(firmware, locked=cfg.supervisor_locked, params=params)
        self.fw.high_level.tell_state(self.position_m(), np.zeros(3))
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.t = 0.0
        self.touchdown_speed_mps = 0.0
        self.unstable = ""
        """Why the physics diverged ("" while it has not); from then on it stands still."""

    def physical_params(self) -> CrazyflieParams:
        """The drone's real parameters: nominal with the configured mass and motors."""
        return self.physical_params_of(self.config, self.params)

    @staticmethod
    def physical_params_of(cfg: DroneConfig, p: CrazyflieParams) -> CrazyflieParams:
        """A drone's real parameters from its settings and the nominal ``p``."""
        return replace(
            p,
            mass_kg=p.mass_kg * cfg.mass_scale,
            ct_n_per_rpm2=p.ct_n_per_rpm2 * cfg.motor_scale,
            cd_nm_per_rpm2=p.cd_nm_per_rpm2 * cfg.motor_scale,
        )

    # ------------------------------------------------------------------ state
    def true_state(self) -> np.ndarray:
        """The true 13-state (p, q with qw >= 0, body velocity, body rates)."""
        qpos, qvel = self._data.qpos[self._q], self._data.qvel[self._v]
        q = np.array(qpos[3:7])
        q = -q if q[0] < 0 else q
        # MuJoCo's free joint: linear velocity in the world frame, angular in the body frame.
        v_body = quat.rotation_matrix(q).T @ qvel[0:3]
        return np.concatenate([qpos[0:3], q, v_body, qvel[3:6]])

    def position_m(self) -> np.ndarray:
        """The true position (3,) (world, m)."""
        return np.array(self._data.qpos[self.body.qpos_adr : self.body.qpos_adr + 3])

    def place(self, state: np.ndarray) -> None:
        """Put the drone at a model state (13,); the onboard controller holds its yaw."""
        x = np.asarray(state, dtype=float)
        q = quat.normalize(x[3:7])
        self._data.qpos[self._q] = (*x[0:3], *q)
        self._data.qvel[self._v] = (*(quat.rotation_matrix(q) @ x[7:10]), *x[10:13])
        self._controller.reset(float(quat.to_euler(q)[2]))
        mujoco.mj_forward(self._model, self._data)

    @property
    def tumbled(self) -> bool:
        """Tilted past :data:`TUMBLED_TILT_RAD`."""
        rotation = quat.rotation_matrix(self.true_state()[3:7])
        return bool(rotation[2, 2] < math.cos(TUMBLED_TILT_RAD))

    def supervisor_bitfield(self) -> int:
        """The supervisor's state bits now."""
        return self.fw.supervisor_bitfield(self.tumbled)

    @property
    def motors_running(self) -> bool:
        """The firmware spins the motors (armed, not locked, thrust asked)."""
        command = self.fw.active_command(self.t, self.true_state())
        return self.fw.motors_enabled and command.thrust_n > 0

    def thrust_n(self) -> float:
        """The rotors' total thrust now (N)."""
        return self.physical_params().ct_n_per_rpm2 * float(np.sum(self._rpm**2))

    def battery_v(self) -> float:
        """Battery voltage under the present load (V)."""
        cfg = self.config
        load = max(self.thrust_n(), 0.0) / self.params.weight_n
        return cfg.vbat_v - cfg.battery_sag_at_hover_v * load**1.5

    def estimate_state(self) -> np.ndarray:
        """The estimator's output now (13,): the true state plus its noise (the model
        state's layout: body velocity, body rates)."""
        zero = np.zeros(3)
        noisy, _, _ = self.config.estimator_noise.apply(self.true_state(), zero, zero, self.rng)
        return noisy

    def estimate_packet(self) -> dict[str, int]:
        """The estimator's ``stateEstimateZ`` integers now (true state + noise)."""
        return encode_state_estimate(self.estimate_state())

    # ------------------------------------------------------------------ physics
    def step(self) -> None:
        """One physics step of ``config.physics_dt_s`` (s) under the firmware's command
        (a drone in its own world; a shared world steps its drones together:
        :meth:`apply_controls`, ``mj_step``, :meth:`after_physics`).

        :raises SimulationUnstableError: once, on the step where MuJoCo's simulation
            diverged (NaN, Inf or huge values); the drone stands still from then on.
        """
        if self.body.shared:
            raise RuntimeError("a drone of a shared world is stepped by its world")
        if self.unstable:
            self.t += self.config.physics_dt_s
            return
        self.apply_controls()
        mujoco.mj_step(self._model, self._data)
        self.after_physics()

    def apply_controls(self) -> None:
        """The onboard loops: the firmware's command -> rotor controls of this step."""
        if self.unstable:
            self._data.ctrl[self._actuators] = 0.0
            return
        qpos, qvel = self._data.qpos[self._q], self._data.qvel[self._v]
        if self.fw.high_level.stopped:  # the planner's task follows the estimate then
            self.fw.high_level.tell_state(qpos[0:3], qvel[0:3])
        command = self.fw.active_command(self.t, self.true_state)
        q, w = self._data.qpos[self._q][3:7], self._data.qvel[self._v][3:6]
        rpm = self._controller.rotor_speeds(command, q, w)
        self._rpm = np.asarray(rpm, dtype=float)
        self._data.ctrl[self._actuators] = rotor_ctrl(rpm, self.params)

    def after_physics(self) -> None:
        """After the physics step: the stability check, the floor, the clock."""
        if not self.unstable:
            self._check_stable()
            self._ground()
        self.t += self.config.physics_dt_s

    def _check_stable(self) -> None:
        d = self._data
        bad = [w for w, i in _UNSTABLE_WARNING_IDS if d.warning[i].number]
        finite = bool(np.all(np.isfinite(d.qpos[self._q])) and np.all(np.isfinite(d.qvel[self._v])))
        if not bad and finite:
            return
        what = ", ".join(w.removeprefix("mjWARN_") for w in bad) or "non-finite state"
        self.unstable = (
            f"the MuJoCo simulation of the drone became unstable at t = {self.t:.3f} s "
            f"({what}): the flight is void; check the simulated drone's settings (--sim-*)"
        )
        self._rpm = np.zeros(4)
        self.fw.armed = False
        raise SimulationUnstableError(self.unstable)

    def _ground(self) -> None:
        qpos, qvel = self._data.qpos[self._q], self._data.qvel[self._v]
        if qpos[2] < self.ground_z:
            self.touchdown_speed_mps = max(self.touchdown_speed_mps, float(-qvel[2]))
            qpos[2] = self.ground_z
            yaw = math.atan2(
                2 * (qpos[3] * qpos[6] + qpos[4] * qpos[5]),
                1 - 2 * (qpos[5] ** 2 + qpos[6] ** 2),
            )
            qpos[3:7] = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))  # rests level
            qvel[:] = 0.0
