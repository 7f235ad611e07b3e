"""The student's saved zip, its NumPy fast path and its loader."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

import cf_overtake  # noqa: F401  (registers the env)
from cf_overtake.envs.observation import OBS_SIZE
from cf_overtake.policies import Policy, load_policy
from cf_overtake.policies.student import (
    STUDENT_META_KEY,
    StudentNetwork,
    StudentPolicy,
    load_student_policy,
)
from cf_overtake.policies.student_file import save_student

torch.set_num_threads(1)  # docs/software.md §2 (the tests train; the library sets nothing)


def _observations(n: int = 64) -> np.ndarray:
    """Observations of a short hover-ish episode plus random ones within the bounds."""
    env = gym.make("CfOvertake-v0", scenario="overtake")
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    seen = [obs]
    for _ in range(n // 2 - 1):
        action = np.clip(env.unwrapped.hover_action + rng.normal(0, 0.02, 4), -1, 1)
        obs, *_ = env.step(action.astype(np.float32))
        seen.append(obs)
    space = env.observation_space
    rand = rng.uniform(0.2 * space.low, 0.2 * space.high, (n - len(seen), OBS_SIZE))
    env.close()
    return np.concatenate([np.asarray(seen), rand]).astype(np.float32)


@pytest.fixture(scope="module")
def saved_student(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An (untrained, perturbed) student saved the way cf_overtake.distill saves one."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    from cf_overtake.policies.canonical import canonical_features_batch
    from cf_overtake.policies.student_network import normalizer_stats, student_policy_kwargs

    obs = _observations()
    mean, std = normalizer_stats(canonical_features_batch(obs), 0.05)
    env = DummyVecEnv([lambda: gym.make("CfOvertake-v0")])
    torch.manual_seed(0)
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=32, device="cpu", seed=0,
                policy_kwargs=student_policy_kwargs(mean, std, (32, 32)))  # fmt: skip
    with torch.no_grad():  # non-trivial outputs: spread the head's weights
        model.policy.action_net.weight.mul_(100.0)
        model.policy.action_net.bias.fill_(0.3)
    setattr(model, STUDENT_META_KEY, {"env_options": {"action_delay_steps": 1}})
    path = tmp_path_factory.mktemp("student") / "student.zip"
    save_student(model, path)
    return path


@pytest.mark.parametrize("loader", ["from_sb3", "safe"])
def test_fast_path_gives_the_actions_of_ppo_load_predict(saved_student: Path, loader: str) -> None:
    """Both ways to the NumPy actor: from the PPO model, and from the zip's description
    and weights without unpickling (what load_policy uses)."""
    from stable_baselines3 import PPO

    from cf_overtake.policies.student_file import read_student

    model = PPO.load(saved_student, device="cpu")
    obs = _observations()
    expected, _ = model.predict(obs, deterministic=True)
    if loader == "safe":
        network, _ = read_student(saved_student)
    else:
        network = StudentNetwork.from_sb3(model.policy)
    one_by_one = np.array([network(o) for o in obs])
    assert np.ptp(expected) > 0.1, "the test network should not be constant"
    np.testing.assert_allclose(one_by_one, expected, atol=2e-5)
    np.testing.assert_allclose(network.batch(obs), expected, atol=2e-5)
    assert np.all(np.abs(one_by_one) <= 1.0)  # SB3's predict clips to the action space


def test_load_policy_of_a_zip_is_a_student_policy_acting_in_the_box(saved_student: Path) -> None:
    policy = load_policy(saved_student, {"action_delay_steps": 1})
    assert isinstance(policy, StudentPolicy) and isinstance(policy, Policy)
    action = policy.act(_observations(4)[0])
    assert action.dtype == np.float32 and action.shape == (4,)
    assert np.all(np.abs(action) <= 1.0)
    assert policy.diagnostics.status == "ok" and policy.diagnostics.compute_ms > 0
    assert policy.control == "rotor_speeds"  # fly.py reads the policy's control mode


def test_bad_observations_and_mismatched_envs_raise(saved_student: Path) -> None:
    policy = load_student_policy(saved_student)
    with pytest.raises(ValueError, match="26 finite"):
        policy.act(np.zeros(25, np.float32))
    bad = np.zeros(OBS_SIZE, np.float32)
    for value in (np.nan, np.inf, -np.inf):
        bad[3] = value
        with pytest.raises(ValueError, match="26 finite"):
            policy.act(bad)
    with pytest.raises(ValueError, match="control mode"):
        load_student_policy(saved_student, {"control": "attitude"})
    with pytest.raises(ValueError, match="unknown student option"):
        load_student_policy(saved_student, {}, horizon=3)
    with pytest.raises(ValueError, match="safety_filter"):
        load_student_policy(saved_student, {}, obstacle_prediction="privileged")


def test_network_weights_round_trip_through_npz(saved_student: Path, tmp_path: Path) -> None:
    from stable_baselines3 import PPO

    network = StudentNetwork.from_sb3(PPO.load(saved_student, device="cpu").policy)
    network.save_npz(tmp_path / "w.npz")
    again = StudentNetwork.load_npz(tmp_path / "w.npz")
    obs = _observations(8)
    np.testing.assert_array_equal(again.batch(obs), network.batch(obs))


def test_plan_is_the_network_rolled_out_on_the_model(saved_student: Path) -> None:
    """The plan (read lazily, as the flight runner does) starts with the action taken."""
    policy = load_student_policy(saved_student, {"action_delay_steps": 1}, plan_steps=5)
    obs = _observations(4)[0]
    action = policy.act(obs)
    diag = policy.diagnostics
    assert diag.plan_states.shape == (6, 13) and diag.plan_controls.shape == (5, 4)
    rpm = (action.astype(float) + 1.0) * 0.5 * policy.params.rpm_max
    np.testing.assert_allclose(diag.plan_controls[0], rpm, rtol=1e-6)
    assert np.all(np.isfinite(diag.plan_states))
    assert load_student_policy(saved_student, plan_steps=0).plan_steps == 0


def _saved_student_for(tmp: Path, control: str) -> Path:
    """A tiny untrained student saved for the env's control mode ``control``."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    from cf_overtake.policies.canonical import CANONICAL_SIZE
    from cf_overtake.policies.student_network import student_policy_kwargs

    env = DummyVecEnv([lambda: gym.make("CfOvertake-v0", control=control)])
    kwargs = student_policy_kwargs([0.0] * CANONICAL_SIZE, [1.0] * CANONICAL_SIZE, (8, 8))
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=32, device="cpu", seed=0,
                policy_kwargs=kwargs)  # fmt: skip
    setattr(model, STUDENT_META_KEY, {"env_options": {"control": control}, "control": control})
    name = "student_attitude.zip" if control == "attitude" else "student.zip"
    save_student(model, tmp / name)
    return tmp / name


def test_load_policy_nn_picks_the_student_of_the_env_control_mode(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from cf_overtake.envs.actions import ControlMode
    from cf_overtake.policies import registry

    monkeypatch.setattr(registry, "agents_dir", lambda: tmp_path)
    with pytest.raises(FileNotFoundError, match="--control attitude --install"):
        load_policy("nn", {"control": "attitude"})
    _saved_student_for(tmp_path, "attitude")
    _saved_student_for(tmp_path, "rotor_speeds")
    attitude = load_policy("nn", {"control": "attitude"})
    assert isinstance(attitude, StudentPolicy) and attitude.control is ControlMode.ATTITUDE
    assert attitude.plan_steps == 0  # its setpoints are flown as they are
    assert load_policy("nn", {}).control is ControlMode.ROTOR_SPEEDS
    env = gym.make("CfOvertake-v0", control="attitude")
    assert load_policy("nn", env).control is ControlMode.ATTITUDE  # the env itself


def test_a_student_for_another_observation_layout_is_refused(tmp_path: Path) -> None:
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    from cf_overtake.policies.student_file import StudentFileError

    env = DummyVecEnv([lambda: gym.make("Pendulum-v1")])
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=32, device="cpu", seed=0)
    with pytest.raises(StudentFileError, match="observation layout"):
        save_student(model, tmp_path / "other.zip")
    model.save(tmp_path / "other.zip")  # a foreign SB3 zip
    with pytest.raises(StudentFileError, match="no cf_overtake_student.json"):
        load_student_policy(tmp_path / "other.zip")
    with pytest.raises(StudentFileError, match="observation layout"):
        load_student_policy(tmp_path / "other.zip", trust_pickle=True)


def test_shipped_attitude_student_loads_for_the_attitude_env() -> None:
    from cf_overtake.envs.actions import ControlMode

    policy = load_policy("nn", {"control": "attitude", "action_delay_steps": 1})  # shipped
    assert policy.control is ControlMode.ATTITUDE
    obs, _ = gym.make("CfOvertake-v0", control="attitude").reset(seed=0)
    action = policy.act(obs)
    assert action.shape == (4,) and np.all(np.abs(action) <= 1.0)
