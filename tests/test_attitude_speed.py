"""The compiled attitude controller (run by MuJoCo inside mj_step) against the Python
reference it replaces: the same trajectory, substep for substep."""

from __future__ import annotations

import numpy as np
import pytest

from cf_overtake.envs import attitude_native
from cf_overtake.envs import model as scene
from cf_overtake.envs.actions import AttitudeCommand, action_to_attitude, attitude_to_action
from cf_overtake.envs.attitude_controller import AttitudeController, AttitudeLoop
from cf_overtake.envs.cf_overtake_env import CfOvertakeEnv
from cf_overtake.params import DEFAULT_PARAMS as P

mujoco = scene.mujoco
N_SUBSTEPS = 10

needs_compiler = pytest.mark.skipif(
    attitude_native.native_callback() is None, reason="no C compiler for the compiled controller"
)


def _actions(n: int, seed: int = 0) -> np.ndarray:
    """A fixed sequence that visits the controller's branches: hover-ish flight, hard
    tilts, full yaw rate (the yaw setpoint wraps), saturated thrust (the thrust cap) and
    near-zero thrust (motors off, PIDs reset)."""
    rng = np.random.default_rng(seed)
    a = np.clip(rng.normal(0.0, 0.3, (n, 4)), -1.0, 1.0)
    hover = attitude_to_action(action_to_attitude(np.zeros(4), P), P)
    a[:, 3] = np.clip(hover[3] + rng.normal(0.0, 0.1, n), -1.0, 1.0)
    a[20:40, 2] = 1.0  # 200 deg/s for 0.4 s: the yaw setpoint passes 180 deg
    a[60:70, 3] = 1.0  # full thrust: the cap lowers all motors
    a[90:95, 3] = -1.0  # no thrust: motors stop, PIDs reset
    a[100:110, 0:2] = (1.0, -1.0)
    return a


def _reference_trace(
    model: mujoco.MjModel, actions: np.ndarray, start: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Today's env loop, verbatim: the Python PID, then one mj_step, per substep."""
    data = mujoco.MjData(model)
    data.qpos[:7] = start
    controller = AttitudeController(P, dt_s=model.opt.timestep)
    controller.reset(0.0)
    states, rpms = [], []
    for a in actions:
        command = action_to_attitude(a, P)
        rpm_sum = np.zeros(4)
        for _ in range(N_SUBSTEPS):
            rpm = controller.rotor_speeds(command, data.qpos[3:7], data.qvel[3:6])
            data.ctrl[:] = scene.rotor_ctrl(rpm, P)
            mujoco.mj_step(model, data)
            rpm_sum += rpm
        rpms.append(rpm_sum / N_SUBSTEPS)
        states.append(np.concatenate((data.qpos, data.qvel, data.act)))
    return np.array(states), np.array(rpms)


def _loop_trace(
    model: mujoco.MjModel, actions: np.ndarray, start: np.ndarray, compiled: bool
) -> tuple[np.ndarray, np.ndarray]:
    data = mujoco.MjData(model)
    data.qpos[:7] = start
    loop = AttitudeLoop(AttitudeController(P, dt_s=model.opt.timestep), model, data, 1, compiled)
    assert loop.compiled is compiled
    loop.reset(0.0)
    states, rpms = [], []
    for a in actions:
        rpms.append(loop.run(action_to_attitude(a, P), N_SUBSTEPS))
        states.append(np.concatenate((data.qpos, data.qvel, data.act)))
    return np.array(states), np.array(rpms)


@needs_compiler
@pytest.mark.parametrize("motor_time_constant_s", [0.0, 0.02])
def test_compiled_controller_reproduces_the_python_trace(motor_time_constant_s: float) -> None:
    model, ids = scene.load_scene(P, 0.002, motor_time_constant_s, nuserdata=200)
    assert ids.ego_body == 1
    start = np.array([0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0])
    actions = _actions(200)  # 4 s
    ref_states, ref_rpm = _reference_trace(model, actions, start)
    states, rpm = _loop_trace(model, actions, start, compiled=True)
    assert np.abs(ref_states).max() > 0.1  # it flew somewhere
    assert np.abs(states - ref_states).max() <= 1e-9
    assert np.abs(rpm - ref_rpm).max() <= 1e-9 * P.rpm_max
    # the branches were visited: motors off at zero thrust, capped at full thrust
    assert ref_rpm[92].max() == 0.0 and rpm[92].max() == 0.0
    # and the Python path of the loop is the reference itself
    py_states, py_rpm = _loop_trace(model, actions[:30], start, compiled=False)
    np.testing.assert_array_equal(py_states, ref_states[:30])
    np.testing.assert_array_equal(py_rpm, ref_rpm[:30])


@needs_compiler
def test_env_attitude_mode_reproduces_the_python_trace() -> None:
    env = CfOvertakeEnv(control="attitude")
    env.reset(seed=0)
    actions = _actions(120, seed=1).astype(np.float32)
    model, _ = scene.load_scene(P, 0.002, 0.0)
    ref_states, ref_rpm = _reference_trace(model, actions, env.data.qpos[:7].copy())
    for k, a in enumerate(actions):
        _, _, terminated, _, info = env.step(a)
        if terminated:
            break
        state = np.concatenate((env.data.qpos, env.data.qvel))
        assert np.abs(state - ref_states[k, : state.size]).max() <= 1e-9
        assert np.abs(info["rotor_rpm"] - ref_rpm[k]).max() <= 1e-9 * P.rpm_max
    assert k > 50


@needs_compiler
def test_compiled_controller_leaves_other_data_alone() -> None:
    model, _ = scene.load_scene(P, 0.002, 0.0, nuserdata=200)
    data = mujoco.MjData(model)
    data.qpos[:7] = (0, 0, 1, 1, 0, 0, 0)
    data.ctrl[:] = 0.3
    mujoco.mj_step(model, data, nstep=3)  # flag not armed: ctrl untouched
    np.testing.assert_array_equal(data.ctrl, 0.3)
    loop = AttitudeLoop(AttitudeController(P), model, data, 1, compiled=True)
    loop.reset(0.0)
    loop.run(action_to_attitude(np.zeros(4), P), N_SUBSTEPS)
    before = data.ctrl.copy()
    mujoco.mj_forward(model, data)  # render / reset call this: the controller must not run
    np.testing.assert_array_equal(data.ctrl, before)


def test_userdata_layout_starts_with_the_per_step_block() -> None:
    layout = attitude_native.USERDATA_LAYOUT
    assert layout["FLAG"] == (0, 1) and layout["COMMAND"] == (1, 4)
    assert layout["RPM_SUM"] == (5, 4)
    ends = sorted(o + n for o, n in layout.values())
    assert ends[-1] == attitude_native.USERDATA_SIZE


def test_python_fallback_needs_no_userdata() -> None:
    model, _ = scene.load_scene(P, 0.002, 0.0)
    data = mujoco.MjData(model)
    data.qpos[:7] = (0, 0, 1, 1, 0, 0, 0)
    loop = AttitudeLoop(AttitudeController(P), model, data, 1)
    assert not loop.compiled
    rpm = loop.run(AttitudeCommand(0.0, 0.0, 0.0, P.weight_n), N_SUBSTEPS)
    assert rpm == pytest.approx([P.hover_rpm] * 4, rel=1e-6)
    with pytest.raises(ValueError, match="nuserdata"):
        AttitudeLoop(AttitudeController(P), model, data, 1, compiled=True)
