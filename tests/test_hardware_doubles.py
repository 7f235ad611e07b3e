"""The policy test doubles of ``tests/doubles.py`` fit the Policy protocol and the
attitude action space."""

from __future__ import annotations

import numpy as np
from doubles import GoToPolicy, HoverPolicy

from cf_overtake.envs.observation import build_observation
from cf_overtake.policies.base import Policy


def test_doubles_satisfy_the_policy_protocol_and_the_action_space() -> None:
    state = np.zeros(13)
    state[:3], state[3] = (0.0, 0.0, 0.5), 1.0
    obs = build_observation(state, np.ones(3), np.full(3, 0.5), np.zeros(3), np.zeros(4))
    for policy in (HoverPolicy(), GoToPolicy()):
        assert isinstance(policy, Policy)
        action = policy.act(obs)
        assert action.shape == (4,) and np.all(np.abs(action) <= 1.0)
