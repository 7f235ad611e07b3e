"""The one place of unit and sign conversions: setpoints to cflib, stateEstimateZ to the model."""

from __future__ import annotations

import math
import struct
from unittest.mock import MagicMock

import numpy as np
import pytest
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.commander import Commander
from cflib.crazyflie.log import LogConfig
from cflib.utils.encoding import compress_quaternion

from cf_overtake import quaternion as quat
from cf_overtake.hardware.conversions import (
    STATE_ESTIMATE_VARIABLES,
    AttitudeSetpoint,
    attitude_to_setpoint,
    command_to_thrust,
    decode_state_estimate,
    encode_state_estimate,
    log_block_size_bytes,
    setpoint_to_attitude,
    thrust_to_command,
)
from cf_overtake.params import DEFAULT_FIRMWARE, DEFAULT_PARAMS, FirmwareParams

G = "stateEstimateZ"


def _packet(**values: int) -> dict[str, int]:
    base = {name: 0 for name, _ in STATE_ESTIMATE_VARIABLES}
    base[f"{G}.quat"] = 0xC0000000  # compressed identity: largest component w (index 3)
    base.update({f"{G}.{k}": v for k, v in values.items()})
    return base


def test_thrust_map_hover_of_29_g_is_about_38800_as_derived_in_facts() -> None:
    assert thrust_to_command(0.029 * 9.81) == pytest.approx(38_800, abs=100)


def test_thrust_map_hover_of_the_model_and_its_inverse() -> None:
    cmd = thrust_to_command(DEFAULT_PARAMS.weight_n)
    assert cmd == round(DEFAULT_PARAMS.weight_n / (4 * 0.12) * 65535)
    assert command_to_thrust(cmd) == pytest.approx(DEFAULT_PARAMS.weight_n, rel=1e-4)


def test_thrust_map_constant_is_the_firmware_parameter() -> None:
    older = FirmwareParams(motor_thrust_max_n=0.1125)
    assert thrust_to_command(0.3, older) > thrust_to_command(0.3, DEFAULT_FIRMWARE)
    assert command_to_thrust(thrust_to_command(0.3, older), older) == pytest.approx(0.3, rel=1e-4)


def test_thrust_map_clips_like_the_firmware() -> None:
    assert thrust_to_command(-1.0) == 0
    assert thrust_to_command(10.0) == DEFAULT_FIRMWARE.thrust_cmd_clip == 60000
    assert command_to_thrust(999) == 0.0  # firmware: < 1000 is 0
    assert command_to_thrust(65535) == command_to_thrust(60000)
    with pytest.raises(ValueError, match="finite"):
        thrust_to_command(float("nan"))


def test_setpoint_units_and_signs() -> None:
    sp = attitude_to_setpoint(math.radians(10), math.radians(5), math.radians(30), 0.3)
    assert sp.roll_deg == pytest.approx(10.0)
    assert sp.pitch_deg == pytest.approx(5.0)  # right-handed pitch passed as is
    assert sp.yaw_rate_dps == pytest.approx(-30.0)  # the firmware negates yaw rate
    assert isinstance(sp.thrust, int) and 0 < sp.thrust < 65536


def test_setpoint_round_trip_through_what_the_firmware_does() -> None:
    rng = np.random.default_rng(0)
    for _ in range(50):
        roll, pitch = rng.uniform(-0.5, 0.5, 2)
        rate, thrust = rng.uniform(-3, 3), rng.uniform(0.05, 0.4)
        back = setpoint_to_attitude(attitude_to_setpoint(roll, pitch, rate, thrust))
        assert back[:3] == pytest.approx((roll, pitch, rate), abs=1e-12)
        assert back[3] == pytest.approx(thrust, abs=4 * 0.12 / 65535)


def test_positive_pitch_goes_on_the_wire_negated_as_the_firmware_expects() -> None:
    """cflib packs -pitch; the firmware's legacy pitch (nose up +) then equals that."""
    cf = MagicMock(spec=Crazyflie)
    commander = Commander(cf)
    sp = attitude_to_setpoint(0.0, math.radians(8), 0.0, 0.3)  # nose down: fly to +x
    commander.send_setpoint(*sp.as_args())
    packet = cf.send_packet.call_args.args[0]
    roll, wire_pitch, yawrate, thrust = struct.unpack("<fffH", packet.data)
    assert wire_pitch == pytest.approx(-8.0)
    assert thrust == sp.thrust


def test_nose_down_pitch_tilts_thrust_towards_plus_x() -> None:
    """The sign of the pitch we send is the model's: its thrust points forward."""
    q = quat.from_euler(0.0, math.radians(8), 0.0)
    thrust_dir = quat.rotation_matrix(q) @ np.array([0.0, 0.0, 1.0])
    assert thrust_dir[0] > 0.1


def test_known_packet_decodes_to_known_state() -> None:
    state = decode_state_estimate(
        _packet(x=1000, y=-500, z=500, vx=100, vy=-200, vz=50,
                rateRoll=100, ratePitch=200, rateYaw=-300)
    )  # fmt: skip
    np.testing.assert_allclose(state[:3], [1.0, -0.5, 0.5])
    np.testing.assert_allclose(state[3:7], [1, 0, 0, 0])
    np.testing.assert_allclose(state[7:10], [0.1, -0.2, 0.05])  # level: body = world
    np.testing.assert_allclose(state[10:13], [0.1, -0.2, -0.3])  # ratePitch = -gyro.y


def test_world_velocity_is_rotated_into_the_body_frame() -> None:
    q_yaw90 = quat.from_euler(0.0, 0.0, math.pi / 2)  # body x points to world +y
    comp = compress_quaternion([q_yaw90[1], q_yaw90[2], q_yaw90[3], q_yaw90[0]])
    state = decode_state_estimate(_packet(vy=250, quat=comp))
    np.testing.assert_allclose(state[7:10], [0.25, 0.0, 0.0], atol=2e-3)
    np.testing.assert_allclose(state[3:7], q_yaw90, atol=2e-3)


def test_encode_then_decode_round_trip_within_quantisation() -> None:
    rng = np.random.default_rng(1)
    for _ in range(200):
        q = quat.normalize(rng.normal(size=4))
        state = np.concatenate(
            [rng.uniform(-1.5, 1.5, 3), q, rng.uniform(-0.3, 0.3, 3), rng.uniform(-1, 1, 3)]
        )
        back = decode_state_estimate(encode_state_estimate(state))
        np.testing.assert_allclose(back[:3], state[:3], atol=1.01e-3)
        assert min(np.linalg.norm(back[3:7] - q), np.linalg.norm(back[3:7] + q)) < 3e-3
        np.testing.assert_allclose(back[7:10], state[7:10], atol=3e-3)
        np.testing.assert_allclose(back[10:13], state[10:13], atol=1.01e-3)


def test_encoder_saturates_int16_instead_of_wrapping() -> None:
    state = np.zeros(13)
    state[3] = 1.0
    state[0] = 40.0  # 40 000 mm does not fit in int16
    assert encode_state_estimate(state)[f"{G}.x"] == 32767


def test_decoder_names_a_missing_variable() -> None:
    packet = _packet()
    del packet[f"{G}.rateYaw"]
    with pytest.raises(ValueError, match="rateYaw"):
        decode_state_estimate(packet)


def test_state_log_block_is_22_bytes_and_fits_one_block() -> None:
    assert log_block_size_bytes(STATE_ESTIMATE_VARIABLES) == 22 <= LogConfig.MAX_LEN == 26


def test_setpoint_args_are_in_send_setpoint_order() -> None:
    assert AttitudeSetpoint(1.0, 2.0, 3.0, 4).as_args() == (1.0, 2.0, 3.0, 4)
