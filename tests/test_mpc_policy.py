"""The MPC expert flying CfOvertake-v0 (MuJoCo plant) through the policy interface."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import cf_overtake  # noqa: F401  (registers the env)
from cf_overtake.mpc.solution import BackendSolution
from cf_overtake.policies import Policy, load_policy
from cf_overtake.policies.mpc_policy import MPCPolicy

ENV = {"scenario": "seed", "action_delay_steps": 1}


@pytest.fixture(scope="module")
def policy() -> MPCPolicy:
    p = load_policy("mpc", ENV)
    assert isinstance(p, MPCPolicy) and isinstance(p, Policy)
    return p


def _fly(env: gym.Env, policy: MPCPolicy, steps: int, seed: int = 3) -> tuple[dict, float, list]:
    obs, info = env.reset(seed=seed)
    policy.reset()
    min_sep, statuses = info["separation_m"], []
    for _ in range(steps):
        obs, _, terminated, truncated, info = env.step(policy.act(obs))
        statuses.append(policy.diagnostics.status)
        min_sep = min(min_sep, info["separation_m"])
        if terminated or truncated:
            break
    return info, min_sep, statuses


def test_short_mujoco_episode_reaches_target_without_collision(policy: MPCPolicy) -> None:
    """Seed scenario, one step of action delay, 5 % heavier drone: success in < 6 s."""
    env = gym.make("CfOvertake-v0", **ENV, randomize={"mass": 0.05}, start_jitter_m=0.03)
    info, min_sep, statuses = _fly(env, policy, 300)
    assert info["is_success"] and not info["collision"]
    assert min_sep >= env.unwrapped.params.safety_radius_m
    assert set(statuses) == {"ok"}


def test_moving_obstacle_overtake_is_flown_clear(policy: MPCPolicy) -> None:
    env = gym.make("CfOvertake-v0", scenario="overtake", action_delay_steps=1)
    info, min_sep, _ = _fly(env, policy, 350)
    assert info["is_success"]
    assert min_sep >= env.unwrapped.params.safety_radius_m


def test_disturbance_estimate_finds_a_heavier_drone() -> None:
    """Mass +10 %: hovering needs ~0.9 m/s^2 more; the estimate's z part goes negative."""
    from cf_overtake.params import DEFAULT_PARAMS

    heavy = DEFAULT_PARAMS.scaled(mass_kg=1.1)
    env = gym.make("CfOvertake-v0", scenario="seed", params=heavy)
    p = MPCPolicy(env=None)  # the nominal model
    obs, _ = env.reset(seed=0, options={"target_m": (0.0, 0.0, 0.5)})
    p.reset()
    for _ in range(100):
        obs, *_ = env.step(p.act(obs))
    expected = -DEFAULT_PARAMS.gravity_mps2 * (1 - 1 / 1.1)
    assert p.disturbance_mps2[2] == pytest.approx(expected, abs=0.15)


def test_injected_solver_failure_mid_episode_falls_back_and_continues(
    policy: MPCPolicy, monkeypatch: pytest.MonkeyPatch
) -> None:
    env = gym.make("CfOvertake-v0", **ENV)
    obs, _ = env.reset(seed=1)
    policy.reset()
    for _ in range(40):
        obs, *_ = env.step(policy.act(obs))
    real = policy.mpc.backend.solve
    failing = lambda *a, **k: BackendSolution(False, np.zeros((21, 13)), np.zeros((20, 4)), 1)  # noqa: E731
    monkeypatch.setattr(policy.mpc.backend, "solve", failing)
    statuses = []
    for _ in range(3):
        action = policy.act(obs)
        assert np.all(np.isfinite(action)) and np.all(np.abs(action) <= 1)
        statuses.append(policy.diagnostics.status)
        obs, _, terminated, _, info = env.step(action)
        assert not terminated
    assert statuses == ["fallback_shift"] * 3
    monkeypatch.setattr(policy.mpc.backend, "solve", real)
    for _ in range(200):
        obs, _, terminated, truncated, info = env.step(policy.act(obs))
        if terminated or truncated:
            break
    assert info["is_success"]


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_observation_with_nan_or_inf_gets_a_clear_error(policy: MPCPolicy, bad: float) -> None:
    obs = np.zeros(26, dtype=np.float32)
    obs[6] = 1.0
    obs[4] = bad
    with pytest.raises(ValueError, match="finite"):
        policy.act(obs)


def test_wrong_observation_shape_gets_a_clear_error(policy: MPCPolicy) -> None:
    with pytest.raises(ValueError, match="26"):
        policy.act(np.zeros(13, dtype=np.float32))


def test_privileged_prediction_needs_the_scenario() -> None:
    p = load_policy("mpc", ENV, obstacle_prediction="privileged")
    env = gym.make("CfOvertake-v0", **ENV)
    obs, _ = env.reset(seed=0)
    with pytest.raises(RuntimeError, match="set_scenario"):
        p.act(obs)
    p.set_scenario(env.unwrapped.scenario)
    assert np.all(np.isfinite(p.act(obs)))


def test_unknown_policy_and_prediction_names_are_clear_errors() -> None:
    with pytest.raises(ValueError, match="mpc"):
        load_policy("transformer", ENV)
    with pytest.raises(ValueError, match="constant_velocity"):
        load_policy("mpc", ENV, obstacle_prediction="oracle")


@pytest.mark.parametrize("scenario", ["seed", "overtake"])
def test_attitude_mode_is_flown_with_the_attitude_model(scenario: str) -> None:
    """send_setpoint-like control: the plan's model is the attitude-controlled drone."""
    cfg = {"scenario": scenario, "control": "attitude", "action_delay_steps": 1}
    p = load_policy("mpc", cfg)
    assert p.config.model == "attitude"
    env = gym.make("CfOvertake-v0", **cfg)
    info, min_sep, statuses = _fly(env, p, 350)
    assert info["is_success"] and min_sep >= env.unwrapped.params.safety_radius_m
    assert set(statuses) == {"ok"}
