"""The MPC expert with several real-time iterations per step: converged labels.

One SQP real-time iteration per step is enough in the expert's own closed loop (each
step starts from the previous, nearly optimal, plan). On the states another policy
drives into, the previous plan is a poor linearisation point and one iteration is far
from the optimum: measured on DAgger rollouts of a half-trained student, the RTI
action differed from IPOPT's converged one by 0.13 RMS (normalised rotor speed;
p90 0.22), with 5 iterations by 0.017 (p90 0.015) at ~3x the cost. Labels that far
off are not a function of the observation, and a student cannot fit them.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cf_overtake.policies.mpc_policy import EnvSpec, MPCPolicy

__all__ = ["IteratedMPCPolicy", "iterated_expert"]


class IteratedMPCPolicy(MPCPolicy):
    """:class:`MPCPolicy` whose acados RTI back-end runs ``config.rti_warmup_iterations``
    iterations on every solve, not only on the first after a reset (IPOPT back-ends
    converge anyway and are unaffected)."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The (converged) MPC action (float32, 4)."""
        backend = self.mpc.backend
        if hasattr(backend, "_first"):  # AcadosRtiBackend: warm-up count on every solve
            backend._first = True
        return super().act(obs)


def iterated_expert(
    expert: MPCPolicy, iterations: int, env: EnvSpec | None = None, **config_changes: Any
) -> MPCPolicy:
    """A copy of ``expert`` (same options) with ``iterations`` RTI iterations per step.

    :param iterations: SQP iterations per solve (1 and no changes: the expert itself).
    :param config_changes: :class:`~cf_overtake.mpc.config.MPCConfig` fields to change
        (e.g. ``safety_margin_m``).
    :raises ValueError: iterations < 1.
    """
    if iterations < 1:
        raise ValueError(f"iterations must be >= 1, got {iterations!r}")
    if iterations == 1 and not config_changes and env is None:
        return expert
    kwargs: dict[str, Any] = {
        "prediction": expert.prediction,
        "compensate_delay": expert.compensate_delay,
        "disturbance_gain": expert.disturbance_gain,
        "disturbance_limit_mps2": expert.disturbance_limit_mps2,
    }
    if iterations == 1:
        return MPCPolicy(expert.config.with_(**config_changes), env or expert.env, **kwargs)
    config = expert.config.with_(rti_warmup_iterations=int(iterations), **config_changes)
    return IteratedMPCPolicy(config, env or expert.env, **kwargs)
