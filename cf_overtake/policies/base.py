"""The one policy interface: everything that acts (the evaluator, distillation, fly.py)
talks to a policy only through it."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

__all__ = ["Policy", "PolicyDiagnostics"]


@dataclass
class PolicyDiagnostics:
    """What a policy may say about its last action.

    :param compute_ms: wall time spent in ``act`` (ms).
    :param status: ``"ok"`` or a short word saying what went wrong (e.g. ``"fallback_shift"``).
    :param plan_states: predicted state trajectory (N+1, nx), if the policy plans: the
        13-state zeta for a rotor-speed plan, (p, v world, roll, pitch, yaw) for the MPC's
        attitude model.
    :param plan_controls: predicted rotor speeds (N, 4) in RPM, if the policy plans in
        rotor speeds (None otherwise).
    :param extra: anything else worth logging. The MPC adds ``solve_ms``, ``message``,
        ``disturbance_mps2``, ``model`` and ``plan_controls_physical`` (N, 4): its plan's
        controls in its model's units (RPM, or roll rad, pitch rad, yaw rate rad/s,
        thrust N); the safety filter adds its intervention count.
    """

    compute_ms: float = float("nan")
    status: str = "ok"
    plan_states: np.ndarray | None = None
    plan_controls: np.ndarray | None = None
    extra: dict[str, Any] = field(default_factory=dict)


@runtime_checkable
class Policy(Protocol):
    """Maps a CfOvertake-v0 observation to an action in the env's action space."""

    def reset(self) -> None:
        """Forget everything from the previous episode (warm starts, delay buffers)."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The action for this observation: float32 (4,) in [-1, 1]."""

    @property
    def diagnostics(self) -> PolicyDiagnostics:
        """Diagnostics of the last call to :meth:`act`."""
