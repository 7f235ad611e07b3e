"""What the exported C is checked against: the torch student, the NumPy student, and
observations of held-out episodes.

:func:`torch_student` is the actor as the SB3 policy computes it (the features
extractor's torch canonical frame, ``(x - mean) * inv_std``, tanh layers, the action
head, SB3's clip), built from the same tensors the export reads. The NumPy student is
:class:`~cf_overtake.policies.student.StudentNetwork` (normalisation folded into the
first layer). :func:`held_out_episodes` flies the student in CfOvertake-v0 on seeds
the distillation never trains or selects on (``DistillConfig.eval_seed`` on), and
keeps every observation it acted on.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from cf_overtake.onboard.model import OnboardModel

__all__ = ["torch_student", "held_out_episodes", "HELD_OUT_SCENARIO", "held_out_seed"]

HELD_OUT_SCENARIO = "mixed"
"""The held-out episodes' scenario: the five families drawn anywhere in the room."""


def held_out_seed() -> int:
    """The first held-out seed: the distillation's evaluation seed (off its training
    and validation seeds, which its config checks)."""
    from cf_overtake.cli import field_default
    from cf_overtake.distill.config import DistillConfig

    return int(field_default(DistillConfig, "eval_seed"))


def torch_student(model: OnboardModel) -> Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """A function: network inputs' observations (n, 26 + 10 H) -> (features (n, 30 + 10 H)
    before normalisation, actions (n, 4)), in float32 torch as the SB3 student computes
    them (no gradient)."""
    import torch

    from cf_overtake.envs.observation import OBS_SIZE
    from cf_overtake.policies.student_network import canonical_features_torch

    ws = [torch.from_numpy(w.copy()) for w in model.weights]
    bs = [torch.from_numpy(b.copy()) for b in model.biases]
    mean, inv_std = torch.from_numpy(model.mean.copy()), torch.from_numpy(model.inv_std.copy())

    def forward(extended: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        with torch.no_grad():
            o = torch.from_numpy(np.ascontiguousarray(extended, dtype=np.float32))
            if model.features == "canonical":
                f = canonical_features_torch(o[:, :OBS_SIZE])
                x = torch.cat([f, o[:, OBS_SIZE:]], dim=1) if model.history_steps else f
            else:
                x = o
            features = x.clone()
            x = (x - mean) * inv_std
            for i, (w, b) in enumerate(zip(ws, bs, strict=True)):
                x = torch.nn.functional.linear(x, w, b)
                if i + 1 < len(ws):
                    x = torch.tanh(x)
            return features.numpy(), torch.clamp(x, -1.0, 1.0).numpy()

    return forward


def held_out_episodes(
    student: str | Path,
    n_observations: int,
    *,
    seed: int | None = None,
    scenario: str = HELD_OUT_SCENARIO,
    max_steps: int | None = None,
) -> list[np.ndarray]:
    """Observations (T_i, 26) the student acted on, episode by episode, until
    ``n_observations`` in all (the last episode cut there).

    :param student: the student zip (flown in the env it was trained for).
    :param seed: first episode seed (default :func:`held_out_seed`); episode i uses seed + i.
    :param max_steps: cap of each episode (steps); None: the registration's limit.
    """
    import gymnasium as gym

    import cf_overtake  # noqa: F401  (registers the env)
    from cf_overtake.evaluate import ENV_ID
    from cf_overtake.policies.student import load_student_policy
    from cf_overtake.policies.student_file import read_description

    if n_observations < 1:
        raise ValueError(f"n_observations must be >= 1, got {n_observations}")
    env_options: dict[str, Any] = dict(read_description(student).env_options)
    policy = load_student_policy(student, env_options)
    kwargs: dict[str, Any] = {} if max_steps is None else {"max_episode_steps": int(max_steps)}
    env = gym.make(ENV_ID, scenario=scenario, **env_options, **kwargs)
    first = held_out_seed() if seed is None else int(seed)
    episodes: list[np.ndarray] = []
    total, i = 0, 0
    try:
        while total < n_observations:
            obs, _ = env.reset(seed=first + i)
            policy.reset()
            rows = []
            while total + len(rows) < n_observations:
                rows.append(np.array(obs, dtype=np.float32))
                obs, _, terminated, truncated, _ = env.step(policy.act(obs))
                if terminated or truncated:
                    break
            episodes.append(np.stack(rows))
            total += len(rows)
            i += 1
    finally:
        env.close()
    return episodes
