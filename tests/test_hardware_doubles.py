"""Policy test doubles for the hardware tests (cheap, deterministic), and their checks.

``HoverPolicy`` asks for a level hover; ``GoToPolicy`` flies straight to the target with
a position PID: both in the env's ``attitude`` action space, through the Policy protocol.
"""

from __future__ import annotations

import numpy as np

from cf_overtake.envs.actions import AttitudeCommand, attitude_to_action
from cf_overtake.envs.observation import build_observation, split_observation
from cf_overtake.hardware.control import HoverController
from cf_overtake.params import DEFAULT_PARAMS
from cf_overtake.policies.base import Policy, PolicyDiagnostics

P = DEFAULT_PARAMS


class HoverPolicy:
    """A level hover at the model's weight; raises ``exc`` at call ``raise_at``."""

    control = "attitude"

    def __init__(self, raise_at: int | None = None, exc: BaseException | None = None) -> None:
        self.calls = 0
        self.raise_at = raise_at
        self.exc = exc or RuntimeError("solver exploded")

    def reset(self) -> None:
        pass

    def act(self, obs: np.ndarray) -> np.ndarray:
        self.calls += 1
        if self.raise_at is not None and self.calls == self.raise_at:
            raise self.exc
        return attitude_to_action(AttitudeCommand(0.0, 0.0, 0.0, P.weight_n), P)

    @property
    def diagnostics(self) -> PolicyDiagnostics:
        return PolicyDiagnostics(compute_ms=0.1)


class GoToPolicy:
    """Straight to the target at a carrot 0.15 m ahead, with :class:`HoverController`."""

    control = "attitude"

    def __init__(self, carrot_m: float = 0.15) -> None:
        self.controller = HoverController(P)
        self.carrot_m = carrot_m

    def reset(self) -> None:
        self.controller.reset()

    def act(self, obs: np.ndarray) -> np.ndarray:
        o = split_observation(obs)
        state, target = o["ego_state"], o["target"]
        delta = target - state[:3]
        distance = float(np.linalg.norm(delta))
        ref = state[:3] + delta / max(distance, 1e-9) * min(distance, self.carrot_m)
        command = self.controller.command(state, ref)
        return np.clip(attitude_to_action(command, P), -1.0, 1.0)

    @property
    def diagnostics(self) -> PolicyDiagnostics:
        return PolicyDiagnostics(compute_ms=0.0)


def test_doubles_satisfy_the_policy_protocol_and_the_action_space() -> None:
    state = np.zeros(13)
    state[:3], state[3] = (0.0, 0.0, 0.5), 1.0
    obs = build_observation(state, np.ones(3), np.full(3, 0.5), np.zeros(3), np.zeros(4))
    for policy in (HoverPolicy(), GoToPolicy()):
        assert isinstance(policy, Policy)
        action = policy.act(obs)
        assert action.shape == (4,) and np.all(np.abs(action) <= 1.0)
