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

__all__ = ["IteratedMPCPolicy", "iterated_expert", "reset_solver_memory"]


def reset_solver_memory(policy: Any) -> bool:
    """Clear the acados solver's internal memory (iterates, multipliers) of an MPC policy.

    Measured: after a run of failed QPs (acados status 4, e.g. on states inside the
    keep-out sphere) every later solve of the same solver failed too, across episodes;
    ``AcadosOcpSolver.reset()`` recovers it. In a DAgger run one rollout worker lost
    every label of 6 iterations that way. ``AcadosRtiBackend`` now does this itself at
    reset and after a failed QP; this helper stays for solvers reached from outside.

    :returns: whether there was an acados solver to reset.
    """
    solver = getattr(getattr(getattr(policy, "mpc", None), "backend", None), "_solver", None)
    if solver is None or not hasattr(solver, "reset"):
        return False
    solver.reset()
    return True


class IteratedMPCPolicy(MPCPolicy):
    """:class:`MPCPolicy` whose acados RTI back-end runs ``config.rti_warmup_iterations``
    iterations on every solve, not only on the first after a reset (IPOPT back-ends
    converge anyway and are unaffected), and whose solver memory is cleared after a
    failed solve and at every reset (see :func:`reset_solver_memory`)."""

    def reset(self) -> None:
        """New episode: the parent's reset, and a clean solver memory."""
        super().reset()
        if hasattr(self, "mpc"):  # MPCPolicy.__init__ calls reset() before it is done
            reset_solver_memory(self)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The (converged) MPC action (float32, 4)."""
        backend = self.mpc.backend
        if hasattr(backend, "_first"):  # AcadosRtiBackend: warm-up count on every solve
            backend._first = True
        action = super().act(obs)
        if self.diagnostics.status != "ok":
            reset_solver_memory(self)  # the next solve starts from the shifted plan
        return action


def iterated_expert(
    expert: MPCPolicy, iterations: int, env: EnvSpec | None = None, **config_changes: Any
) -> IteratedMPCPolicy:
    """A copy of ``expert`` (same options) with ``iterations`` RTI iterations per step.

    :param iterations: SQP iterations per solve.
    :param config_changes: :class:`~cf_overtake.mpc.config.MPCConfig` fields to change
        (e.g. ``safety_margin_m``).
    :raises ValueError: iterations < 1.
    """
    if iterations < 1:
        raise ValueError(f"iterations must be >= 1, got {iterations!r}")
    kwargs: dict[str, Any] = {
        "prediction": expert.prediction,
        "compensate_delay": expert.compensate_delay,
        "disturbance_gain": expert.disturbance_gain,
        "disturbance_limit_mps2": expert.disturbance_limit_mps2,
    }
    config = expert.config.with_(rti_warmup_iterations=int(iterations), **config_changes)
    return IteratedMPCPolicy(config, env or expert.env, **kwargs)
