"""The student's memory: the step-by-step history equals the recorded one, a student with
history acts on it, saves and loads safely (and with PPO.load), and refuses a file whose
history does not fit; the airframe's symmetries map the remembered blocks."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

import cf_overtake  # noqa: F401
from cf_overtake.envs.observation import OBS_SIZE
from cf_overtake.policies.canonical import CANONICAL_SIZE
from cf_overtake.policies.history import (
    HISTORY_BLOCK,
    ObservationHistory,
    extended_size,
    pad_history,
    stack_history,
)
from cf_overtake.policies.student import STUDENT_META_KEY, StudentPolicy, load_student_policy
from cf_overtake.policies.student_file import (
    DESCRIPTION_MEMBER,
    StudentFileError,
    read_student,
    save_student,
)
from cf_overtake.policies.symmetry import SYMMETRIES, transform_actions, transform_features

torch.set_num_threads(1)
H = 3


def _episode(steps: int = 40, seed: int = 0) -> np.ndarray:
    env = gym.make("CfOvertake-v0", scenario="mixed", action_delay_steps=1)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    seen = [obs]
    for _ in range(steps - 1):
        a = np.clip(env.unwrapped.hover_action + rng.normal(0, 0.03, 4), -1, 1)
        obs, *_ = env.step(a.astype(np.float32))
        seen.append(obs)
    return np.asarray(seen, np.float32)


def test_step_by_step_history_equals_the_recorded_one_and_never_crosses_episodes():
    a, b = _episode(30, 0), _episode(20, 1)
    stacked = stack_history(np.concatenate([a, b]), H, np.r_[np.zeros(30), np.ones(20)])
    memory = ObservationHistory(H)
    rows = []
    for episode in (a, b):
        memory.reset()
        rows.extend(memory.push(o) for o in episode)
    np.testing.assert_array_equal(np.asarray(rows), stacked)
    # block k of row t is step t-k of its own episode (its first step before that)
    t, k = 10, 2
    block = stacked[t, OBS_SIZE + HISTORY_BLOCK * (k - 1) : OBS_SIZE + HISTORY_BLOCK * k]
    np.testing.assert_array_equal(block, a[t - k][np.r_[10:16, 22:26]])
    first_of_b = stacked[30, OBS_SIZE:]
    np.testing.assert_array_equal(first_of_b, pad_history(b[0], H)[OBS_SIZE:])


def test_symmetries_map_each_remembered_block_as_the_features_own():
    rng = np.random.default_rng(0)
    f = rng.normal(size=(5, CANONICAL_SIZE + HISTORY_BLOCK * H)).astype(np.float32)
    for control in ("rotor_speeds", "attitude"):
        for element in SYMMETRIES:
            out = transform_features(f, element, control)
            np.testing.assert_array_equal(
                out[:, :CANONICAL_SIZE], transform_features(f[:, :CANONICAL_SIZE], element, control)
            )
            for k in range(H):
                start = CANONICAL_SIZE + HISTORY_BLOCK * k
                probe = f[:, :CANONICAL_SIZE].copy()  # the block in the features' own slots
                probe[:, 8:14] = f[:, start : start + 6]
                ref = transform_features(probe, element, control)
                np.testing.assert_array_equal(out[:, start : start + 6], ref[:, 8:14])
                np.testing.assert_array_equal(
                    out[:, start + 6 : start + 10],
                    transform_actions(f[:, start + 6 : start + 10], element, control),
                )
            # an involution: applying it twice gives the features back
            np.testing.assert_allclose(transform_features(out, element, control), f, atol=1e-6)


@pytest.fixture(scope="module")
def history_student(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An (untrained, perturbed) student with H remembered steps, saved as distill does."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    from cf_overtake.distill.training import HistoryObservation
    from cf_overtake.policies.canonical import canonical_features_batch
    from cf_overtake.policies.student_network import normalizer_stats, student_policy_kwargs

    ext = stack_history(_episode(60), H)
    feats = np.concatenate((canonical_features_batch(ext[:, :OBS_SIZE]), ext[:, OBS_SIZE:]), 1)
    mean, std = normalizer_stats(feats, 0.05)
    env = DummyVecEnv([lambda: HistoryObservation(gym.make("CfOvertake-v0"), H)])
    torch.manual_seed(0)
    kwargs = student_policy_kwargs(mean, std, (32, 32), history_steps=H)
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=32, device="cpu", seed=0,
                policy_kwargs=kwargs)  # fmt: skip
    with torch.no_grad():
        model.policy.action_net.weight.mul_(100.0)
        model.policy.mlp_extractor.policy_net[0].weight.mul_(5.0)
    setattr(model, STUDENT_META_KEY, {"env_options": {"action_delay_steps": 1}})
    path = tmp_path_factory.mktemp("history") / "student.zip"
    save_student(model, path)
    return path


def test_a_history_student_loads_safely_with_the_actions_of_ppo_load(history_student):
    from stable_baselines3 import PPO

    network, description = read_student(history_student)
    assert description.history_steps == H and network.history_steps == H
    assert network.observation_size == extended_size(H)
    ext = stack_history(_episode(30, 3), H)
    model = PPO.load(history_student, device="cpu")
    expected, _ = model.predict(ext, deterministic=True)
    np.testing.assert_allclose(network.batch(ext), expected, atol=2e-5)
    np.testing.assert_allclose(np.stack([network(x) for x in ext]), expected, atol=2e-5)


def test_the_policy_remembers_and_forgets_at_reset(history_student):
    policy = load_student_policy(history_student, {"action_delay_steps": 1})
    assert isinstance(policy, StudentPolicy)
    episode = _episode(25, 4)
    ext = stack_history(episode, H)
    for _ in range(2):  # the second pass after a reset acts exactly as the first
        policy.reset()
        acts = np.stack([policy.act(o) for o in episode])
        np.testing.assert_allclose(acts, policy.network.batch(ext), atol=2e-5)
    # the history matters: the same observation after another past gives another action
    policy.reset()
    fresh = policy.act(episode[-1])
    assert not np.allclose(fresh, acts[-1], atol=1e-4)


def test_the_batch_1_path_gives_exactly_the_actions_of_the_extended_input(history_student):
    """``StudentNetwork.step`` writes the features and the past into the first layer's
    input itself; it must act exactly as the network on ``ObservationHistory.push``."""
    network, _ = read_student(history_student)
    episode = _episode(25, 5)
    pushed, fused = ObservationHistory(H), ObservationHistory(H)
    for o in episode:
        expected = network(pushed.push(o))
        np.testing.assert_array_equal(network.step(o.tolist(), fused), expected)
    np.testing.assert_array_equal(fused.push(episode[0]), pushed.push(episode[0]))


def test_a_description_whose_history_does_not_fit_the_weights_is_refused(history_student, tmp_path):
    with zipfile.ZipFile(history_student) as src:
        members = {n: src.read(n) for n in src.namelist()}
    description = json.loads(members[DESCRIPTION_MEMBER])
    description["inputs"]["history_steps"] = H + 1
    bad = tmp_path / "bad.zip"
    with zipfile.ZipFile(bad, "w") as dst:
        for name, data in members.items():
            dst.writestr(name, json.dumps(description) if name == DESCRIPTION_MEMBER else data)
    with pytest.raises(StudentFileError, match="history_steps"):
        read_student(bad)


def test_the_monitor_reads_a_history_students_statistics(history_student):
    from cf_overtake.policies.monitor import feature_stats_for

    policy = load_student_policy(history_student, {"action_delay_steps": 1})
    stats = feature_stats_for(policy)
    assert stats is not None and stats.features == "canonical"
    assert stats.mean.shape == (CANONICAL_SIZE,)  # the observation's own features
    typical = _episode(10, 5)[-1]
    rms, _, _ = stats.scores(typical)
    assert np.isfinite(rms) and rms < 4.0
