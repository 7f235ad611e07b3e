"""Policy -> setpoint: the attitude map, the rotor-speed prediction, the overrun fallback."""

from __future__ import annotations

import io
import math
import time

import numpy as np
import pytest

from cf_overtake.dynamics import hover_control, hover_state, rk4_step
from cf_overtake.envs.actions import AttitudeCommand, attitude_to_action, rpm_to_action
from cf_overtake.hardware.control import (
    HoverController,
    plan_attitude_command,
    predict_attitude_command,
)
from cf_overtake.hardware.policy_runner import ATTITUDE_PLAN_KEY, PolicyError, PolicyRunner
from cf_overtake.hardware.telemetry import LiveView, TickRecord
from cf_overtake.params import DEFAULT_FIRMWARE
from cf_overtake.params import DEFAULT_PARAMS as P
from cf_overtake.policies.base import PolicyDiagnostics

STEP = rk4_step(P, 0.02)
OBS = np.zeros(26, dtype=np.float32)


class PlanningPolicy:
    """Returns hover rotor speeds with a plan whose k-th control is hover + k RPM."""

    def __init__(self, sleep_s: float = 0.0, horizon: int = 20) -> None:
        self.sleep_s = sleep_s
        self.horizon = horizon
        self.calls = 0

    def reset(self) -> None:
        self.calls = 0

    def act(self, obs: np.ndarray) -> np.ndarray:
        self.calls += 1
        time.sleep(self.sleep_s)
        return rpm_to_action(hover_control(P), P)

    @property
    def diagnostics(self) -> PolicyDiagnostics:
        plan = hover_control(P) + np.arange(self.horizon)[:, None] * np.ones(4)
        return PolicyDiagnostics(compute_ms=self.sleep_s * 1e3, plan_controls=plan)


def test_hover_rotor_speeds_predict_a_level_hover_at_the_weight() -> None:
    command = predict_attitude_command(hover_state(), hover_control(P), STEP, P)
    assert command.roll_rad == pytest.approx(0.0, abs=1e-9)
    assert command.pitch_rad == pytest.approx(0.0, abs=1e-9)
    assert command.yaw_rate_radps == pytest.approx(0.0, abs=1e-9)
    assert command.thrust_n == pytest.approx(P.weight_n, rel=1e-9)


def test_faster_left_rotors_predict_a_positive_roll() -> None:
    rpm = hover_control(P) + np.array([-200.0, -200.0, 200.0, 200.0])  # M3, M4 on the left
    command = predict_attitude_command(hover_state(), rpm, STEP, P)
    assert command.roll_rad > 0 and abs(command.pitch_rad) < 1e-9


def test_predicted_rates_lead_the_setpoint_by_the_onboard_attitude_gain() -> None:
    """rate_sp = kp (angle_sp - angle): the setpoint is the predicted angle + rate / kp."""
    state = hover_state()
    state[10] = 0.5  # rolling at 0.5 rad/s
    command = predict_attitude_command(state, hover_control(P), STEP, P)
    predicted = np.asarray(STEP(state, hover_control(P))).ravel()
    roll_next = 2 * math.atan2(predicted[4], predicted[3])
    kp = DEFAULT_FIRMWARE.attitude_kp[0]
    assert command.roll_rad == pytest.approx(roll_next + predicted[10] / kp, rel=1e-6)


def test_faster_back_rotors_predict_nose_down_pitch() -> None:
    rpm = hover_control(P) + np.array([-200.0, 200.0, 200.0, -200.0])  # M2, M3 at the back
    command = predict_attitude_command(hover_state(), rpm, STEP, P)
    assert command.pitch_rad > 0


def test_hover_controller_tilts_towards_the_reference_and_carries_the_weight() -> None:
    controller = HoverController(P)
    level = controller.command(hover_state(), np.array([0.0, 0.0, 0.5]))
    assert level.thrust_n == pytest.approx(P.weight_n, rel=1e-6)
    forward = controller.command(hover_state(), np.array([0.3, 0.0, 0.5]))
    left = HoverController(P).command(hover_state(), np.array([0.0, 0.3, 0.5]))
    assert forward.pitch_rad > 0 and abs(forward.roll_rad) < 1e-9  # nose down to +x
    assert left.roll_rad < 0  # roll left (left side down) to +y


def test_plan_setpoint_is_the_attitude_a_few_stages_ahead_and_the_mean_thrust() -> None:
    states = np.array([hover_state() for _ in range(6)])
    for k in range(6):  # the plan rolls by 0.05 rad per stage
        states[k, 3:7] = [math.cos(0.025 * k), math.sin(0.025 * k), 0.0, 0.0]
    controls = hover_control(P) * np.linspace(1.0, 1.1, 5)[:, None]
    command = plan_attitude_command(states, controls, start=1, lookahead=2, params=P)
    assert command.roll_rad == pytest.approx(0.05 * 3)
    thrust = P.ct_n_per_rpm2 * np.mean(np.sum(controls[1:3] ** 2, axis=1))
    assert command.thrust_n == pytest.approx(thrust)
    assert plan_attitude_command(states, controls, start=5) is None  # plan used up


def test_attitude_mode_uses_the_env_action_map() -> None:
    class Fixed:
        def reset(self) -> None: ...
        def act(self, obs):
            return attitude_to_action(AttitudeCommand(0.1, -0.2, 0.3, 0.3), P)

        diagnostics = PolicyDiagnostics()

    step = PolicyRunner(Fixed(), "attitude", P, threaded=False).step(0, OBS, hover_state())
    assert (step.target.roll_rad, step.target.pitch_rad) == pytest.approx((0.1, -0.2), abs=1e-6)
    assert step.target.thrust_n == pytest.approx(0.3, abs=1e-6) and not step.overrun


def test_slow_policy_in_real_time_falls_back_on_the_previous_plan() -> None:
    policy = PlanningPolicy()
    runner = PolicyRunner(policy, "rotor_speeds", P, dt_s=0.02, deadline_s=0.01, threaded=True)
    try:
        first = runner.step(0, OBS, hover_state())
        assert not first.overrun
        policy.sleep_s = 0.05  # now slower than the period
        late = runner.step(3, OBS, hover_state())
        assert late.overrun and late.status == "fallback_plan"
        expected = predict_attitude_command(
            hover_state(), hover_control(P) + 3.0, STEP, P
        )  # plan_controls[3 - 0]
        assert late.target.thrust_n == pytest.approx(expected.thrust_n, rel=1e-9)
    finally:
        runner.close()


def test_attitude_plan_overrun_sends_the_previous_plans_next_command() -> None:
    class AttitudePlanner:
        sleep_s = 0.0

        def reset(self) -> None: ...
        def act(self, obs):
            time.sleep(self.sleep_s)
            return attitude_to_action(AttitudeCommand(0.0, 0.0, 0.0, P.weight_n), P)

        @property
        def diagnostics(self) -> PolicyDiagnostics:
            plan = np.array([[0.01 * k, -0.01 * k, 0.0, P.weight_n] for k in range(20)])
            return PolicyDiagnostics(extra={ATTITUDE_PLAN_KEY: plan})

    policy = AttitudePlanner()
    runner = PolicyRunner(policy, "attitude", P, deadline_s=0.005, threaded=False)
    runner.step(0, OBS, hover_state())
    policy.sleep_s = 0.01
    late = runner.step(2, OBS, hover_state())
    assert late.overrun and late.status == "fallback_plan"
    assert (late.target.roll_rad, late.target.pitch_rad) == pytest.approx((0.02, -0.02))


def test_simulated_clock_judges_the_measured_compute_time() -> None:
    policy = PlanningPolicy()
    runner = PolicyRunner(policy, "rotor_speeds", P, deadline_s=0.005, threaded=False)
    assert not runner.step(0, OBS, hover_state()).overrun
    policy.sleep_s = 0.01
    step = runner.step(1, OBS, hover_state())
    assert step.overrun and step.compute_ms >= 10.0


def test_policy_exception_becomes_policy_error() -> None:
    class Broken:
        def reset(self) -> None: ...
        def act(self, obs):
            raise ZeroDivisionError("bad")

        diagnostics = PolicyDiagnostics()

    with pytest.raises(PolicyError, match="ZeroDivisionError"):
        PolicyRunner(Broken(), "attitude", P, threaded=False).step(0, OBS, hover_state())


def test_live_view_shows_position_distances_compute_latency_and_loss() -> None:
    stream = io.StringIO()
    view = LiveView(stream=stream, rate_hz=1000.0)
    state = hover_state((0.1, 0.2, 0.5))
    view.update(
        TickRecord(
            t_s=1.0,
            phase="policy",
            state=state,
            setpoint=(1.0, 2.0, 0.0, 41000),
            obstacle_m=np.zeros(3),
            dist_target_m=1.23,
            dist_obstacle_m=0.45,
            compute_ms=1.5,
            latency_ms=15.0,
            packet_loss=0.2,
        )
    )
    view.close()
    line = stream.getvalue()
    for text in (
        "+0.10",
        "target 1.23m",
        "obstacle 0.45m",
        "compute   1.5ms",
        "latency  15.0ms",
        "loss  20%",
    ):
        assert text in line, line
