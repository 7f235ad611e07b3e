"""The one policy interface: everything that acts (the evaluator, distillation, fly.py)
talks to a policy only through it."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

__all__ = [
    "Policy",
    "PolicyDiagnostics",
    "ScenarioAware",
    "RecordsApplied",
    "EstimatesDelay",
    "ShadowExpert",
    "Filtering",
]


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
        thrust N), and ``obstacle_plan_m`` (N+1, 3): the obstacle positions it predicts
        at the plan's stages (m); the safety filter adds its intervention count.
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


# ---------------------------------------------------------------- optional capabilities
@runtime_checkable
class ScenarioAware(Protocol):
    """A policy that wants the episode's scenario (privileged obstacle prediction).

    Callers check ``isinstance(policy, ScenarioAware)`` once and, after each reset,
    call ``policy.set_scenario(env.unwrapped.scenario)``.
    """

    def set_scenario(self, scenario: Any) -> None:
        """The scenario of the coming episode."""


@runtime_checkable
class EstimatesDelay(Protocol):
    """A policy that knows the action delay it compensates, which it may estimate
    online (the MPC, when the env draws the delay from a range)."""

    @property
    def action_delay_steps(self) -> int:
        """The action delay compensated now (control steps)."""


@runtime_checkable
class RecordsApplied(Protocol):
    """A policy that can be told that another action than its own was sent."""

    def record_applied(self, action: np.ndarray) -> None:
        """``action`` (normalised, the env's action space) was sent after the last act."""


@runtime_checkable
class ShadowExpert(Policy, RecordsApplied, Protocol):
    """What the safety filter needs of its expert: a policy that is told what was
    applied and exposes its disturbance estimate and the env it acts in."""

    disturbance_mps2: np.ndarray
    """World-frame acceleration disturbance estimate (3,) (m/s^2)."""
    env: Any
    """The :class:`~cf_overtake.policies.mpc_policy.EnvSpec` it acts in."""


@runtime_checkable
class Filtering(Protocol):
    """A policy that sometimes applies another policy's action instead of its own (the
    safety filter); its ``diagnostics.status`` starts with ``"filtered"`` on those steps."""

    interventions: int
    """Steps of this episode on which the other action was applied."""
