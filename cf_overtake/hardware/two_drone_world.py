"""Two simulated Crazyflies in one MuJoCo world: the ego and the obstacle drone.

The env's scene has the obstacle as a mocap body moved along the scenario's path; here
it is a second free rigid body with its own rotors, onboard attitude loop, commander
and estimator (a :class:`~cf_overtake.hardware.sim_drone.SimDrone` each), so that

- a collision is physical: the two drones' collision cylinders (radius d + propeller,
  to the propeller tips) have MuJoCo contacts between them (and only between them: the
  floor is each drone's own clamp, as for one drone);
- the downwash acts both ways: each drone is pushed down by the other's jet when it is
  below it (:class:`~cf_overtake.envs.downwash.DownwashModel`, on by default here),
  from both centres every :data:`DOWNWASH_PERIOD_S` and held in between (the env
  holds it over a 20 ms control step);
- one clock steps both (:meth:`TwoDroneWorld.advance_to`), whichever virtual
  Crazyflie's thread asks, under one lock; each drone's firmware hears about every
  step through its listener (its log blocks, its history).

The model is the env's scene edited through ``MjSpec``: every physical number comes
from the compiled single-drone scene (:func:`cf_overtake.envs.model.load_scene`: rotor
sites, collision size, motor lag) and
:func:`~cf_overtake.envs.model.set_physical_params` (mass, inertia, rotor gains), so
the two-drone world cannot drift from the one-drone one.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import mujoco
import numpy as np

from cf_overtake.envs.assets import asset_path
from cf_overtake.envs.downwash import DEFAULT_DOWNWASH, DownwashModel
from cf_overtake.envs.model import (
    EGO_COLLISION_GEOM,
    FLOOR_GEOM,
    OBSTACLE_BODY,
    OBSTACLE_COLLISION_GEOM,
    ROTOR_NAMES,
    TARGET_BODY,
    SceneIds,
    load_scene,
    set_physical_params,
)
from cf_overtake.envs.scenarios import Scenario
from cf_overtake.hardware.drone_config import DroneConfig
from cf_overtake.hardware.sim_drone import DroneBody, SimDrone
from cf_overtake.params import DEFAULT_FIRMWARE, DEFAULT_PARAMS, CrazyflieParams, FirmwareParams

__all__ = ["EGO", "OBSTACLE", "ROLES", "TwoDroneWorldConfig", "TwoDroneWorld"]

EGO = "ego"
OBSTACLE = "obstacle"
ROLES = (EGO, OBSTACLE)
"""The two drones of the world."""

DOWNWASH_PERIOD_S = 0.01
"""How often the downwash force is computed from the two positions (s); held between.
Computing it every 2 ms physics step cost 0.07 ms of the two drones' ~1 ms step."""
_OBSTACLE_ROTORS = tuple(f"{OBSTACLE_BODY}_{name}" for name in ROTOR_NAMES)


@dataclass(frozen=True)
class TwoDroneWorldConfig:
    """The two drones and what acts between them.

    :param scenario: the ego stands below its start, the obstacle drone below the
        obstacle's start (each plus its ``start_offset_m``).
    :param ego: the ego drone's settings.
    :param obstacle: the obstacle drone's settings (its own mass, motors, battery).
    :param downwash: the force of one drone's jet on the other below it; None = off.
    :param params: the nominal parameters.
    :param firmware: the firmware's constants.
    :param seed: of both estimators' noise.
    """

    scenario: Scenario
    ego: DroneConfig = field(default_factory=DroneConfig)
    obstacle: DroneConfig = field(default_factory=DroneConfig)
    downwash: DownwashModel | None = DEFAULT_DOWNWASH
    params: CrazyflieParams = DEFAULT_PARAMS
    firmware: FirmwareParams = DEFAULT_FIRMWARE
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("physics_dt_s", "motor_time_constant_s"):
            if getattr(self.ego, name) != getattr(self.obstacle, name):
                raise ValueError(
                    f"both drones of one world step together: give them the same {name} "
                    f"(ego {getattr(self.ego, name)}, obstacle {getattr(self.obstacle, name)})"
                )


def _build_model(
    ego: CrazyflieParams, obstacle: CrazyflieParams, physics_dt_s: float, motor_tau_s: float
) -> tuple[mujoco.MjModel, dict[str, tuple[int, tuple[int, ...]]]]:
    """The scene with the obstacle a free drone: (model, role -> (body id, actuators))."""
    reference, ref_ids = load_scene(ego, physics_dt_s, motor_tau_s)
    spec = mujoco.MjSpec.from_file(str(asset_path()))
    spec.option.timestep = physics_dt_s
    spec.option.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    spec.option.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    floor = spec.geom(FLOOR_GEOM)
    floor.contype = floor.conaffinity = 0  # each drone clamps itself to the floor
    size = reference.geom_size[ref_ids.ego_geom].copy()
    for name in (EGO_COLLISION_GEOM, OBSTACLE_COLLISION_GEOM):
        spec.geom(name).size = size
    body = spec.body(OBSTACLE_BODY)
    body.mocap = False
    body.add_freejoint(name=f"{OBSTACLE_BODY}_free")
    body.explicitinertial = True
    body.mass = float(reference.body_mass[ref_ids.ego_body])
    body.inertia = reference.body_inertia[ref_ids.ego_body].copy()
    for ego_name, name, actuator in zip(
        ROTOR_NAMES, _OBSTACLE_ROTORS, ref_ids.actuators, strict=True
    ):
        site_id = mujoco.mj_name2id(reference, mujoco.mjtObj.mjOBJ_SITE, ego_name)
        position = reference.site_pos[site_id].copy()
        spec.site(ego_name).pos = position
        body.add_site(name=name, pos=position, size=[0.002, 0.0, 0.0])
        twin = spec.add_actuator(name=name, target=name, trntype=mujoco.mjtTrn.mjTRN_SITE)
        twin.ctrlrange = reference.actuator_ctrlrange[actuator].copy()
        for spec_actuator in (spec.actuator(ego_name), twin):  # the motor lag of load_scene
            spec_actuator.dyntype = mujoco.mjtDyn(int(reference.actuator_dyntype[actuator]))
            spec_actuator.dynprm[0] = reference.actuator_dynprm[actuator, 0]
    model = spec.compile()
    ids = SceneIds.of(model)
    obstacle_ids = replace(
        ids,
        ego_body=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, OBSTACLE_BODY),
        actuators=tuple(
            mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in _OBSTACLE_ROTORS
        ),
    )
    set_physical_params(model, ids, ego)
    set_physical_params(model, obstacle_ids, obstacle)
    return model, {
        EGO: (ids.ego_body, ids.actuators),
        OBSTACLE: (obstacle_ids.ego_body, obstacle_ids.actuators),
    }


class TwoDroneWorld:
    """The two drones in one world, one clock (see the module doc).

    :param config: the drones and the downwash.
    """

    def __init__(self, config: TwoDroneWorldConfig) -> None:
        self.config = cfg = config
        dt = cfg.ego.physics_dt_s
        self.physics_dt_s = dt
        probe = {
            role: SimDrone.physical_params_of(drone, cfg.params)
            for role, drone in ((EGO, cfg.ego), (OBSTACLE, cfg.obstacle))
        }
        self.model, bodies = _build_model(
            probe[EGO], probe[OBSTACLE], dt, cfg.ego.motor_time_constant_s
        )
        self.data = mujoco.MjData(self.model)
        collision = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, EGO_COLLISION_GEOM)
        ground_z = float(self.model.geom_size[collision][2])
        self._geoms = (
            collision,
            mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, OBSTACLE_COLLISION_GEOM),
        )
        target = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, TARGET_BODY)
        self.data.mocap_pos[self.model.body_mocapid[target]] = cfg.scenario.target_m
        self.drones: dict[str, SimDrone] = {}
        stands = {EGO: cfg.scenario.start_m, OBSTACLE: cfg.scenario.obstacle_start_m}
        for k, (role, drone) in enumerate(((EGO, cfg.ego), (OBSTACLE, cfg.obstacle))):
            body_id, actuators = bodies[role]
            joint = int(self.model.body_jntadr[body_id])
            body = DroneBody(
                self.model,
                self.data,
                body_id,
                int(self.model.jnt_qposadr[joint]),
                int(self.model.jnt_dofadr[joint]),
                actuators,
                ground_z,
                shared=True,
            )
            self.drones[role] = SimDrone(
                cfg.scenario,
                drone,
                cfg.params,
                cfg.firmware,
                np.random.default_rng(cfg.seed + 1000 * k),
                body=body,
                stands_below_m=stands[role],
            )
        self.t = 0.0
        self.lock = threading.RLock()
        self.contact_steps = 0
        """Physics steps with the two drones in contact (-)."""
        self.min_separation_m = float("inf")
        """Closest the two centres came (m)."""
        self._listeners: dict[str, Callable[[float], None]] = {}
        self._next_downwash_s = 0.0
        self._downwash_n = {role: 0.0 for role in ROLES}
        self._pushes: dict[str, tuple[np.ndarray, float]] = {}
        self._scheduled: list[tuple[float, Callable[[], None]]] = []

    def drone(self, role: str) -> SimDrone:
        """The drone ``role`` (``ego`` or ``obstacle``)."""
        try:
            return self.drones[role]
        except KeyError:
            raise ValueError(f"no drone {role!r} in the world; choose from {list(ROLES)}") from None

    def listen(self, role: str, on_step: Callable[[float], None]) -> None:
        """Call ``on_step(t_s)`` after every physics step (the drone's firmware)."""
        self.drone(role)
        with self.lock:
            self._listeners[role] = on_step

    def push(self, role: str, force_n: tuple[float, float, float], duration_s: float) -> None:
        """Push the drone ``role`` with a constant force (world, N) for ``duration_s``
        (s) from now: a gust, a hand, what knocks a drone off its path."""
        self.drone(role)
        with self.lock:
            self._pushes[role] = (np.asarray(force_n, dtype=float), self.t + duration_s)

    def schedule(self, at_s: float, action: Callable[[], None]) -> None:
        """Run ``action`` (under the world's lock) once world time reaches ``at_s`` (s): a
        fault from inside the world (a push, a drone landing on its own)."""
        with self.lock:
            self._scheduled.append((at_s, action))

    def advance_to(self, t_s: float) -> None:
        """Step both drones up to world time t_s (s)."""
        with self.lock:
            while self.t + self.physics_dt_s <= t_s + 1e-9:
                self.step()

    def step(self) -> None:
        """One physics step of both drones (downwash, rotors, contacts, floors)."""
        with self.lock:
            ego, obstacle = self.drones[EGO], self.drones[OBSTACLE]
            if self.t + 1e-9 >= self._next_downwash_s:
                self._next_downwash_s = self.t + DOWNWASH_PERIOD_S
                self._downwash(ego, obstacle)
            self._external_forces()
            for item in [s for s in self._scheduled if s[0] <= self.t]:
                self._scheduled.remove(item)
                item[1]()
            for drone in (ego, obstacle):
                drone.apply_controls()
            mujoco.mj_step(self.model, self.data)
            self.t += self.physics_dt_s
            self._count_contacts(ego, obstacle)
            try:
                for drone in (ego, obstacle):
                    drone.after_physics()
            finally:
                for on_step in list(self._listeners.values()):
                    on_step(self.t)

    def separation_m(self) -> float:
        """Distance between the two centres now (m)."""
        a, b = (d.position_m() for d in self.drones.values())
        return float(np.linalg.norm(a - b))

    def _downwash(self, ego: SimDrone, obstacle: SimDrone) -> None:
        model = self.config.downwash
        if model is None:
            return
        p_ego, p_obstacle = ego.position_m(), obstacle.position_m()
        self._downwash_n[EGO] = float(model.force_n(p_ego, p_obstacle))
        self._downwash_n[OBSTACLE] = float(model.force_n(p_obstacle, p_ego))

    def _external_forces(self) -> None:
        """The downwash (held) plus any push, on each drone's centre."""
        for role, drone in self.drones.items():
            force = np.array([0.0, 0.0, -self._downwash_n[role]])
            push = self._pushes.get(role)
            if push is not None and self.t < push[1]:
                force += push[0]
            self.data.xfrc_applied[drone.body.body, :3] = force

    def _count_contacts(self, ego: SimDrone, obstacle: SimDrone) -> None:
        self.min_separation_m = min(self.min_separation_m, self.separation_m())
        geoms = set(self._geoms)
        for i in range(self.data.ncon):
            contact = self.data.contact[i]
            if {int(contact.geom1), int(contact.geom2)} == geoms:
                self.contact_steps += 1
                return
