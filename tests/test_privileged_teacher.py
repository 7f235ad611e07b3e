"""The DAgger teacher: privileged, it plans for the episode's drawn delay, starts its
disturbance estimate at the drawn drone's hover error and reads the true state; not
privileged, it is the deployed expert (nominal delay, estimate from 0, noisy state)."""

from __future__ import annotations

import numpy as np
import pytest

from cf_overtake.distill.config import DistillConfig
from cf_overtake.distill.rollouts import make_env, make_teacher

OPTIONS = {
    "action_delay_steps": 1,
    "action_delay_range_steps": [0, 3],
    "randomize": {"mass": 0.25},
    "obs_noise_std": 0.01,
}


def _config(privileged: bool) -> DistillConfig:
    return DistillConfig(env_options=dict(OPTIONS), privileged_teacher=privileged, workers=1)


@pytest.mark.parametrize("privileged", [True, False])
def test_teacher_knows_the_episode_only_when_privileged(privileged: bool) -> None:
    config = _config(privileged)
    env, teacher = make_env(config), make_teacher(config)
    delays = set()
    for seed in range(6):
        obs, info = env.reset(seed=seed)
        conditions = env.unwrapped.conditions
        expert = teacher.start_episode(env)
        delays.add(conditions.action_delay_steps)
        view = teacher.view(obs, info)
        noisy = not np.allclose(obs[0:3], info["ego_state"][0:3], atol=1e-6)
        assert noisy  # the env's estimator noise is on
        if privileged:
            assert expert.env.action_delay_steps == conditions.action_delay_steps
            assert expert.env.action_delay_range_steps is None  # told: nothing to estimate
            assert expert.disturbance_mps2[2] == pytest.approx(conditions.hover_disturbance_mps2())
            np.testing.assert_allclose(view[0:3], info["ego_state"][0:3], atol=1e-6)
        else:
            assert expert.env.action_delay_steps == 1
            assert expert.env.action_delay_range_steps == (0, 3)  # estimated online
            np.testing.assert_array_equal(expert.disturbance_mps2, np.zeros(3))
            np.testing.assert_array_equal(view, obs)
    assert len(delays) > 1  # the draws differ, and the privileged teacher followed them


@pytest.mark.parametrize(("weight", "expected"), [(0.0, 0.0), (500.0, 500.0), (None, None)])
def test_label_attitude_change_weight_reaches_the_labelling_expert(
    weight: float | None, expected: float | None
) -> None:
    """The teacher's roll/pitch change cost: the run's weight, or None: the expert's own."""
    from dataclasses import replace

    from cf_overtake.distill.rollouts import make_expert
    from cf_overtake.policies import load_policy

    config = replace(
        _config(True),
        env_options={**OPTIONS, "control": "attitude"},
        label_attitude_change_weight=weight,
    )
    own = load_policy("mpc", {"control": "attitude"}).config.attitude_change_r_diag
    s = make_expert(config, 1).config.attitude_change_r_diag
    assert s == (own if expected is None else (expected, expected, *own[2:]))


@pytest.mark.parametrize("bad", [-1.0, float("nan"), float("inf")])
def test_label_attitude_change_weight_must_be_a_weight(bad: float) -> None:
    with pytest.raises(ValueError, match="label_attitude_change_weight"):
        DistillConfig(label_attitude_change_weight=bad)
