"""``NativeBatch``: the native physics behind the part of ``mujoco.batch.Batch`` the
batched env uses, over the scene's own state rows.

Each world is one ``mjSTATE_INTEGRATION`` row of the compiled scene (time, qpos, qvel,
act, ..., ctrl, xfrc_applied, mocap_pos, userdata), so the env's writes and reads
(``bind``), its resets (a default row copied in), its per-world parameters
(``expand``) and ``step(nstep=...)`` keep their meaning; :mod:`cf_native.c
<cf_overtake.envs.native>` integrates the rows in place. What the scene has and the
native model has not (contacts, other free bodies, fluid forces, other transmissions)
is refused at construction.

Model fields the native physics reads per world when expanded: ``body_mass``,
``body_inertia``, ``actuator_gainprm`` (gain 0), ``actuator_gear`` (index 5, the yaw
torque per thrust), ``actuator_dynprm`` (tau). ``body_subtreemass``, ``dof_M0``,
``dof_invweight0``, ``body_invweight0`` and ``actuator_acc0`` are accepted and kept
(the env writes them for MuJoCo's derived constants; the native model needs none).
"""

from __future__ import annotations

import copy
from enum import StrEnum
from typing import Any

import numpy as np

from cf_overtake.envs.actions import ControlMode
from cf_overtake.envs.attitude_native import USERDATA_SIZE
from cf_overtake.envs.model import mujoco
from cf_overtake.envs.native.build import Config, Simulator, view_of
from cf_overtake.envs.native.physics import (
    DEFAULT_MIN_BLOCK,
    Integrator,
    default_threads,
    integrator_code,
    mode_code,
)

__all__ = ["NativeBatch", "PhysicsBackend", "BIND_FIELDS", "EXPAND_FIELDS"]


class PhysicsBackend(StrEnum):
    """What steps the batched env's worlds (its ``physics`` argument)."""

    MUJOCO = "mujoco"
    """``mujoco.batch.Batch`` of the scene (the default)."""
    NATIVE = "native"
    """:class:`NativeBatch`: the compiled physics over the same state rows."""

    @classmethod
    def coerce(cls, value: PhysicsBackend | str) -> PhysicsBackend:
        """The backend named ``value``, or a ValueError listing the backends."""
        try:
            return cls(value)
        except ValueError:
            raise ValueError(
                f"unknown physics backend {value!r}; choose from {[b.value for b in cls]}"
            ) from None


_STATE = mujoco.mjtState
_ROW_FIELDS = {
    "time": _STATE.mjSTATE_TIME,
    "qpos": _STATE.mjSTATE_QPOS,
    "qvel": _STATE.mjSTATE_QVEL,
    "act": _STATE.mjSTATE_ACT,
    "ctrl": _STATE.mjSTATE_CTRL,
    "xfrc_applied": _STATE.mjSTATE_XFRC_APPLIED,
    "mocap_pos": _STATE.mjSTATE_MOCAP_POS,
    "mocap_quat": _STATE.mjSTATE_MOCAP_QUAT,
    "userdata": _STATE.mjSTATE_USERDATA,
}
BIND_FIELDS = tuple(_ROW_FIELDS)
"""State fields :meth:`NativeBatch.bind` gives (mocap poses are kept, not simulated:
the obstacle and the target are kinematic)."""
_READ_FIELDS = ("body_mass", "body_inertia", "actuator_gainprm", "actuator_gear", "actuator_dynprm")
_KEPT_FIELDS = ("body_subtreemass", "dof_M0", "dof_invweight0", "body_invweight0", "actuator_acc0")
EXPAND_FIELDS = _READ_FIELDS + _KEPT_FIELDS
"""Model fields :meth:`NativeBatch.expand` gives per world."""


def _refuse(why: str) -> None:
    raise ValueError(
        f"the native physics cannot run this scene: {why}; it integrates one free drone "
        "under rotor site actuators, gravity and applied forces (use physics='mujoco')"
    )


class NativeBatch:
    """``nsim`` worlds of ``model`` stepped by the native physics.

    :param model: the compiled CfOvertake scene (copied).
    :param nsim: number of worlds N.
    :param nthread: threads of the pool, the caller's included (0: one per CPU).
    :param control: ``"attitude"`` runs the onboard loop of each armed ``userdata`` row
        (attitude_native's layout) at every substep, as the MuJoCo control callback.
    :param integrator: :class:`~cf_overtake.envs.native.physics.Integrator`.
    :param min_block: fewest worlds per thread.
    """

    def __init__(
        self,
        model: Any,
        nsim: int,
        nthread: int = 0,
        *,
        control: ControlMode | str = ControlMode.ROTOR_SPEEDS,
        integrator: Integrator | str = Integrator.EULER,
        min_block: int = DEFAULT_MIN_BLOCK,
    ) -> None:
        if not (isinstance(nsim, int | np.integer) and nsim >= 1):
            raise ValueError(f"nsim must be a whole number >= 1, got {nsim!r}")
        self._model = copy.copy(model)
        m = self._model
        self.nsim = int(nsim)
        self._control = ControlMode(control)
        self._integrator = Integrator(integrator)
        self._ego, self._actuators, self._sites = _check_scene(m, self._control)

        full = int(_STATE.mjSTATE_INTEGRATION)
        self.nstate = int(mujoco.mj_stateSize(m, full))
        self.state = np.zeros((self.nsim, self.nstate))
        """(N, nstate) the worlds' ``mjSTATE_INTEGRATION`` rows, in place."""
        default = mujoco.MjData(m)
        row = np.empty(self.nstate)
        mujoco.mj_getState(m, default, row, full)
        self.state[:] = row
        self._offsets = {
            name: int(mujoco.mj_stateSize(m, full & (int(bit) - 1)))
            for name, bit in _ROW_FIELDS.items()
        }
        self._expanded: dict[str, np.ndarray] = {}
        self._sim = Simulator(*self._config(), int(nthread) or default_threads(), min_block)

    # ------------------------------------------------------------------ Batch API
    def bind(self, name: str) -> np.ndarray:
        """A live (N, ...) view of the state field ``name`` (one of :data:`BIND_FIELDS`)."""
        if name not in _ROW_FIELDS:
            raise ValueError(
                f"the native batch binds the state fields {list(BIND_FIELDS)}, not {name!r}"
            )
        m = self._model
        size = int(mujoco.mj_stateSize(m, int(_ROW_FIELDS[name])))
        start = self._offsets[name]
        block = self.state[:, start : start + size]
        shape = {"xfrc_applied": (m.nbody, 6), "mocap_pos": (m.nmocap, 3),
                 "mocap_quat": (m.nmocap, 4), "time": ()}.get(name)  # fmt: skip
        return block if shape is None else block.reshape(self.nsim, *shape)

    def expand(self, name: str) -> np.ndarray:
        """The live (N, ...) per-world values of the model field ``name`` (one of
        :data:`EXPAND_FIELDS`), the model's values at first."""
        if name not in EXPAND_FIELDS:
            raise ValueError(
                f"the native batch expands the model fields {list(EXPAND_FIELDS)}, not {name!r}"
            )
        if name not in self._expanded:
            values = np.asarray(getattr(self._model, name), dtype=np.float64)
            self._expanded[name] = np.repeat(values[None], self.nsim, axis=0)
            if name in _READ_FIELDS:
                self._sim.configure(*self._config())
        return self._expanded[name]

    def step(self, ids: Any = None, nstep: int = 1) -> None:
        """Advance every world by ``nstep`` substeps."""
        if ids is not None:
            raise ValueError("the native batch steps all worlds together (ids=None)")
        if not (isinstance(nstep, int | np.integer) and nstep >= 1):
            raise ValueError(f"nstep must be a whole number >= 1, got {nstep!r}")
        self._sim.step(int(nstep))

    @property
    def threads_used(self) -> int:
        """Threads a step runs on."""
        return self._sim.threads_used

    @property
    def simulator(self) -> Simulator:
        """The compiled simulator of the worlds (its thread pool steps them)."""
        return self._sim

    def close(self) -> None:
        """Stop the thread pool."""
        self._sim.close()

    # ------------------------------------------------------------------ views
    def _field(self, name: str) -> np.ndarray:
        """(N, ...) per-world values of a model field: the expanded ones, else the
        model's broadcast over the worlds (world stride 0)."""
        if name in self._expanded:
            return self._expanded[name]
        values = np.asarray(getattr(self._model, name))
        return np.broadcast_to(values, (self.nsim, *values.shape))

    def _config(self) -> tuple[Config, tuple[Any, ...]]:
        m, n, ego = self._model, self.nsim, self._ego
        a0 = self._actuators[0]
        actuators = slice(a0, a0 + 4)

        def row(name: str, length: int) -> np.ndarray:
            start = self._offsets[name]
            return self.state[:, start : start + length]

        sites = np.asarray(m.site_pos[list(self._sites)], dtype=np.float64)
        rotor_x = np.broadcast_to(sites[:, 0].copy(), (n, 4))
        rotor_y = np.broadcast_to(sites[:, 1].copy(), (n, 4))
        gravity = np.broadcast_to(np.array(m.opt.gravity, dtype=np.float64), (n, 3))
        xfrc = row("xfrc_applied", 6 * m.nbody)[:, 6 * ego : 6 * ego + 6]
        views = {
            "time": (row("time", 1)[:, 0], 1),
            "qpos": (row("qpos", 7), 7),
            "qvel": (row("qvel", 6), 6),
            "ctrl": (row("ctrl", 4), 4),
            "act": (row("act", 4) if m.na else None, 4),
            "xfrc": (xfrc, 6),
            "userdata": (
                row("userdata", USERDATA_SIZE) if self._control is ControlMode.ATTITUDE else None,
                USERDATA_SIZE,
            ),
            "mass": (self._field("body_mass")[:, ego], 1),
            "inertia": (self._field("body_inertia")[:, ego], 3),
            "gravity": (gravity, 3),
            "rotor_x": (rotor_x, 4),
            "rotor_y": (rotor_y, 4),
            "gain": (self._field("actuator_gainprm")[:, actuators, 0], 4),
            "yaw": (self._field("actuator_gear")[:, actuators, 5], 4),
            "tau": (self._field("actuator_dynprm")[:, actuators, 0], 4),
        }
        config = Config(n, mode_code(self._control), integrator_code(self._integrator))
        config.dt = float(m.opt.timestep)
        for name, (array, size) in views.items():
            setattr(config, name, view_of(array, size, name))
        keep = (self.state, sites, rotor_x, rotor_y, gravity, *self._expanded.values())
        return config, keep


def _check_scene(m: Any, control: ControlMode) -> tuple[int, tuple[int, ...], tuple[int, ...]]:
    """The ego body, its four rotor actuators and their sites, after checking that the
    scene is what the native model integrates."""
    if m.njnt != 1 or m.jnt_type[0] != mujoco.mjtJoint.mjJNT_FREE or m.nq != 7:
        _refuse("it must have exactly one joint, the ego's free joint")
    ego = int(m.jnt_bodyid[0])
    if not np.allclose(m.body_ipos[ego], 0.0) or not np.allclose(m.body_iquat[ego], (1, 0, 0, 0)):
        _refuse("the ego's centre of mass must be its origin, its principal axes its own")
    others = [b for b in range(m.nbody) if b != ego and m.body_mass[b] > 0]
    if others:
        _refuse(f"bodies {others} other than the ego have mass")
    disabled = int(m.opt.disableflags)
    if not disabled & int(mujoco.mjtDisableBit.mjDSBL_CONTACT):
        _refuse("contacts are enabled (the scene disables them: the env detects them)")
    if m.opt.density != 0 or m.opt.viscosity != 0:
        _refuse("fluid forces (density, viscosity) are on")
    if m.nu != 4:
        _refuse(f"it has {m.nu} actuators, the native model four rotors")
    actuators = tuple(range(4))
    sites = []
    for a in actuators:
        if m.actuator_trntype[a] != mujoco.mjtTrn.mjTRN_SITE:
            _refuse(f"actuator {a} does not act at a site")
        site = int(m.actuator_trnid[a, 0])
        if m.site_bodyid[site] != ego or not np.allclose(m.site_quat[site], (1, 0, 0, 0)):
            _refuse(f"actuator {a}'s site is not an unrotated site of the ego")
        gear = m.actuator_gear[a]
        if not (gear[0] == gear[1] == gear[3] == gear[4] == 0 and gear[2] == 1):
            _refuse(f"actuator {a}'s gear {gear.tolist()} is not (0, 0, 1, 0, 0, k)")
        if m.actuator_gaintype[a] != mujoco.mjtGain.mjGAIN_FIXED or m.actuator_biastype[a] != 0:
            _refuse(f"actuator {a} is not a fixed-gain, bias-free actuator")
        if not (m.actuator_ctrllimited[a] and np.allclose(m.actuator_ctrlrange[a], (0, 1))):
            _refuse(f"actuator {a}'s control range is not [0, 1]")
        sites.append(site)
    dyntypes = {int(t) for t in m.actuator_dyntype}
    if m.na == 0:
        if dyntypes != {int(mujoco.mjtDyn.mjDYN_NONE)}:
            _refuse("actuator dynamics other than none or filterexact")
    elif (
        m.na != 4
        or dyntypes != {int(mujoco.mjtDyn.mjDYN_FILTEREXACT)}
        or list(m.actuator_actadr) != [0, 1, 2, 3]
    ):
        _refuse("motor lag must be filterexact on all four rotors, act i of rotor i")
    if control is ControlMode.ATTITUDE and m.nuserdata < USERDATA_SIZE:
        _refuse(f"attitude mode needs nuserdata >= {USERDATA_SIZE}, the scene has {m.nuserdata}")
    return ego, actuators, tuple(sites)
