"""The roll / pitch step limit on attitude setpoints: the steps stay within it, the rest
of the action is the policy's, the policy is told what was sent, and the fly path flies
any attitude policy within FlightConfig.max_tilt_step_deg."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cf_overtake.envs.actions import MAX_TILT_RAD
from cf_overtake.mpc.config import SettingsError
from cf_overtake.policies import load_policy
from cf_overtake.policies.base import PolicyDiagnostics
from cf_overtake.policies.mpc_policy import MPCPolicy
from cf_overtake.policies.tilt_step_limit import TiltStepLimit

DEG = math.degrees(MAX_TILT_RAD)  # deg per action unit


class _Asks:
    """A policy that asks for the same action every step."""

    def __init__(self, action: list[float]) -> None:
        self.action = np.asarray(action, dtype=np.float32)
        self.diagnostics = PolicyDiagnostics(extra={"own": 1})
        self.resets = 0

    def reset(self) -> None:
        self.resets += 1

    def act(self, obs: np.ndarray) -> np.ndarray:
        return self.action.copy()


def test_full_tilt_from_level_is_reached_in_steps_within_the_limit() -> None:
    limited = TiltStepLimit(_Asks([1.0, -0.5, 0.3, 0.1]), max_step_deg=8.0)
    limited.reset()
    sent = np.array([limited.act(np.zeros(1)) for _ in range(6)])
    roll_pitch = np.vstack([[0.0, 0.0], sent[:, :2]]) * DEG
    steps = np.abs(np.diff(roll_pitch, axis=0))
    assert steps.max() <= 8.0 + 1e-4
    np.testing.assert_allclose(roll_pitch[1:4, 0], [8.0, 16.0, 24.0], atol=1e-4)
    np.testing.assert_allclose(sent[-1], [1.0, -0.5, 0.3, 0.1], atol=1e-6)  # then as asked
    np.testing.assert_array_equal(sent[:, 2:], np.tile(np.float32([0.3, 0.1]), (6, 1)))
    assert limited.limited_steps == 3  # 30 deg of roll: 8 + 8 + 8 + 6
    extra = limited.diagnostics.extra
    assert extra["own"] == 1 and extra["tilt_limited_steps"] == 3
    limited.reset()  # level again: the first step is limited again
    assert limited.act(np.zeros(1))[0] * DEG == pytest.approx(8.0, abs=1e-4)


def test_a_non_finite_action_is_an_error_not_a_setpoint() -> None:
    limited = TiltStepLimit(_Asks([math.nan, 0.0, 0.0, 0.0]), max_step_deg=8.0)
    with pytest.raises(ValueError, match="finite"):
        limited.act(np.zeros(1))


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf, True, "8"])
def test_bad_limits_are_refused_naming_the_option(bad: object) -> None:
    with pytest.raises(SettingsError, match="max_tilt_step_deg"):
        load_policy("mpc", {"control": "attitude"}, max_tilt_step_deg=bad)


def test_rotor_speed_policies_have_no_tilt_setpoints() -> None:
    with pytest.raises(SettingsError, match="control='attitude'"):
        load_policy("mpc", {}, max_tilt_step_deg=8.0)


def test_the_mpc_is_told_the_limited_setpoint() -> None:
    import gymnasium as gym

    import cf_overtake  # noqa: F401  (registers the env)

    policy = load_policy("mpc", {"control": "attitude"}, max_tilt_step_deg=1.0)
    assert isinstance(policy, TiltStepLimit) and isinstance(policy.policy, MPCPolicy)
    env = gym.make("CfOvertake-v0", scenario="seed", control="attitude")
    obs, _ = env.reset(seed=0)
    policy.reset()
    for _ in range(3):
        action = policy.act(obs)
        obs, *_ = env.step(action)
    assert policy.limited_steps >= 1  # the expert starts faster than 1 deg a step
    inner = policy.policy
    roll_pitch_sent = inner._sent[-1][:2]  # what the MPC believes it sent (rad)
    np.testing.assert_allclose(roll_pitch_sent, action[:2] * MAX_TILT_RAD, atol=1e-6)
    env.close()


@pytest.mark.parametrize("limit", [8.0, None])
def test_fly_path_flies_attitude_policies_within_the_limit(limit: float | None) -> None:
    from dataclasses import replace

    from cf_overtake.hardware.flight_config import FlightConfig
    from cf_overtake.hardware.fly_args import FlyArgs
    from cf_overtake.hardware.fly_policy import load_fly_policy

    config = replace(FlightConfig(control="attitude"), max_tilt_step_deg=limit)
    policy = load_fly_policy(FlyArgs(sim=True, policy="mpc", control="attitude"), config)
    assert isinstance(policy, TiltStepLimit) == (limit is not None)
    rotor = load_fly_policy(FlyArgs(sim=True, policy="mpc", control="rotor_speeds"),
                            FlightConfig(control="rotor_speeds"))  # fmt: skip
    assert not isinstance(rotor, TiltStepLimit)


def test_fly_flag_sets_the_flight_limit_or_turns_it_off() -> None:
    from cf_overtake.hardware import app
    from cf_overtake.hardware.flight_config import FlightConfig
    from cf_overtake.hardware.fly_args import FlyArgs, parse_tilt_step

    assert parse_tilt_step("none") is None and parse_tilt_step("5") == 5.0
    for bad in ("0", "-3", "nan", "inf", "fast"):
        with pytest.raises(ValueError, match="--max-tilt-step"):
            parse_tilt_step(bad)
    default = FlightConfig().max_tilt_step_deg
    assert app._flight_config(FlyArgs(sim=True)).max_tilt_step_deg == default
    assert app._flight_config(FlyArgs(sim=True, max_tilt_step_deg=None)).max_tilt_step_deg is None


def test_onboard_flights_refuse_a_host_side_limit() -> None:
    from cf_overtake.hardware.fly_args import FlyArgs, check_args

    with pytest.raises(ValueError, match="--max-tilt-step"):
        check_args(FlyArgs(sim=True, onboard=True, policy="nn", max_tilt_step_deg=3.0))
