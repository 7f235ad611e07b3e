"""The native batched physics (cf_overtake/envs/native) against the MuJoCo scene.

Same start, same commands (hover plus random perturbations), one episode (500 control
steps of 10 substeps), per-world randomised drones, both control modes, with and
without motor lag: the native Euler integrator follows MuJoCo's trajectories to
rounding. Both integrate the same model with the same semi-implicit Euler in the same
coordinates; they differ only in how the sums are ordered (MuJoCo goes through its
general algorithms: the composite-inertia mass matrix and its LDL' solve, recursive
Newton-Euler bias forces, the site Jacobian of each actuator), a few ulp per substep,
which the open-loop flight carries forward. Measured over the episode (run this file
as a script for the figures): <= 1e-9 m in position and <= 7e-10 in velocity and rates
in rotor-speed mode, where the perturbed open loop drifts up to ~430 m from the start
(relative 2e-12); <= 2e-13 in attitude mode (closed loop).
The tolerance, 1e-8 absolute plus 1e-10 relative per component, leaves room for another
libm and compiler and would catch any modelling difference (a wrong sign, lever, lag
constant or gain moves the state by >> 1e-3 within a few steps).

The RK4 integrator (the report's ODE, :func:`cf_overtake.dynamics.rk4_step`) equals
CasADi's to rounding, and differs from MuJoCo's Euler by Euler's truncation error
(first order in the 2 ms substep), a few mm over 1 s of perturbed hover.
"""

from __future__ import annotations

import numpy as np
import pytest

from cf_overtake import dynamics
from cf_overtake.envs import model as scene
from cf_overtake.envs.actions import AttitudeCommand, ControlMode
from cf_overtake.envs.attitude_controller import AttitudeController, AttitudeLoop
from cf_overtake.envs.attitude_native import USERDATA_SIZE
from cf_overtake.envs.native import Integrator, NativeBatch, NativeBuildError, NativePhysics, build
from cf_overtake.params import DEFAULT_PARAMS

P = DEFAULT_PARAMS
mujoco = scene.mujoco
EPISODE_STEPS = 500
SUBSTEPS = 10
ATOL, RTOL = 1e-8, 1e-10  # per state component (m, -, m/s, rad/s); see the module doc
N_WORLDS = 4


def _drones(rng: np.random.Generator) -> list[tuple]:
    """Per world: drone, motor scale, attitude gain scale (the env's randomisation)."""
    out = [(P, (1.0, 1.0, 1.0, 1.0), 1.0)]
    for _ in range(N_WORLDS - 1):
        k = 1.0 + rng.uniform(-0.2, 0.2, 5)
        params = P.scaled(mass_kg=k[0], ixx_kgm2=k[1], iyy_kgm2=k[1], izz_kgm2=k[1],
                          ct_n_per_rpm2=k[2], cd_nm_per_rpm2=k[3])  # fmt: skip
        out.append((params, tuple(1.0 + rng.uniform(-0.1, 0.1, 4)), float(k[4])))
    return out


def _hover_rpm(drones: list) -> np.ndarray:
    """(N, 4) each world's rotor speeds that hold it level (RPM): equal thrusts."""
    return np.array(
        [[np.sqrt(d.weight_n / (4 * d.ct_n_per_rpm2 * s)) for s in motor] for d, motor, _ in drones]
    )


def _commands(
    control: ControlMode, rng: np.random.Generator, steps: int, drones: list
) -> np.ndarray:
    """(steps, N, 4) hover plus random perturbations, in the physical units of the mode
    (rotor speeds: each world's own hover; a random walk of ~1 rad/s in the rates
    over the episode)."""
    shape = (steps, len(drones))
    if control is ControlMode.ROTOR_SPEEDS:
        return _hover_rpm(drones) + 100.0 * rng.standard_normal((*shape, 4))
    return np.stack(
        (
            0.1 * rng.standard_normal(shape),  # roll (rad)
            0.1 * rng.standard_normal(shape),  # pitch (rad)
            0.5 * rng.standard_normal(shape),  # yaw rate (rad/s)
            P.weight_n * (1.0 + 0.05 * rng.standard_normal(shape)),  # thrust (N)
        ),
        axis=-1,
    )


class _MujocoWorld:
    """One world on its own MjModel / MjData, randomised as the env does."""

    def __init__(self, drone: tuple, control: ControlMode, tau: float, start: np.ndarray) -> None:
        params, motor, gains = drone
        self.model, ids = scene.load_scene(P, motor_time_constant_s=tau, nuserdata=USERDATA_SIZE)
        scene.set_physical_params(self.model, ids, params)
        scene.set_rotor_gains(self.model, ids, params, np.asarray(motor))
        self.data = mujoco.MjData(self.model)
        self.data.qpos[0:3] = start
        if self.model.na:
            self.data.act[:] = (P.hover_rpm / P.rpm_max) ** 2
        self.loop = None
        if control is ControlMode.ATTITUDE:
            controller = AttitudeController(P, dt_s=0.002)
            self.loop = AttitudeLoop(controller, self.model, self.data, ids.ego_body, compiled=True)
            self.loop.scale_gains(gains)
            self.loop.reset()

    def step(self, command: np.ndarray) -> np.ndarray:
        if self.loop is None:
            self.data.ctrl[:] = scene.rotor_ctrl(command, P)
            mujoco.mj_step(self.model, self.data, nstep=SUBSTEPS)
        else:
            self.loop.run(AttitudeCommand(*command.tolist()), SUBSTEPS)
        return np.concatenate((self.data.qpos, self.data.qvel))


def _native(
    control: ControlMode, tau: float, drones: list, starts: np.ndarray, **kw
) -> NativePhysics:
    physics = NativePhysics(N_WORLDS, control=control, motor_time_constant_s=tau, **kw)
    for i, (params, motor, gains) in enumerate(drones):
        physics.set_params([i], params, motor, gains)
    states = np.tile(dynamics.hover_state(), (N_WORLDS, 1))
    states[:, 0:3] = starts
    physics.set_state(np.arange(N_WORLDS), states)
    return physics


def _episode(control: ControlMode, tau: float, integrator: Integrator, steps: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    drones = _drones(rng)
    starts = rng.uniform(-0.5, 0.5, (N_WORLDS, 3)) + (0.0, 0.0, 1.0)
    worlds = [_MujocoWorld(d, control, tau, s) for d, s in zip(drones, starts, strict=True)]
    native = _native(control, tau, drones, starts, integrator=integrator, threads=2, min_block=1)
    reference, ours = [], []
    for command in _commands(control, rng, steps, drones):
        reference.append([w.step(c) for w, c in zip(worlds, command, strict=True)])
        native.step(command)
        ours.append(np.concatenate((native.qpos, native.qvel), axis=1))
    native.close()
    return np.array(reference), np.array(ours)


@pytest.mark.parametrize("tau", [0.0, 0.02], ids=["no_lag", "lag"])
@pytest.mark.parametrize("control", list(ControlMode))
def test_native_euler_follows_mujoco_to_rounding_over_an_episode(control, tau) -> None:
    reference, ours = _episode(control, tau, Integrator.EULER, EPISODE_STEPS)
    moved = np.abs(reference[-1, :, 0:3] - reference[0, :, 0:3]).max()
    assert moved > 0.05  # the perturbations really move the drones
    np.testing.assert_allclose(ours, reference, atol=ATOL, rtol=RTOL)


@pytest.mark.parametrize("control", list(ControlMode))
def test_native_rk4_differs_from_mujoco_by_eulers_truncation_error(control) -> None:
    reference, ours = _episode(control, 0.0, Integrator.RK4, 50)  # 1 s
    position_error = np.abs(ours[..., 0:3] - reference[..., 0:3]).max()
    assert 1e-6 < position_error < 0.01  # first order in the 2 ms substep, not rounding


def test_native_rk4_equals_casadi_rk4_step() -> None:
    rng = np.random.default_rng(3)
    step = dynamics.rk4_step(P, dt_s=0.02, substeps=SUBSTEPS)
    physics = NativePhysics(N_WORLDS, integrator=Integrator.RK4, threads=1)
    x = np.tile(dynamics.hover_state(), (N_WORLDS, 1))
    x[:, 0:3] = rng.uniform(-1, 1, (N_WORLDS, 3))
    q = rng.standard_normal((N_WORLDS, 4))
    x[:, 3:7] = q / np.linalg.norm(q, axis=1, keepdims=True)
    x[:, 3:7] *= np.sign(x[:, 3:4])
    x[:, 7:13] = rng.uniform(-1, 1, (N_WORLDS, 6))
    rpm = P.hover_rpm + rng.uniform(-2000, 2000, (N_WORLDS, 4))
    physics.set_state(np.arange(N_WORLDS), x)
    got = physics.step(rpm)
    want = np.array([np.asarray(step(xi, ui)).ravel() for xi, ui in zip(x, rpm, strict=True)])
    np.testing.assert_allclose(got, want, atol=1e-12)


@pytest.mark.parametrize("control", list(ControlMode))
def test_hover_is_an_equilibrium(control) -> None:
    physics = NativePhysics(2, control=control, threads=1)
    start = dynamics.hover_state((0.3, -0.2, 0.5))
    physics.set_state([0, 1], np.tile(start, (2, 1)))
    hover = (
        np.full((2, 4), P.hover_rpm)
        if control is ControlMode.ROTOR_SPEEDS
        else np.tile([0.0, 0.0, 0.0, P.weight_n], (2, 1))
    )
    for _ in range(100):  # 2 s
        states = physics.step(hover)
    np.testing.assert_allclose(states, np.tile(start, (2, 1)), atol=1e-9)
    np.testing.assert_allclose(physics.rotor_rpm, P.hover_rpm, rtol=1e-9)


@pytest.mark.parametrize("rotor", range(4))
def test_each_rotor_alone_turns_the_drone_as_the_motor_layout_says(rotor: int) -> None:
    # docs/model.md §5: M1 front-right, M2 back-right, M3 back-left, M4 front-left; M1, M3 CCW.
    expected = {0: (-1, -1, -1), 1: (-1, 1, 1), 2: (1, 1, -1), 3: (1, -1, 1)}[rotor]
    rpm = np.full(4, P.hover_rpm)
    rpm[rotor] += 2000.0
    _, moment = dynamics.body_wrench(rpm, P)
    physics = NativePhysics(1, threads=1)
    rates = physics.step(rpm[None])[0, 10:13]
    assert tuple(np.sign(rates).astype(int)) == expected
    np.testing.assert_allclose(rates, moment / np.array(P.inertia_kgm2) * 0.02, rtol=0.02)


def test_results_do_not_depend_on_the_thread_count() -> None:
    rng = np.random.default_rng(5)
    n = 37
    commands = P.hover_rpm + 500.0 * rng.standard_normal((20, n, 4))
    runs = []
    for threads in (1, 3):
        physics = NativePhysics(n, threads=threads, min_block=4, motor_time_constant_s=0.02)
        assert physics.threads_used == threads
        for c in commands:
            physics.step(c)
        runs.append(physics.states())
        physics.close()
    np.testing.assert_array_equal(runs[0], runs[1])


@pytest.mark.parametrize("control", list(ControlMode))
def test_native_batch_follows_mujoco_batch_on_the_scene_rows(control) -> None:
    from mujoco.batch import Batch

    from cf_overtake.envs.attitude_controller import controller_userdata
    from cf_overtake.envs.attitude_native import USERDATA_LAYOUT, install_callback

    model, ids = scene.load_scene(P, motor_time_constant_s=0.02, nuserdata=USERDATA_SIZE)
    n = 6
    ours, theirs = NativeBatch(model, n, 2, control=control, min_block=1), Batch(model, n, 1)
    rng = np.random.default_rng(7)
    masses = P.mass_kg * (1 + rng.uniform(-0.2, 0.2, n))
    if control is ControlMode.ATTITUDE:
        install_callback()
        row = controller_userdata(AttitudeController(P, dt_s=0.002), model, ids.ego_body)
    for b in (ours, theirs):
        b.bind("qpos")[:, 0:3] = (0.0, 0.0, 1.0)
        b.bind("act")[:] = (P.hover_rpm / P.rpm_max) ** 2
        b.expand("body_mass")[:, ids.ego_body] = masses
        if control is ControlMode.ATTITUDE:
            b.bind("userdata")[:, : row.size] = row
    theirs.set_const()
    cmd = USERDATA_LAYOUT["COMMAND"][0]
    for command in _commands(control, rng, 100, [(P, (1.0,) * 4, 1.0)])[:, 0]:
        for b in (ours, theirs):
            if control is ControlMode.ROTOR_SPEEDS:
                b.bind("ctrl")[:] = scene.rotor_ctrl(command, P)
            else:
                b.bind("userdata")[:, cmd : cmd + 4] = command
            b.step(nstep=SUBSTEPS)
    for field in ("qpos", "qvel", "act", "ctrl", "time"):
        np.testing.assert_allclose(ours.bind(field), theirs.bind(field), atol=ATOL, rtol=RTOL)


def test_native_batch_refuses_a_scene_it_does_not_model() -> None:
    model, _ = scene.load_scene(P)
    model.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    with pytest.raises(ValueError, match="contacts are enabled"):
        NativeBatch(model, 2)
    with pytest.raises(ValueError, match="nuserdata"):
        NativeBatch(scene.load_scene(P)[0], 2, control="attitude")


def test_a_missing_compiler_names_what_to_install(monkeypatch) -> None:
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setattr(build.shutil, "which", lambda name: None)
    with pytest.raises(NativeBuildError, match="apt-get install gcc"):
        build.build_library()


def test_the_library_is_rebuilt_when_the_source_changes(monkeypatch, tmp_path) -> None:
    monkeypatch.setenv("CF_OVERTAKE_CACHE", str(tmp_path))
    first = build.build_library()
    assert build.build_library() == first  # cached
    header = build._layout_header()
    monkeypatch.setattr(build, "_layout_header", lambda: header + "#define EXTRA 1\n")
    assert build.build_library() != first


_ENV_OPTIONS = {
    "motor_time_constant_s": 0.02,
    "randomize": {"mass": 0.2, "inertia": 0.1, "ct": 0.1, "cd": 0.1, "motor": 0.05,
                  "attitude_gains": 0.2, "battery_sag": 0.05},
    "downwash": True,
}  # fmt: skip


@pytest.mark.parametrize("control", list(ControlMode))
def test_batched_env_on_native_physics_equals_it_on_mujoco(control) -> None:
    """physics="native" in the batched env: the same episodes (autoresets, randomised
    drones, motor lag, battery sag, downwash) as physics="mujoco", states to the
    tolerance above, the same events and rewards (measured: <= 2e-13 in the states,
    <= 2e-14 in the rewards; the episodes stay within the 1.5 m bounds)."""
    from cf_overtake.envs.vector_env import CfOvertakeVectorEnv

    n = 8
    envs = {
        physics: CfOvertakeVectorEnv(
            n,
            physics=physics,
            num_threads=2,
            control=control,
            max_episode_steps=150,
            **_ENV_OPTIONS,
        )  # fmt: skip
        for physics in ("mujoco", "native")
    }
    assert isinstance(envs["native"].batch, NativeBatch)
    rng = np.random.default_rng(11)
    hover = envs["mujoco"].hover_action
    out = {}
    for physics, env in envs.items():
        env.reset(seed=3)
        out[physics] = []
    ended = 0
    for _ in range(400):
        a = np.clip(hover + 0.1 * rng.standard_normal((n, 4)), -1, 1)
        for physics, env in envs.items():
            obs, reward, terminated, truncated, info = env.step(a)
            out[physics].append((obs, reward, terminated, truncated, info["ego_state"]))
        ended += int(np.sum(terminated | truncated))
    assert ended >= n  # autoresets happened
    for ref, ours in zip(out["mujoco"], out["native"], strict=True):
        np.testing.assert_allclose(ours[4], ref[4], atol=ATOL, rtol=RTOL)
        np.testing.assert_allclose(ours[0], ref[0], atol=1e-6)  # float32 observations
        np.testing.assert_allclose(ours[1], ref[1], atol=1e-9)
        np.testing.assert_array_equal(ours[2], ref[2])
        np.testing.assert_array_equal(ours[3], ref[3])
    for env in envs.values():
        env.close()


def test_batched_env_refuses_an_unknown_physics_backend() -> None:
    from cf_overtake.envs.vector_env import CfOvertakeVectorEnv

    with pytest.raises(ValueError, match="choose from \\['mujoco', 'native'\\]"):
        CfOvertakeVectorEnv(2, physics="bullet")


def _report() -> None:  # pragma: no cover - run as a script for the figures
    for control in ControlMode:
        for tau in (0.0, 0.02):
            reference, ours = _episode(control, tau, Integrator.EULER, EPISODE_STEPS)
            err = np.abs(ours - reference).max(axis=(0, 1))
            print(f"euler {control} tau={tau}: max |diff| p {err[0:3].max():.1e} q "
                  f"{err[3:7].max():.1e} v {err[7:10].max():.1e} w {err[10:13].max():.1e}; "
                  f"max |p| {np.abs(reference[..., 0:3]).max():.2f} m, "
                  f"max |w| {np.abs(reference[..., 10:13]).max():.2f} rad/s")  # fmt: skip
        reference, ours = _episode(control, 0.0, Integrator.RK4, 50)
        print(f"rk4 {control}: max |p diff| over 1 s "
              f"{np.abs(ours[..., 0:3] - reference[..., 0:3]).max():.2e} m")  # fmt: skip


if __name__ == "__main__":
    _report()
