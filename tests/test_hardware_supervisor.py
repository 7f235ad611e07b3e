"""The safety supervisor's verdicts: stale and frozen estimates, geofence, link, battery."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cf_overtake import quaternion as quat
from cf_overtake.hardware.link import StateEstimate
from cf_overtake.hardware.supervisor import (
    Geofence,
    LowBatteryError,
    SafetyAction,
    SafetySupervisor,
    SupervisorConfig,
)
from cf_overtake.params import DEFAULT_PARAMS


def _estimate(t: float, position=(0.0, 0.0, 0.5), raw: tuple[int, ...] | None = None):
    state = np.zeros(13)
    state[:3] = position
    state[3] = 1.0
    return StateEstimate(state, t, raw if raw is not None else (int(t * 1000),))


def _check(sup: SafetySupervisor, t: float, estimate, floor: bool = True, **kw):
    kw.setdefault("link_lost", False)
    kw.setdefault("vbat_v", 3.9)
    return sup.check(t, estimate, check_floor=floor, **kw)


def test_fresh_estimate_in_the_box_continues() -> None:
    sup = SafetySupervisor()
    assert _check(sup, 1.0, _estimate(1.0)).action == SafetyAction.CONTINUE


def test_no_estimate_for_100_ms_hovers_level_then_lands_blind_counted_once() -> None:
    sup = SafetySupervisor()
    last = _estimate(1.0)
    assert _check(sup, 1.0, last).action == SafetyAction.CONTINUE
    assert _check(sup, 1.09, last).action == SafetyAction.CONTINUE
    assert _check(sup, 1.12, last).action == SafetyAction.HOVER_LEVEL
    assert _check(sup, 1.3, last).action == SafetyAction.HOVER_LEVEL
    assert _check(sup, 1.6, last).action == SafetyAction.BLIND_LAND
    assert sup.counters.stale == 1
    assert _check(sup, 1.62, _estimate(1.62)).action == SafetyAction.CONTINUE


def test_frozen_estimator_identical_packets_count_as_stale() -> None:
    sup = SafetySupervisor()
    for k in range(10):  # new arrival times, same packet
        verdict = _check(sup, 1.0 + 0.02 * k, _estimate(1.0 + 0.02 * k, raw=(1, 2, 3)))
    assert verdict.action == SafetyAction.HOVER_LEVEL
    assert "fresh" in verdict.reason


def test_geofence_breach_lands_or_stops_if_already_low() -> None:
    sup = SafetySupervisor()
    assert _check(sup, 1.0, _estimate(1.0, (1.6, 0.0, 1.0))).action == SafetyAction.LAND
    assert _check(sup, 1.02, _estimate(1.02, (0.0, 0.0, 1.6))).action == SafetyAction.LAND
    assert _check(sup, 1.04, _estimate(1.04, (1.6, 0.0, 0.1))).action == SafetyAction.STOP
    assert sup.counters.geofence == 1  # one breach event, however many ticks


def test_floor_applies_only_when_asked_for_take_off_and_landing_pass_below() -> None:
    sup = SafetySupervisor()
    low = _estimate(1.0, (0.0, 0.0, 0.05))
    assert _check(sup, 1.0, low, floor=False).action == SafetyAction.CONTINUE
    assert _check(sup, 1.0, low, floor=True).action == SafetyAction.STOP


def test_too_fast_or_too_tilted_is_a_loss_of_control_and_lands() -> None:
    sup = SafetySupervisor()
    fast = _estimate(1.0)
    fast.state[7] = 2.0
    verdict = _check(sup, 1.0, fast)
    assert verdict.action == SafetyAction.LAND and "speed" in verdict.reason
    tilted = _estimate(1.02)
    tilted.state[3:7] = quat.from_euler(math.radians(50), 0.0, 0.0)
    verdict = _check(sup, 1.02, tilted)
    assert verdict.action == SafetyAction.LAND and "tilt" in verdict.reason
    assert sup.counters.envelope == 1


def test_link_lost_wins_over_everything() -> None:
    sup = SafetySupervisor()
    verdict = _check(sup, 1.0, _estimate(1.0, (3.0, 0.0, 1.0)), link_lost=True)
    assert verdict.action == SafetyAction.LINK_LOST
    assert sup.counters.link_lost == 1


def test_critical_battery_in_flight_lands() -> None:
    sup = SafetySupervisor()
    assert _check(sup, 1.0, _estimate(1.0), vbat_v=2.9).action == SafetyAction.LAND


@pytest.mark.parametrize("vbat", [3.1, None])
def test_low_or_unknown_battery_refuses_take_off(vbat: float | None) -> None:
    with pytest.raises(LowBatteryError, match="refusing to take off"):
        SafetySupervisor().preflight(vbat)
    SafetySupervisor().preflight(3.7)


def test_geofence_comes_from_the_report_position_bounds() -> None:
    config = SupervisorConfig.from_params(DEFAULT_PARAMS)
    assert config.geofence == Geofence(DEFAULT_PARAMS.position_bound_m, 0.1, 1.5)
    assert config.vbat_low_v == 3.2 and config.vbat_critical_v == 3.0
