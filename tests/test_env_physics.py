"""CfOvertake-v0's MuJoCo physics agree with the parameters and the CasADi model."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cf_overtake import dynamics
from cf_overtake.envs import model as scene
from cf_overtake.envs.actions import action_to_rpm, rpm_to_action
from cf_overtake.envs.cf_overtake_env import CfOvertakeEnv
from cf_overtake.params import DEFAULT_PARAMS, ROTOR_SIGNS_XY, ROTOR_SPIN_Z

P = DEFAULT_PARAMS


def _env(**kwargs) -> CfOvertakeEnv:
    env = CfOvertakeEnv(**kwargs)
    env.reset(seed=0)
    return env


def test_loaded_model_matches_params() -> None:
    model, ids = scene.load_scene(P)
    body = ids.ego_body
    assert model.body_mass[body] == pytest.approx(P.mass_kg)
    np.testing.assert_allclose(model.body_inertia[body], P.inertia_kgm2)
    np.testing.assert_allclose(model.body_ipos[body], 0.0)
    np.testing.assert_allclose(model.opt.gravity, (0.0, 0.0, -P.gravity_mps2))
    assert model.opt.timestep == pytest.approx(0.002)
    for i, (actuator, spin) in enumerate(zip(ids.actuators, ROTOR_SPIN_Z, strict=True)):
        assert model.actuator_gainprm[actuator, 0] == pytest.approx(P.ct_n_per_rpm2 * P.rpm_max**2)
        np.testing.assert_allclose(
            model.actuator_gear[actuator],
            (0, 0, 1, 0, 0, spin * P.cd_nm_per_rpm2 / P.ct_n_per_rpm2),
        )
        sx, sy = ROTOR_SIGNS_XY[i]
        site = model.actuator_trnid[actuator, 0]
        np.testing.assert_allclose(
            model.site_pos[site], (sx * P.rotor_offset_m, sy * P.rotor_offset_m, 0.0)
        )
    # the only mass in the scene is the ego drone's
    assert model.body_mass.sum() == pytest.approx(P.mass_kg)


def test_motor_lag_is_mujoco_filter_dynamics() -> None:
    model, _ = scene.load_scene(P, motor_time_constant_s=0.02)
    assert model.na == 4
    np.testing.assert_allclose(model.actuator_dynprm[:, 0], 0.02)
    assert scene.load_scene(P)[0].na == 0


def test_hover_rpm_holds_position_within_1cm_for_2s() -> None:
    env = _env()
    start = np.array(env.scenario.start_m)
    hover = rpm_to_action(np.full(4, P.hover_rpm), P)
    for _ in range(100):
        _, _, terminated, _, info = env.step(hover)
        assert not terminated
        assert np.linalg.norm(info["ego_state"][0:3] - start) < 0.01


@pytest.mark.parametrize("rotor", range(4))
def test_each_rotor_alone_turns_the_drone_as_the_motor_layout_says(rotor: int) -> None:
    # docs/model.md §5: M1 front-right, M2 back-right, M3 back-left, M4 front-left; M1, M3 CCW.
    expected = {0: (-1, -1, -1), 1: (-1, 1, 1), 2: (1, 1, -1), 3: (1, -1, 1)}[rotor]
    rpm = np.full(4, P.hover_rpm)
    rpm[rotor] += 2000.0
    _, moment = dynamics.body_wrench(rpm, P)
    env = _env()
    _, _, _, _, info = env.step(rpm_to_action(rpm, P))
    rates = info["ego_state"][10:13]
    assert tuple(np.sign(rates).astype(int)) == expected
    assert tuple(np.sign(moment).astype(int)) == expected
    inertia = np.array(P.inertia_kgm2)
    np.testing.assert_allclose(rates, moment / inertia * 0.02, rtol=0.02)


def test_mujoco_agrees_with_casadi_rk4_on_an_open_loop_sequence() -> None:
    env = _env()
    step = dynamics.rk4_step(P, dt_s=0.02, substeps=10)
    x = dynamics.hover_state(env.scenario.start_m)
    k = np.arange(25)  # 0.5 s
    phases = (0.0, 1.3, 2.1, 4.0)
    sequence = P.hover_rpm + 200.0 + np.stack([600 * np.sin(0.3 * k + ph) for ph in phases], 1)
    moved = 0.0
    for rpm in sequence:
        _, _, terminated, _, info = env.step(rpm_to_action(rpm, P))
        assert not terminated
        np.testing.assert_allclose(info["rotor_rpm"], rpm, atol=0.05)
        x = np.asarray(step(x, info["rotor_rpm"])).ravel()
        assert np.linalg.norm(info["ego_state"][0:3] - x[0:3]) < 0.01
        moved = max(moved, float(np.linalg.norm(x[0:3] - env.scenario.start_m)))
    assert moved > 0.2  # the sequence really moves the drone
    np.testing.assert_allclose(info["ego_state"][3:7], x[3:7], atol=0.01)


def test_rotor_speed_map_matches_action_to_rpm() -> None:
    env = _env()
    a = np.array([-1.0, -0.3, 0.4, 1.0], dtype=np.float32)
    _, _, _, _, info = env.step(a)
    np.testing.assert_allclose(info["rotor_rpm"], action_to_rpm(a, P))
    np.testing.assert_allclose(env.data.ctrl, scene.rotor_ctrl(action_to_rpm(a, P), P))


def test_mass_randomisation_changes_the_model_and_the_hover() -> None:
    env = CfOvertakeEnv(randomize={"mass": 0.1, "inertia": 0.1, "ct": 0.05, "cd": 0.2})
    masses = set()
    for seed in range(3):
        env.reset(seed=seed)
        true = env.physical_params
        masses.add(round(true.mass_kg, 6))
        assert 0.9 * P.mass_kg <= true.mass_kg <= 1.1 * P.mass_kg
        assert env.model.body_mass[1] == pytest.approx(true.mass_kg)
        assert env.model.actuator_gainprm[0, 0] == pytest.approx(true.ct_n_per_rpm2 * P.rpm_max**2)
        _, _, _, _, info = env.step(env.hover_action)
        # nominal hover speeds on a heavier drone sink it, on a lighter one lift it
        vz_expected = (true.ct_n_per_rpm2 * 4 * P.hover_rpm**2 / true.mass_kg - 9.81) * 0.02
        assert info["ego_state"][9] == pytest.approx(vz_expected, abs=1e-3)
    assert len(masses) == 3
    env.reset(seed=0)
    env_again = CfOvertakeEnv(randomize={"mass": 0.1})
    env_again.reset(seed=0)
    assert not math.isclose(env_again.physical_params.mass_kg, P.mass_kg)


def test_motor_lag_delays_the_thrust() -> None:
    up = rpm_to_action(np.full(4, P.hover_rpm + 2000.0), P)
    vz = {}
    for tau in (0.0, 0.03):
        env = _env(motor_time_constant_s=tau)
        _, _, _, _, info = env.step(up)
        vz[tau] = info["ego_state"][9]
    assert 0 < vz[0.03] < 0.6 * vz[0.0]
