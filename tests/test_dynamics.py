"""The CasADi model against physics: equilibrium, rotor signs, free fall, RK4 accuracy."""

from __future__ import annotations

import numpy as np
import pytest

from cf_overtake import dynamics as dyn
from cf_overtake import quaternion as quat
from cf_overtake.params import DEFAULT_PARAMS, ROTOR_SIGNS_XY, ROTOR_SPIN_Z

P = DEFAULT_PARAMS


def _f(x: np.ndarray, u: np.ndarray) -> np.ndarray:
    return np.asarray(dyn.continuous_dynamics(P)(x, u)).ravel()


def test_hover_rpm_matches_table_one() -> None:
    assert P.hover_rpm == pytest.approx(np.sqrt(P.mass_kg * P.gravity_mps2 / (4 * P.ct_n_per_rpm2)))
    assert P.hover_rpm == pytest.approx(15293, abs=5)
    assert P.thrust_to_weight == pytest.approx(2.07, abs=0.01)
    assert P.safety_radius_m == pytest.approx(0.138)


def test_hover_speed_is_an_equilibrium() -> None:
    x = dyn.hover_state((0.3, -0.2, 0.5))
    assert np.abs(_f(x, dyn.hover_control(P))).max() < 1e-12


def test_free_fall_at_zero_rotor_speed() -> None:
    x = dyn.hover_state()
    xd = _f(x, np.zeros(4))
    np.testing.assert_allclose(xd[dyn.VEL], [0, 0, -P.gravity_mps2], atol=1e-12)
    np.testing.assert_allclose(xd[dyn.RATE], 0, atol=1e-12)


def test_free_fall_in_a_tilted_body_frame_is_vertical_in_the_world() -> None:
    x = dyn.hover_state()
    q = quat.from_euler(0.4, -0.3, 1.0)
    x[dyn.QUAT] = q
    v_dot_body = _f(x, np.zeros(4))[dyn.VEL]
    np.testing.assert_allclose(quat.rotate(q, v_dot_body), [0, 0, -P.gravity_mps2], atol=1e-12)


@pytest.mark.parametrize("rotor", range(4))
def test_each_rotor_alone_gives_the_crazyflie_moment_signs(rotor: int) -> None:
    """One rotor faster than hover: roll/pitch from its position, yaw from its spin
    (docs/model.md §5).

    A rotor at body position r with thrust T e_z gives the moment r x T e_z = T (r_y, -r_x, 0):
    a left rotor (+y) rolls right-side down (+roll), a front rotor (+x) pitches nose up (-pitch
    about +y).
    """
    u = dyn.hover_control(P).copy()
    u[rotor] += 2000.0
    w_dot = _f(dyn.hover_state(), u)[dyn.RATE]
    sx, sy = ROTOR_SIGNS_XY[rotor]
    assert np.sign(w_dot[0]) == sy  # roll: r_y T
    assert np.sign(w_dot[1]) == -sx  # pitch: -r_x T
    assert np.sign(w_dot[2]) == ROTOR_SPIN_Z[rotor]
    # M1 front-right (+x, -y) and M3 back-left spin counter-clockwise: reaction -z.
    assert ROTOR_SPIN_Z[0] == ROTOR_SPIN_Z[2] == -1


def test_body_wrench_equals_sum_of_rotor_forces() -> None:
    """M from the report's formula equals sum r_i x F_i plus the reaction torques."""
    rng = np.random.default_rng(0)
    u = rng.uniform(0, P.rpm_max, 4)
    force, moment = dyn.body_wrench(u, P)
    expected = np.zeros(3)
    for i, (sx, sy) in enumerate(ROTOR_SIGNS_XY):
        r = np.array([sx, sy, 0.0]) * P.rotor_offset_m
        thrust = P.ct_n_per_rpm2 * u[i] ** 2
        reaction = ROTOR_SPIN_Z[i] * P.cd_nm_per_rpm2 * u[i] ** 2
        expected += np.cross(r, [0, 0, thrust]) + [0, 0, reaction]
    np.testing.assert_allclose(moment, expected, rtol=1e-12)
    assert force[2] == pytest.approx(P.ct_n_per_rpm2 * np.sum(u**2))


def test_gyroscopic_and_coriolis_terms_use_omega() -> None:
    """v_dot contains -omega x v (the report prints q x v)."""
    x = dyn.hover_state()
    x[dyn.VEL] = [0.2, 0.0, 0.0]
    x[dyn.RATE] = [0.0, 0.0, 0.5]
    xd = _f(x, dyn.hover_control(P))
    np.testing.assert_allclose(xd[dyn.VEL], -np.cross([0, 0, 0.5], [0.2, 0, 0]), atol=1e-12)


def test_rk4_step_agrees_with_fine_reference_integration() -> None:
    rng = np.random.default_rng(1)
    F = dyn.rk4_step(P, 0.02)
    F_fine = dyn.rk4_step(P, 0.02, substeps=200)
    for _ in range(20):
        x = dyn.hover_state(rng.uniform(-1, 1, 3))
        x[dyn.QUAT] = quat.normalize(rng.normal(size=4))
        x[dyn.VEL] = rng.uniform(-0.25, 0.25, 3)
        x[dyn.RATE] = rng.uniform(-0.8, 0.8, 3)
        # Collective +-20 %, differential +-2 %: what the MPC's plans command.
        u = P.hover_rpm * rng.uniform(0.8, 1.2) * rng.uniform(0.98, 1.02, 4)
        err = np.abs(np.asarray(F(x, u)) - np.asarray(F_fine(x, u))).max()
        assert err < 1e-6


def test_rk4_keeps_the_quaternion_unit_over_a_horizon() -> None:
    F = dyn.rk4_step(P, 0.02)
    x = dyn.hover_state()
    x[dyn.RATE] = [0.5, -0.3, 0.7]  # the bound is pi/4 rad/s
    u = dyn.hover_control(P)
    for _ in range(150):
        x = np.asarray(F(x, u)).ravel()
    assert abs(np.linalg.norm(x[dyn.QUAT]) - 1) < 1e-9


def test_rk4_rejects_a_bad_step() -> None:
    with pytest.raises(ValueError, match="dt_s"):
        dyn.rk4_step(P, 0.0)
