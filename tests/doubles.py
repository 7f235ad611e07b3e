"""Policy test doubles for the hardware tests (cheap, deterministic).

``HoverPolicy`` asks for a level hover; ``GoToPolicy`` flies straight to the target with
a position PID: both in the env's ``attitude`` action space, through the Policy protocol.
"""

from __future__ import annotations

import numpy as np

from cf_overtake.envs.actions import AttitudeCommand, attitude_to_action
from cf_overtake.envs.observation import split_observation
from cf_overtake.hardware.control import HoverController
from cf_overtake.params import DEFAULT_PARAMS
from cf_overtake.policies.base import PolicyDiagnostics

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
