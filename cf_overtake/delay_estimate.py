"""How well the MPC expert's online action-delay estimate finds the env's delay.

For each true delay the env holds fixed, the expert (told only the range the delay is
drawn from and the nominal delay) flies whole held-out episodes; per delay: the share of
steps after the first ``settle_steps`` on which its estimate is the true delay, the step
after which it never was wrong, and the success rate.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

__all__ = ["delay_estimate_report"]


def delay_estimate_report(
    control: str = "rotor_speeds",
    delays: Sequence[int] = (0, 1, 2, 3),
    delay_range: tuple[int, int] = (0, 3),
    nominal_delay: int = 1,
    episodes: int = 10,
    seed: int = 5000,
    env_options: Mapping[str, Any] | None = None,
    settle_steps: int = 5,
) -> dict[str, Any]:
    """The estimate against each true delay (control steps) in ``delays``.

    :param env_options: more env options (e.g. ``randomize``, ``obs_noise_std``).
    :returns: JSON-able: per delay ``correct_share_mean`` / ``_min`` (-),
        ``settled_after_steps`` (per episode), ``success_rate`` (-).
    :raises ValueError: a delay outside ``delay_range``, or ``episodes`` < 1.
    """
    import gymnasium as gym

    import cf_overtake  # noqa: F401  (registers the env)
    from cf_overtake.policies.mpc_policy import EnvSpec, MPCPolicy

    low, high = delay_range
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if any(not low <= d <= high for d in delays):
        raise ValueError(f"delays {list(delays)} must lie in delay_range {delay_range}")
    spec = EnvSpec.from_env_config({
        "control": control, "action_delay_steps": nominal_delay,
        "action_delay_range_steps": [low, high],
    })  # fmt: skip
    policy = MPCPolicy(env=spec)
    rows: dict[str, Any] = {}
    for d in delays:
        env = gym.make(
            "CfOvertake-v0", scenario="mixed", control=control, action_delay_steps=d,
            **dict(env_options or {}),
        )  # fmt: skip
        shares, settled, successes = [], [], 0
        for s in range(seed, seed + episodes):
            obs, _ = env.reset(seed=s)
            policy.reset()
            estimates, done, info = [], False, {}
            while not done:
                obs, _, terminated, truncated, info = env.step(policy.act(obs))
                estimates.append(policy.action_delay_steps)
                done = terminated or truncated
            est = np.asarray(estimates)
            shares.append(float(np.mean(est[settle_steps:] == d)))
            wrong = np.flatnonzero(est != d)
            settled.append(int(wrong[-1]) + 1 if wrong.size else 0)
            successes += bool(info.get("is_success"))
        env.close()
        rows[str(d)] = {
            "correct_share_mean": float(np.mean(shares)),
            "correct_share_min": float(np.min(shares)),
            "settled_after_steps": settled,
            "success_rate": successes / episodes,
        }
    return {
        "config": {"control": control, "delays": list(delays), "delay_range": [low, high],
                   "nominal_delay": nominal_delay, "episodes": episodes, "seed": seed,
                   "env_options": dict(env_options or {}), "settle_steps": settle_steps},
        "delays": rows,
    }  # fmt: skip
