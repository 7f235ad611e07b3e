"""The MPC's online estimate of the action delay, when the env draws it per episode from
a range: it finds the episode's delay within a few steps, the safety filter predicts
with it, and a range that is not one is refused naming the option."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import cf_overtake  # noqa: F401  (registers the env)
from cf_overtake.policies.mpc_policy import EnvSpec, MPCPolicy
from cf_overtake.policies.safety_filter import SafetyFilter


def _spec(control: str) -> EnvSpec:
    return EnvSpec.from_env_config(
        {"control": control, "action_delay_steps": 1, "action_delay_range_steps": [0, 3]}
    )


def test_env_config_range_reaches_the_spec() -> None:
    spec = _spec("rotor_speeds")
    assert spec.action_delay_range_steps == (0, 3) and spec.action_delay_steps == 1
    assert EnvSpec.from_env_config({}).action_delay_range_steps is None


@pytest.mark.parametrize("bad", [(3, 1), (-1, 2), (0, math.nan), "0-3"])
def test_a_range_that_is_not_one_is_refused_naming_the_option(bad: object) -> None:
    with pytest.raises(ValueError, match="action_delay_range_steps"):
        EnvSpec.from_env_config({"action_delay_range_steps": bad})


@pytest.mark.parametrize("control", ["rotor_speeds", "attitude"])
@pytest.mark.parametrize("true_delay", [0, 3])
def test_estimate_finds_the_episode_delay(control: str, true_delay: int) -> None:
    """The env's delay is fixed at 0 or 3 steps, the policy starts from the nominal 1:
    after the take-off's first steps the estimate is the true delay and stays so to the
    end, the hold at the target included (where the controls barely change)."""
    env = gym.make("CfOvertake-v0", scenario="seed", control=control, action_delay_steps=true_delay)
    policy = MPCPolicy(env=_spec(control))
    obs, _ = env.reset(seed=1)
    policy.reset()
    assert policy.action_delay_steps == 1  # the nominal delay until it has evidence
    estimates, terminated, truncated, info = [], False, False, {}
    while not (terminated or truncated):
        obs, _, terminated, truncated, info = env.step(policy.act(obs))
        estimates.append(policy.action_delay_steps)
        assert policy.diagnostics.extra["action_delay_steps"] == estimates[-1]
    assert info["is_success"]
    assert estimates[10:] == [true_delay] * (len(estimates) - 10), estimates
    env.close()


def test_without_a_range_the_policy_keeps_the_env_delay() -> None:
    env = gym.make("CfOvertake-v0", scenario="seed", action_delay_steps=3)
    policy = MPCPolicy(env=EnvSpec(action_delay_steps=1))
    obs, _ = env.reset(seed=1)
    policy.reset()
    for _ in range(15):
        obs, *_ = env.step(policy.act(obs))
    assert policy.action_delay_steps == 1
    env.close()


class _Wiggle:
    """A student that asks for hover plus a small collective wiggle (safe here,
    and a control that changes, from which the delay can be told)."""

    def __init__(self, hover: float) -> None:
        self.hover, self.k = hover, 0

    def reset(self) -> None:
        self.k = 0

    def act(self, obs: np.ndarray) -> np.ndarray:
        self.k += 1
        wiggle = np.full(4, 0.01 * np.sin(0.9 * self.k))  # collective: no rates
        return (self.hover + wiggle).astype(np.float32)


def test_filter_predicts_with_the_expert_estimate() -> None:
    env = gym.make("CfOvertake-v0", scenario="seed", action_delay_steps=3)
    expert = MPCPolicy(env=_spec("rotor_speeds"))
    p = expert.env.params
    filtered = SafetyFilter(_Wiggle(2.0 * p.hover_rpm / p.rpm_max - 1.0), expert, rollout="hold")
    obs, _ = env.reset(seed=1)
    filtered.reset()
    assert filtered._n_pending == 1  # the nominal delay
    for _ in range(25):
        obs, *_ = env.step(filtered.act(obs))
    assert filtered.interventions == 0  # the student flew: the expert only watched
    assert expert.action_delay_steps == 3 and filtered._n_pending == 3
    env.close()


def test_report_refuses_what_it_cannot_measure() -> None:
    from cf_overtake.delay_estimate import delay_estimate_report

    with pytest.raises(ValueError, match="delay_range"):
        delay_estimate_report(delays=(4,))
    with pytest.raises(ValueError, match="episodes"):
        delay_estimate_report(episodes=0)


def test_report_cli_measures_and_writes_json(tmp_path, capsys) -> None:
    import importlib.util
    import json
    from pathlib import Path

    path = Path(__file__).parent.parent / "scripts" / "delay_estimate.py"
    spec = importlib.util.spec_from_file_location("delay_estimate_cli", path)
    cli = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(cli)
    assert cli.main(["--episodes", "0"]) == 2
    out = tmp_path / "d.json"
    assert cli.main(["--episodes", "1", "--seed", "5001", "--json", str(out)]) == 0
    rows = json.loads(out.read_text())["delays"]
    assert set(rows) == {"0", "1", "2", "3"}
    for row in rows.values():
        assert row["correct_share_mean"] >= 0.95 and row["success_rate"] == 1.0
    assert "settled after" in capsys.readouterr().out
