"""The simulated link: the env's MuJoCo drone behind a firmware and radio model; faults."""

from __future__ import annotations

import math

import numpy as np
import pytest
from doubles import GoToPolicy

from cf_overtake.dynamics import hover_state
from cf_overtake.envs.actions import action_to_attitude
from cf_overtake.envs.cf_overtake_env import CfOvertakeEnv
from cf_overtake.envs.realism import ObservationNoise
from cf_overtake.envs.scenarios import make_scenario
from cf_overtake.hardware.conversions import (
    ZERO_SETPOINT,
    attitude_to_setpoint,
    decode_state_estimate,
    encode_state_estimate,
)
from cf_overtake.hardware.faults import (
    FAULT_NAMES,
    fault_plan,
    run_fault_campaign,
    summary_table,
)
from cf_overtake.hardware.flight import FlightConfig, Outcome, fly
from cf_overtake.hardware.sim_link import FaultPlan, RadioModel, SimLink, SimLinkConfig
from cf_overtake.params import DEFAULT_FIRMWARE, DEFAULT_PARAMS

SCENARIO = make_scenario("seed")
HOVER = attitude_to_setpoint(0.0, 0.0, 0.0, DEFAULT_PARAMS.weight_n * 1.3)  # climbs


def _link(**kw) -> SimLink:
    return SimLink(SCENARIO, SimLinkConfig(realtime=False, **kw))


def _stream(link: SimLink, setpoint, seconds: float) -> None:
    for _ in range(int(round(seconds / 0.02))):
        link.send_setpoint(setpoint)
        link.sleep_until(link.now() + 0.02)


def test_drone_starts_on_the_floor_below_the_start_and_estimates_arrive() -> None:
    with _link() as link:
        link.sleep_until(0.1)
        estimate = link.latest_estimate()
        assert estimate is not None and link.battery_voltage() == 3.9
        np.testing.assert_allclose(estimate.state[:2], SCENARIO.start_m[:2], atol=0.01)
        assert estimate.state[2] < 0.05


def test_estimate_is_the_true_state_through_the_real_decoder() -> None:
    radio = RadioModel(uplink_latency_s=0.0, downlink_latency_s=0.0, jitter_s=0.0)
    link = _link(radio=radio, estimator_noise=ObservationNoise())  # no noise, no latency
    with link:
        link.arm()
        link.send_setpoint(ZERO_SETPOINT)
        _stream(link, HOVER, 0.6)
        estimate = link.latest_estimate()
        t, truth, _ = min(link.history, key=lambda h: abs(h[0] - estimate.received_s))
        assert t == pytest.approx(estimate.received_s)
        expected = decode_state_estimate(encode_state_estimate(truth))
        np.testing.assert_array_equal(estimate.state, expected)
        assert estimate.state[2] > 0.05  # it flew


def test_flying_through_the_wire_conversions_is_the_env_attitude_mode() -> None:
    """The same actions, through attitude_to_setpoint and the simulated firmware's
    reading of the wire, give the env's attitude-mode trajectory: signs and units agree."""
    env = CfOvertakeEnv(control="attitude")
    obs, _ = env.reset(seed=0)
    radio = RadioModel(uplink_latency_s=0.0, downlink_latency_s=0.0, jitter_s=0.0)
    with _link(radio=radio, estimator_noise=ObservationNoise()) as link:
        link.arm()
        link.send_setpoint(ZERO_SETPOINT)
        link.run_for(0.02)
        link.place(hover_state(env.unwrapped.scenario.start_m))
        t0 = link.now()
        for k in range(60):
            action = np.array(
                [
                    0.3 * math.sin(0.2 * k),
                    0.2 * math.cos(0.15 * k),
                    0.2 * math.sin(0.1 * k),
                    -0.05 + 0.05 * math.sin(0.3 * k),
                ],
                dtype=np.float32,
            )
            cmd = action_to_attitude(action, DEFAULT_PARAMS)
            link.send_setpoint(
                attitude_to_setpoint(cmd.roll_rad, cmd.pitch_rad, cmd.yaw_rate_radps, cmd.thrust_n)
            )
            link.sleep_until(t0 + 0.02 * (k + 1))
            obs, *_ = env.step(action)
        np.testing.assert_allclose(link.true_state()[:3], obs[:3], atol=1e-5)
        np.testing.assert_allclose(link.true_state()[3:7], obs[6:10], atol=1e-5)
        assert np.linalg.norm(obs[:3] - env.unwrapped.scenario.start_m) > 0.1  # it moved


def test_thrust_stays_locked_until_one_zero_setpoint() -> None:
    with _link() as link:
        link.arm()
        _stream(link, HOVER, 0.5)
        assert link.true_state()[2] < 0.02  # locked: still on the floor
        link.send_setpoint(ZERO_SETPOINT)
        _stream(link, HOVER, 0.5)
        assert link.true_state()[2] > 0.05


def test_motors_need_arming() -> None:
    with _link() as link:
        link.send_setpoint(ZERO_SETPOINT)
        _stream(link, HOVER, 0.5)
        assert link.true_state()[2] < 0.02


def test_watchdog_levels_after_half_a_second_and_stops_after_two() -> None:
    with _link() as link:
        link.arm()
        link.send_setpoint(ZERO_SETPOINT)
        tilted = attitude_to_setpoint(math.radians(10), 0.0, 0.0, DEFAULT_PARAMS.weight_n * 1.2)
        _stream(link, tilted, 0.6)
        link.run_for(DEFAULT_FIRMWARE.watchdog_level_s + 0.3)
        roll = 2 * math.asin(link.true_state()[4])
        assert abs(roll) < math.radians(2)  # levelled, still flying
        assert link.motors_enabled
        link.run_for(DEFAULT_FIRMWARE.watchdog_lock_s)
        assert not link.motors_enabled


def test_notify_alone_also_leaves_the_motors_off() -> None:
    """If the stop setpoint is lost, notify-setpoint-stop still ends the stream."""
    with _link() as link:
        link.arm()
        link.send_setpoint(ZERO_SETPOINT)
        _stream(link, HOVER, 0.4)
        link._send_up("notify")
        link.run_for(0.05)
        assert not link.motors_enabled


def test_stop_then_notify_cuts_the_motors_and_locks_the_thrust() -> None:
    with _link() as link:
        link.arm()
        link.send_setpoint(ZERO_SETPOINT)
        _stream(link, HOVER, 0.4)
        link.send_stop()
        link.run_for(0.05)
        assert not link.motors_enabled
        _stream(link, HOVER, 0.2)  # locked again until a zero setpoint
        assert not link.motors_enabled


def test_uplink_latency_delays_the_setpoint() -> None:
    radio = RadioModel(uplink_latency_s=0.1, jitter_s=0.0)
    with _link(radio=radio) as link:
        link.arm()
        link.send_setpoint(ZERO_SETPOINT)
        link.sleep_until(0.2)
        link.send_setpoint(HOVER)
        link.run_for(0.09)
        assert not link.motors_enabled
        link.run_for(0.02)
        assert link.motors_enabled


def test_packet_loss_shows_in_the_link_stats() -> None:
    with _link(faults=FaultPlan(packet_loss=0.2)) as link:
        _stream(link, ZERO_SETPOINT, 2.0)
        stats = link.stats()
        assert stats.packet_loss == pytest.approx(0.2, abs=0.1)
        assert stats.latency_ms == pytest.approx(15.0)
        assert stats.estimates_received < 0.9 * 100


def test_link_drop_is_reported_as_lost_after_the_detection_time() -> None:
    with _link(faults=FaultPlan(link_drop_at_s=0.5)) as link:
        link.sleep_until(0.7)
        assert not link.link_lost
        link.sleep_until(0.85)
        assert link.link_lost


def test_frozen_estimator_repeats_the_same_packet() -> None:
    with _link(faults=FaultPlan(freeze_estimator_at_s=0.2)) as link:
        link.sleep_until(0.4)
        first = link.latest_estimate()
        link.sleep_until(0.6)
        later = link.latest_estimate()
        assert later.received_s > first.received_s and later.raw == first.raw


def test_a_flight_in_simulation_reaches_the_target_and_lands() -> None:
    with _link() as link:
        result = fly(link, GoToPolicy(), SCENARIO, FlightConfig(threaded_policy=False))
        link.run_for(1.0)
        assert result.outcome == Outcome.LANDED and result.reached_target
        assert not link.motors_enabled
        np.testing.assert_allclose(link.true_state()[:2], SCENARIO.target_m[:2], atol=0.1)
        true_z = np.array([s[2] for _, s, _ in link.history])
        assert true_z.max() < 1.1


def test_fault_plans_are_named_and_unknown_names_listed() -> None:
    rng = np.random.default_rng(0)
    assert fault_plan("packet_loss", rng)[0].packet_loss == 0.2
    assert fault_plan("latency_spike", rng)[0].latency_spike_s == 0.1
    with pytest.raises(ValueError, match="frozen_estimator"):
        fault_plan("solar_flare", rng)


@pytest.mark.slow
def test_every_fault_ends_landed_or_stopped_without_geofence_breach() -> None:
    results = run_fault_campaign(
        GoToPolicy(),
        SCENARIO,
        FAULT_NAMES,
        seeds=[0, 1],
        flight_config=FlightConfig(threaded_policy=False, policy_timeout_s=8.0),
    )
    table = summary_table(results)
    assert all(r.safe for r in results), table
    assert {r.ended for r in results if r.fault == "link_drop"} == {"stopped"}
    assert all(r.reached_target for r in results if r.fault in ("none", "packet_loss"))
    assert not any(r.breach_after_loop for r in results if r.fault != "link_drop")
    assert "10/10 cases ended safely" in table
