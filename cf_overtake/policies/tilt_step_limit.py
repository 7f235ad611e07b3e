"""A limit on how far an attitude policy's roll and pitch setpoints move per control step.

The Crazyflie's attitude loop takes each ``send_setpoint`` as a step input; a policy that
asks for full tilt from a level hover (a student at the hand-over from the take-off)
jerks the airframe. :class:`TiltStepLimit` wraps any attitude-mode policy and moves each
of roll and pitch at most ``max_step_deg`` from the setpoint sent before (level at
reset), the rest of the action as the policy asks. The policy is told what was sent
(``record_applied``, when it can be), and reads it in the next observation's previous
action like any applied action. ``load_policy(..., max_tilt_step_deg=X)`` applies it.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from cf_overtake.envs.actions import MAX_TILT_RAD
from cf_overtake.policies.base import Policy, PolicyDiagnostics, RecordsApplied

__all__ = ["TiltStepLimit", "check_max_tilt_step_deg"]


def check_max_tilt_step_deg(value: Any) -> float:
    """``value`` as a step limit (deg per control step).

    :raises ValueError: not a finite number > 0 (naming ``max_tilt_step_deg``).
    """
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"max_tilt_step_deg must be a number of degrees, got {value!r}")
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"max_tilt_step_deg must be finite and > 0 (deg), got {value!r}")
    return float(value)


class TiltStepLimit:
    """``policy`` (attitude mode) with its roll / pitch setpoints moving at most
    ``max_step_deg`` (deg) per control step from the ones sent before.

    Anything else (``control``, ``network``, ``set_scenario``, ...) is the policy's own.
    ``limited_steps`` counts this episode's steps on which the limit acted.
    """

    def __init__(self, policy: Policy, max_step_deg: float) -> None:
        self.policy = policy
        self.max_step_deg = check_max_tilt_step_deg(max_step_deg)
        self._max_step = math.radians(self.max_step_deg) / MAX_TILT_RAD  # action units
        self._sent = np.zeros(2)
        self.limited_steps = 0
        self._diag = PolicyDiagnostics()

    def __getattr__(self, name: str) -> Any:
        if name == "policy":  # not yet set (copy, unpickle): no recursion
            raise AttributeError(name)
        return getattr(self.policy, name)

    def reset(self) -> None:
        """The policy's reset; the setpoint before the first step is level."""
        self.policy.reset()
        self._sent[:] = 0.0
        self.limited_steps = 0

    @property
    def diagnostics(self) -> PolicyDiagnostics:
        """The policy's, with ``tilt_step_limited`` (this step) and
        ``tilt_limited_steps`` (this episode) in ``extra``."""
        return self._diag

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The policy's action with roll and pitch moved at most the limit (float32, 4).

        :raises ValueError: the policy's action is not 4 finite numbers.
        """
        t0 = time.perf_counter()
        wanted = np.asarray(self.policy.act(obs), dtype=np.float32)
        if wanted.shape != (4,) or not np.all(np.isfinite(wanted)):
            raise ValueError(f"the policy's action must be 4 finite numbers, got {wanted!r}")
        action = wanted.copy()
        step = np.clip(wanted[:2] - self._sent, -self._max_step, self._max_step)
        action[:2] = self._sent + step
        limited = bool(np.any(action[:2] != wanted[:2]))
        self._sent = action[:2].astype(np.float64)
        if limited:
            self.limited_steps += 1
            if isinstance(self.policy, RecordsApplied):
                self.policy.record_applied(action)
        inner = self.policy.diagnostics
        self._diag = PolicyDiagnostics(
            compute_ms=1e3 * (time.perf_counter() - t0),
            status=inner.status,
            plan_states=inner.plan_states,
            plan_controls=inner.plan_controls,
            extra={**inner.extra, "tilt_step_limited": limited,
                   "tilt_limited_steps": self.limited_steps},
        )  # fmt: skip
        return action
