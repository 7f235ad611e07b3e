"""The Crazyflie app's own behaviour, its C built for the host against a test double of
the firmware (cf_overtake/onboard/app/host) and driven tick by tick.

Pinned: take-off to the start height, hand-over to the policy once settled with a fresh
obstacle; the policy's setpoint is the one a host's send_setpoint would give for the
same observation, decoded as the firmware does (pitch and yaw-rate signs); with no
obstacle update the app holds where it is, then lands at the flight's landing speed and
stops the motors itself; updates coming back resume the policy; a land packet lands.
Skipped without gcc.
"""

from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np
import pytest

from cf_overtake.hardware.flight_config import FlightConfig
from cf_overtake.hardware.supervisor import SupervisorConfig
from cf_overtake.onboard import OnboardModel
from cf_overtake.onboard.app import (
    AppCommand,
    build_app_host_library,
    encode_obstacle_packet,
    export_app,
)
from cf_overtake.onboard.host import find_compiler
from cf_overtake.onboard.host_app import MODE_ABS, MODE_DISABLE, MODE_VELOCITY
from cf_overtake.onboard.host_app import _Setpoint as Setpoint

pytestmark = pytest.mark.skipif(
    find_compiler("gcc") is None,
    reason="gcc is not installed (apt-get install gcc): the app's logic is not checked",
)

PERIOD_MS = 20
IDLE, TAKEOFF, POLICY, HOLD, LAND, DONE = range(6)


class App:
    """The app library: its estimate, packets, params, logs and last setpoint."""

    def __init__(self, library: Path) -> None:
        self.lib = ctypes.CDLL(str(library))
        self.lib.cfo_host_run.argtypes = [ctypes.c_uint32]
        self.lib.cfo_host_run.restype = ctypes.c_uint32
        self.estimate = (ctypes.c_float * 16).in_dll(self.lib, "cfo_host_estimate")
        self.setpoint = Setpoint.in_dll(self.lib, "cfo_host_setpoint")
        self.relaxed = ctypes.c_uint32.in_dll(self.lib, "cfo_host_relaxed")
        params, logs = (ctypes.c_void_p * 8)(), (ctypes.c_void_p * 8)()
        assert self.lib.cfo_host_param_cfo(params, None, None) == 5
        assert self.lib.cfo_host_log_cfo(logs, None, None) == 4
        self.target = ctypes.cast(params[0], ctypes.POINTER(ctypes.c_float * 3)).contents
        self.start_z = ctypes.c_float.from_address(params[3])
        self.start = ctypes.c_uint8.from_address(params[4])
        self.phase = ctypes.c_uint8.from_address(logs[0])
        self.sequence = 0
        self.t_ms = 0
        self.set_state([0.0, 0.0, 0.0])

    def set_state(self, pos_m: list[float], vel_mps: tuple = (0, 0, 0), quat=(1, 0, 0, 0)) -> None:
        values = [*pos_m, *vel_mps, *quat, 0.0, 0.0, 0.0]
        for i, v in enumerate(values):
            self.estimate[i] = v

    def obstacle(
        self, pos_m=(1.0, 1.0, 0.5), vel_mps=(0.0, 0.0, 0.0), command=AppCommand.OBSTACLE
    ) -> None:
        self.sequence = (self.sequence + 1) % 256
        raw = encode_obstacle_packet(self.sequence, pos_m, vel_mps, command)
        assert self.lib.cfo_host_push_packet(raw, len(raw)) == 1

    def run(self, ms: int, *, obstacle: bool) -> None:
        """Advance ``ms`` of firmware time, one control period at a time, with an
        obstacle packet before each (``obstacle``) or none."""
        for _ in range(ms // PERIOD_MS):
            if obstacle:
                self.obstacle()
            self.t_ms += PERIOD_MS
            self.lib.cfo_host_run(self.t_ms)


def _model() -> OnboardModel:
    rng = np.random.default_rng(3)
    sizes = [30, 16, 16, 4]
    pairs = zip(sizes[:-1], sizes[1:], strict=True)
    weights = tuple(rng.normal(0, 0.3, (b, a)) for a, b in pairs)
    biases = tuple(rng.normal(0, 0.1, b) for b in sizes[1:])
    return OnboardModel(weights, biases, np.zeros(30), np.ones(30), "canonical", 0)


@pytest.fixture
def app(tmp_path: Path) -> App:
    model = _model()
    export_app(model, tmp_path / "app", control_dt_s=PERIOD_MS / 1000)
    return App(build_app_host_library(tmp_path / "app", tmp_path / "libapp.so"))


def _fly_to_policy(app: App) -> None:
    """Take off (the estimate jumps to the start height), settle with a fresh obstacle,
    and return at the tick the app hands over to the policy."""
    flight = FlightConfig()
    app.target[:] = (1.0, 0.0, 0.5)
    app.start_z.value = 0.5
    app.start.value = 1
    app.run(100, obstacle=False)
    assert app.phase.value == TAKEOFF and list(app.setpoint.mode)[:3] == [MODE_ABS] * 3
    assert 0.0 < app.setpoint.position.z < 0.1  # climbing from the floor
    app.set_state([0.0, 0.0, 0.5])
    budget_ms = int(1000 * (0.5 / flight.takeoff_speed_mps + flight.settle_s)) + 200
    for _ in range(budget_ms // PERIOD_MS):
        app.run(PERIOD_MS, obstacle=True)
        if app.phase.value == POLICY:
            return
    raise AssertionError(f"no hand-over to the policy within {budget_ms} ms")


def test_policy_setpoints_are_send_setpoints_as_the_firmware_decodes_them(app: App) -> None:
    from cf_overtake.envs.actions import AttitudeCommand, action_to_attitude, attitude_to_action
    from cf_overtake.envs.observation import build_observation
    from cf_overtake.hardware.conversions import attitude_to_setpoint
    from cf_overtake.params import DEFAULT_FIRMWARE, DEFAULT_PARAMS
    from cf_overtake.policies.student import StudentNetwork

    model = _model()
    net = StudentNetwork.from_layers(list(model.weights), list(model.biases), model.mean,
                                     model.inv_std, "canonical")  # fmt: skip
    _fly_to_policy(app)
    state = np.array([0, 0, 0.5, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0], float)
    previous = attitude_to_action(AttitudeCommand(0, 0, 0, DEFAULT_PARAMS.weight_n),
                                  DEFAULT_PARAMS)  # fmt: skip
    for _ in range(3):  # each step reads the action of the one before
        app.run(PERIOD_MS, obstacle=True)
        obs = build_observation(state, np.array(app.target[:]), np.array([1.0, 1.0, 0.5]),
                                np.zeros(3), previous)  # fmt: skip
        action = net(obs)
        c = action_to_attitude(action, DEFAULT_PARAMS)
        roll, pitch, yaw_rate, thrust = attitude_to_setpoint(
            c.roll_rad, c.pitch_rad, c.yaw_rate_radps, c.thrust_n).as_args()  # fmt: skip
        sp = app.setpoint
        assert list(sp.mode)[:6] == [MODE_DISABLE] * 3 + [MODE_ABS, MODE_ABS, MODE_VELOCITY]
        assert sp.attitude.r == pytest.approx(roll, abs=1e-3)
        assert sp.attitude.p == pytest.approx(-pitch, abs=1e-3)  # cflib negates the pitch
        assert sp.attitudeRate.y == pytest.approx(-yaw_rate, abs=1e-3)  # the firmware negates
        expected = thrust if thrust >= DEFAULT_FIRMWARE.thrust_cmd_min_active else 0
        assert abs(sp.thrust - expected) <= 1
        previous = action


def test_stale_obstacle_holds_then_lands_and_stops_the_motors(app: App) -> None:
    flight, supervisor = FlightConfig(), SupervisorConfig()
    _fly_to_policy(app)
    app.run(200, obstacle=True)
    app.set_state([0.2, -0.1, 0.6])
    app.run(int(1000 * supervisor.stale_after_s) + 2 * PERIOD_MS, obstacle=False)
    assert app.phase.value == HOLD
    assert list(app.setpoint.mode)[:3] == [MODE_ABS] * 3
    assert (app.setpoint.position.x, app.setpoint.position.y) == pytest.approx((0.2, -0.1))
    assert app.setpoint.position.z == pytest.approx(0.6)
    app.run(int(1000 * supervisor.blind_land_after_s), obstacle=False)
    assert app.phase.value == LAND
    z0 = app.setpoint.position.z
    app.run(200, obstacle=False)
    descent = (z0 - app.setpoint.position.z) / 0.2
    assert descent == pytest.approx(flight.landing_speed_mps, rel=1e-3)
    assert app.relaxed.value == 0
    app.set_state([0.2, -0.1, 0.01])  # on the floor
    app.run(2 * PERIOD_MS, obstacle=False)
    assert app.phase.value == DONE
    assert app.setpoint.thrust == 0 and list(app.setpoint.mode) == [MODE_DISABLE] * 7
    assert app.relaxed.value == 1


def test_updates_coming_back_resume_the_policy_and_a_land_packet_lands(app: App) -> None:
    _fly_to_policy(app)
    app.run(200, obstacle=False)
    assert app.phase.value == HOLD
    app.run(2 * PERIOD_MS, obstacle=True)
    assert app.phase.value == POLICY
    app.obstacle(command=AppCommand.LAND)
    app.run(PERIOD_MS, obstacle=False)
    assert app.phase.value == LAND
