"""Take-off against what a real Crazyflie does: far from the start, heavier or lighter
than params.py, weaker motors, a battery that sags under load (the simulated link)."""

from __future__ import annotations

import numpy as np
import pytest
from doubles import GoToPolicy

from cf_overtake.envs.scenarios import make_scenario
from cf_overtake.hardware.flight import FlightConfig, Outcome, fly
from cf_overtake.hardware.link import ArmingRefusedError
from cf_overtake.hardware.references import TakeoffPlan
from cf_overtake.hardware.sim_link import SimLink, SimLinkConfig
from cf_overtake.hardware.supervisor import LowBatteryError

CONFIG = FlightConfig(threaded_policy=False, policy_timeout_s=8.0)


def _fly(scenario_name: str = "seed", config: FlightConfig = CONFIG, **sim):
    scenario = make_scenario(scenario_name)
    link = SimLink(scenario, SimLinkConfig(realtime=False, **sim))
    with link:
        result = fly(link, GoToPolicy(), scenario, config)
    return result, link


def _policy_start_s(result) -> float:
    columns = result.log.arrays()
    return float(columns["t_s"][columns["phase"] == "policy"][0])


def test_takeoff_budget_is_the_planned_climb_and_move_plus_settling_and_margin() -> None:
    plan = TakeoffPlan(np.zeros(3), np.array([1.2, -0.5, 0.5]), 0.3, 0.2)
    assert plan.climb_s == pytest.approx(1.5 * 0.5 / 0.3)
    assert plan.transit_s == pytest.approx(1.5 * 1.3 / 0.2)
    assert plan.budget_s(settle_s=1.0, margin_s=5.0) == pytest.approx(2.5 + 9.75 + 1.0 + 5.0)


def test_drone_standing_1_3_m_from_the_start_reaches_it_and_hands_over() -> None:
    # 1.5 x 0.5 / 0.3 + 1.5 x 1.3 / 0.2 + 1 s settle = 13.25 s of plan alone: a fixed
    # 15 s timeout left 1.75 s for the controller and landed a drone that was there.
    result, _ = _fly(start_offset_m=(1.3, 0.0))
    assert result.reached_target, result.reason
    assert result.outcome == Outcome.LANDED
    assert _policy_start_s(result) > 13.25


def test_takeoff_that_runs_out_of_budget_lands_and_says_why() -> None:
    config = FlightConfig(threaded_policy=False, takeoff_margin_s=0.0, settle_tolerance_m=1e-4)
    result, _ = _fly(config=config)
    assert result.outcome == Outcome.LANDED and not result.reached_target
    assert "take-off aborted" in result.reason and "budget" in result.reason
    assert "climb 2.5 s" in result.reason


@pytest.mark.parametrize(
    ("mass_scale", "motor_scale"),
    [(1.2, 1.0), (0.8, 1.0), (1.0, 0.8), (1.0, 1.2)],
    ids=["mass+20%", "mass-20%", "motors-20%", "motors+20%"],
)
def test_takeoff_reaches_hover_and_the_target_with_20_percent_thrust_error(
    mass_scale: float, motor_scale: float
) -> None:
    result, link = _fly(mass_scale=mass_scale, motor_scale=motor_scale)
    assert result.reached_target, result.reason
    assert result.outcome == Outcome.LANDED
    # The hover-thrust estimate learnt in the take-off is the drone's real need.
    assert result.hover_thrust_scale == pytest.approx(mass_scale / motor_scale, rel=0.03)
    assert _policy_start_s(result) < 10.0


def test_battery_that_would_sag_below_the_critical_voltage_under_hover_is_refused() -> None:
    # 3.40 V at rest passed a 3.2 V check, then sagged to 2.99 V in the take-off.
    with pytest.raises(LowBatteryError, match=r"3\.40 V at rest.*sag"):
        _fly(vbat_v=3.40, battery_sag_at_hover_v=0.41)


def test_battery_with_room_for_the_sag_flies() -> None:
    result, _ = _fly(vbat_v=3.9, battery_sag_at_hover_v=0.41)
    assert result.reached_target and result.counters.battery == 0


def test_simulated_locked_supervisor_refuses_and_nothing_flies() -> None:
    with pytest.raises(ArmingRefusedError, match="restart the Crazyflie"):
        _fly(supervisor_locked=True)


def test_fault_case_refused_on_the_floor_counts_as_safe() -> None:
    from cf_overtake.hardware.faults import run_fault_case

    result = run_fault_case(
        GoToPolicy(),
        make_scenario("seed"),
        "none",
        0,
        CONFIG,
        SimLinkConfig(realtime=False, supervisor_locked=True),
    )
    assert result.outcome == "refused" and result.ended == "refused" and result.safe
