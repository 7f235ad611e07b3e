"""The env's pure parts: observation layout, action maps, scenarios, realism, rewards."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cf_overtake import quaternion as quat
from cf_overtake.envs import observation as ob
from cf_overtake.envs.actions import (
    MAX_TILT_RAD,
    MAX_YAW_RATE_RADPS,
    AttitudeCommand,
    ControlMode,
    action_to_attitude,
    action_to_rpm,
    attitude_to_action,
    rpm_to_action,
)
from cf_overtake.envs.assets import asset_path
from cf_overtake.envs.realism import DelayLine, DomainRandomization, ObservationNoise
from cf_overtake.envs.rewards import COST_NORMALISER, stage_cost_terms
from cf_overtake.envs.scenarios import SCENARIO_NAMES, Scenario, make_scenario
from cf_overtake.params import DEFAULT_PARAMS

P = DEFAULT_PARAMS


def _state(rng: np.random.Generator) -> np.ndarray:
    q = quat.normalize(rng.normal(size=4))
    return np.concatenate([rng.uniform(-1, 1, 3), q, rng.normal(0, 0.3, 3), rng.normal(0, 1, 3)])


def test_observation_layout_is_the_documented_one() -> None:
    rng = np.random.default_rng(0)
    x = _state(rng)
    target, obst_p, obst_v = (
        np.array([1.0, 1.0, 1.0]),
        np.array([0.5, 0.4, 0.6]),
        rng.normal(size=3),
    )
    prev = np.array([0.1, -0.2, 0.3, -0.4])
    obs = ob.build_observation(x, target, obst_p, obst_v, prev)
    assert obs.shape == (ob.OBS_SIZE,) == (26,) and obs.dtype == np.float32
    np.testing.assert_allclose(obs[ob.OBS_POS], x[0:3], atol=1e-6)
    np.testing.assert_allclose(obs[ob.OBS_TARGET_REL], target - x[0:3], atol=1e-6)
    np.testing.assert_allclose(obs[ob.OBS_QUAT], x[3:7], atol=1e-6)
    np.testing.assert_allclose(obs[ob.OBS_VEL], x[7:10], atol=1e-6)
    np.testing.assert_allclose(obs[ob.OBS_RATE], x[10:13], atol=1e-6)
    np.testing.assert_allclose(obs[ob.OBS_OBST_REL_POS], obst_p - x[0:3], atol=1e-6)
    v_world = quat.rotate(x[3:7], x[7:10])
    np.testing.assert_allclose(obs[ob.OBS_OBST_REL_VEL], obst_v - v_world, atol=1e-6)
    np.testing.assert_allclose(obs[ob.OBS_PREV_ACTION], prev, atol=1e-7)


def test_split_observation_inverts_build_observation() -> None:
    rng = np.random.default_rng(1)
    for _ in range(20):
        x, t, p, v, a = (
            _state(rng),
            rng.uniform(-1, 1, 3),
            rng.uniform(-1, 1, 3),
            rng.normal(size=3),
            rng.uniform(-1, 1, 4),
        )
        parts = ob.split_observation(ob.build_observation(x, t, p, v, a))
        np.testing.assert_allclose(parts["ego_state"], x, atol=1e-5)
        np.testing.assert_allclose(parts["target"], t, atol=1e-5)
        np.testing.assert_allclose(parts["obstacle_pos"], p, atol=1e-5)
        np.testing.assert_allclose(parts["obstacle_vel"], v, atol=1e-5)
        np.testing.assert_allclose(parts["prev_action"], a, atol=1e-6)


def test_observation_picks_qw_positive_and_clips_to_its_bounds() -> None:
    x = np.zeros(13)
    x[3:7] = (-1.0, 0.0, 0.0, 0.0)
    x[10] = 1e4  # a tumbling drone
    obs = ob.build_observation(x, np.zeros(3), np.ones(3), np.zeros(3), np.zeros(4))
    assert obs[6] == 1.0
    assert obs[13] == ob.OBS_HIGH[13] == 100.0
    assert np.all(obs <= ob.OBS_HIGH) and np.all(obs >= ob.OBS_LOW)


def test_rotor_speed_map_and_its_inverse() -> None:
    np.testing.assert_allclose(action_to_rpm([-1, 0, 1, 0.5], P), [0, 11000, 22000, 16500])
    rpm = np.array([0.0, P.hover_rpm, 21000.0, 22000.0])
    np.testing.assert_allclose(action_to_rpm(rpm_to_action(rpm, P), P), rpm, atol=0.01)
    with pytest.raises(ValueError, match="finite"):
        action_to_rpm([np.nan, 0, 0, 0], P)
    with pytest.raises(ValueError, match="finite"):
        rpm_to_action([np.inf, 0, 0, 0], P)


def test_attitude_map_and_its_inverse() -> None:
    cmd = action_to_attitude(np.array([1.0, -0.5, 0.25, -1.0]), P)
    assert cmd == AttitudeCommand(MAX_TILT_RAD, -0.5 * MAX_TILT_RAD, 0.25 * MAX_YAW_RATE_RADPS, 0.0)
    np.testing.assert_allclose([MAX_TILT_RAD, MAX_YAW_RATE_RADPS], np.radians([30, 200]))
    assert action_to_attitude(np.ones(4), P).thrust_n == pytest.approx(P.thrust_max_n)
    hover = AttitudeCommand(0.1, -0.2, 0.3, P.weight_n)
    back = action_to_attitude(attitude_to_action(hover, P), P)
    for field in ("roll_rad", "pitch_rad", "yaw_rate_radps", "thrust_n"):
        assert getattr(back, field) == pytest.approx(getattr(hover, field), rel=1e-6)
    with pytest.raises(ValueError, match="finite"):
        action_to_attitude([0, 0, np.nan, 0], P)
    with pytest.raises(ValueError, match="finite"):
        attitude_to_action(AttitudeCommand(0, math.inf, 0, 0), P)
    assert ControlMode("attitude") is ControlMode.ATTITUDE


def test_seed_scenario_is_the_reports() -> None:
    s = make_scenario("seed")
    assert s.start_m == (0.0, 0.0, 0.5) and s.target_m == (1.0, 1.0, 1.0)
    assert s.obstacle_start_m == (0.5, 0.5, 0.5)
    pos, vel = s.obstacle_state(3.0)
    np.testing.assert_array_equal(pos, (0.5, 0.5, 0.5))
    np.testing.assert_array_equal(vel, 0.0)


def test_overtake_obstacle_flies_ahead_slower_and_stops_clear_of_the_target() -> None:
    s = make_scenario("overtake")
    start, target = np.array(s.start_m), np.array(s.target_m)
    u = (target - start) / np.linalg.norm(target - start)
    ahead = np.array(s.obstacle_start_m) - start
    assert ahead @ u > 0.3 and np.linalg.norm(np.cross(ahead, u)) < 1e-9  # on the line, ahead
    v = np.array(s.obstacle_velocity_mps)
    assert 0.08 <= v @ u <= 0.12 and np.linalg.norm(np.cross(v, u)) < 1e-9
    assert np.linalg.norm(v) < P.velocity_bound_mps * math.sqrt(3)  # the ego can be faster
    end = np.array(s.obstacle_end_m)
    assert np.linalg.norm(end - target) > 0.3
    np.testing.assert_allclose(s.obstacle_state(s.obstacle_duration_s + 5)[0], end)
    np.testing.assert_array_equal(s.obstacle_state(s.obstacle_duration_s + 5)[1], 0.0)


def test_crossing_obstacle_crosses_the_path_at_about_2_5_s() -> None:
    s = make_scenario("crossing")
    start, target = np.array(s.start_m), np.array(s.target_m)
    u = (target - start) / np.linalg.norm(target - start)
    times = np.linspace(0, s.obstacle_duration_s, 401)
    off_line = [np.linalg.norm(np.cross(s.obstacle_state(t)[0] - start, u)) for t in times]
    t_cross = times[int(np.argmin(off_line))]
    assert min(off_line) < 1e-3 and t_cross == pytest.approx(2.5, abs=0.05)
    assert np.array(s.obstacle_velocity_mps) @ u == pytest.approx(0.0, abs=1e-12)


def test_random_scenarios_are_seeded_within_bounds_and_clear() -> None:
    a = [make_scenario("random", np.random.default_rng(3)) for _ in range(2)]
    assert a[0] == a[1]
    rng = np.random.default_rng(0)
    scenarios = [make_scenario("random", rng) for _ in range(50)]
    assert len({s.start_m for s in scenarios}) == 50
    for s in scenarios:
        for p in (s.start_m, s.target_m, s.obstacle_start_m, s.obstacle_end_m):
            assert max(abs(c) for c in p) <= 1.5 and p[2] > 0
        path = [s.obstacle_state(t)[0] for t in np.linspace(0, s.obstacle_duration_s, 50)]
        assert min(np.linalg.norm(np.array(path) - s.start_m, axis=1)) > 0.3
        assert min(np.linalg.norm(np.array(path) - s.target_m, axis=1)) > 0.3


def test_scenario_jitter_overrides_and_errors() -> None:
    rng = np.random.default_rng(0)
    s = make_scenario("overtake", rng, jitter_m=0.05)
    assert 0 < np.max(np.abs(np.subtract(s.start_m, (0.0, 0.0, 0.5)))) <= 0.05
    s = make_scenario("seed", target_m=(1.0, 0.5, 1.2))
    assert s.target_m == (1.0, 0.5, 1.2)
    with pytest.raises(ValueError, match=str(list(SCENARIO_NAMES)).replace("[", r"\[")):
        make_scenario("overtaking")
    with pytest.raises(ValueError, match="obstacle_velocity_mps"):
        make_scenario("seed", obstacle_speed=1.0)
    with pytest.raises(ValueError, match="final position"):
        Scenario((0, 0, 0.5), (1, 1, 1), (0, 0, 1), (0, 0, 1.0), 2.0)


def test_randomisation_draws_within_the_fractions() -> None:
    dr = DomainRandomization.coerce({"mass": 0.1, "cd": 0.3})
    rng = np.random.default_rng(0)
    draws = [dr.sample(P, rng) for _ in range(200)]
    masses = np.array([d.mass_kg for d in draws]) / P.mass_kg
    assert 0.9 <= masses.min() < 0.92 and 1.08 < masses.max() <= 1.1
    assert all(d.ct_n_per_rpm2 == P.ct_n_per_rpm2 for d in draws)
    assert not DomainRandomization.coerce(None).active
    with pytest.raises(ValueError, match="< 1"):
        DomainRandomization(mass=1.5)


def test_noise_and_delay_line() -> None:
    noise = ObservationNoise.coerce(0.0)
    assert not noise.active
    line: DelayLine[int] = DelayLine(2)
    line.reset(0)
    assert [line.push(k) for k in range(1, 6)] == [0, 0, 1, 2, 3]
    assert DelayLine(0).push(7) == 7


def test_stage_cost_is_the_reports_with_r_per_krpm2() -> None:
    x = np.zeros(13)
    x[3] = 1.0
    pos, att, vel, rate, ctrl = stage_cost_terms(
        x, (1, 1, 1), np.full(4, P.hover_rpm + 1000), P.hover_rpm
    )
    assert pos == pytest.approx(120 + 100 + 100) and att == vel == rate == 0.0
    assert ctrl == pytest.approx(4 * 0.8 * 1.0)
    np.testing.assert_allclose(COST_NORMALISER, 245.0)  # position cost of the seed start


def test_scene_asset_is_found() -> None:
    assert asset_path().name == "cf_overtake.xml" and asset_path().is_file()
    with pytest.raises(FileNotFoundError, match="assets"):
        asset_path("missing.xml")
