"""The shared physical maps (cf_overtake.envs.actions): each map and its inverse agree,
and each map is the physics it claims (end points, hover, frame rotation)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cf_overtake.envs.actions import (
    action_to_rpm,
    heading_to_world,
    motor_command_to_thrust,
    rpm_per_action_unit,
    rpm_to_action,
    thrust_to_motor_command,
    world_to_heading,
)
from cf_overtake.params import DEFAULT_FIRMWARE, DEFAULT_PARAMS, FirmwareParams

P = DEFAULT_PARAMS
RNG = np.random.default_rng(12)


def test_action_to_rpm_and_back_round_trip_on_random_actions() -> None:
    a = RNG.uniform(-1.0, 1.0, size=(100, 4))
    for row in a:
        assert rpm_to_action(action_to_rpm(row, P), P) == pytest.approx(row, abs=1e-6)
    rpm = RNG.uniform(0.0, P.rpm_max, size=4)
    assert action_to_rpm(rpm_to_action(rpm, P), P) == pytest.approx(rpm, rel=1e-6)


def test_action_end_points_are_stopped_rotors_and_the_speed_limit() -> None:
    assert action_to_rpm(np.full(4, -1.0), P) == pytest.approx(np.zeros(4))
    assert action_to_rpm(np.ones(4), P) == pytest.approx(np.full(4, P.rpm_max))
    # One action unit is half the range: the scale that turns action errors into RPM.
    diff = action_to_rpm(np.full(4, 0.5), P) - action_to_rpm(np.full(4, -0.5), P)
    assert diff == pytest.approx(np.full(4, rpm_per_action_unit(P)))


def test_action_to_rpm_maps_batches_row_by_row() -> None:
    a = RNG.uniform(-1.0, 1.0, size=(7, 4))
    batch = action_to_rpm(a, P)
    assert batch.shape == (7, 4)
    for row, out in zip(a, batch, strict=True):
        assert out == pytest.approx(action_to_rpm(row, P))


@pytest.mark.parametrize("firmware", [DEFAULT_FIRMWARE, FirmwareParams(motor_thrust_max_n=0.15)])
def test_thrust_to_motor_command_and_back_round_trip(firmware: FirmwareParams) -> None:
    for thrust_n in RNG.uniform(0.0, 0.6, size=20):
        cmd = thrust_to_motor_command(float(thrust_n), firmware)
        assert motor_command_to_thrust(cmd, firmware) == pytest.approx(thrust_n, rel=1e-12)


def test_full_scale_command_on_all_four_motors_is_four_times_the_motor_maximum() -> None:
    fw = DEFAULT_FIRMWARE
    assert motor_command_to_thrust(fw.thrust_cmd_max, fw) == pytest.approx(
        4.0 * fw.motor_thrust_max_n
    )
    # Hover of a 27 g drone with 0.12 N motors: 0.265 N / 0.48 N of 65535.
    hover_cmd = thrust_to_motor_command(P.weight_n, fw)
    assert hover_cmd == pytest.approx(P.weight_n / (4 * fw.motor_thrust_max_n) * 65535)
    assert fw.thrust_cmd_min_active < hover_cmd < fw.thrust_cmd_clip


def test_the_wire_command_is_the_shared_map_rounded_and_clipped() -> None:
    from cf_overtake.hardware.conversions import command_to_thrust, thrust_to_command

    for thrust_n in (0.05, P.weight_n, 0.4):
        exact = thrust_to_motor_command(thrust_n)
        assert thrust_to_command(thrust_n) == round(exact)
        assert command_to_thrust(thrust_to_command(thrust_n)) == pytest.approx(
            motor_command_to_thrust(round(exact))
        )


def test_the_attitude_controller_uses_the_shared_thrust_map() -> None:
    from cf_overtake.envs.attitude_controller import AttitudeController

    ctrl = AttitudeController(P, DEFAULT_FIRMWARE, 0.002)
    assert ctrl.thrust_to_command(P.weight_n) == pytest.approx(
        thrust_to_motor_command(P.weight_n, DEFAULT_FIRMWARE)
    )


def test_world_to_heading_and_back_round_trip() -> None:
    for x, y, yaw in RNG.uniform(-3.0, 3.0, size=(50, 3)):
        f, left = world_to_heading(x, y, yaw)
        assert heading_to_world(f, left, yaw) == pytest.approx((x, y), abs=1e-12)
        assert math.hypot(f, left) == pytest.approx(math.hypot(x, y))


def test_heading_frame_follows_the_yaw() -> None:
    assert world_to_heading(1.0, 0.0, 0.0) == pytest.approx((1.0, 0.0))
    # Facing +y (yaw 90 deg, counter-clockwise): world +y is forward, world +x is right.
    assert world_to_heading(0.0, 1.0, math.pi / 2) == pytest.approx((1.0, 0.0), abs=1e-12)
    assert world_to_heading(1.0, 0.0, math.pi / 2) == pytest.approx((0.0, -1.0), abs=1e-12)
