"""The student's short memory: the last few steps' body velocity, body rates and action.

A student that reads one observation cannot tell the drone it flies: a drone 20 %
lighter, or a command that arrives 60 ms late instead of 20, looks the same in one
snapshot. Over a few steps it does not: the velocity and the rates answer the actions
with the drone's delay and at its thrust-to-weight. With ``history_steps`` H > 0 the
student reads, besides the observation, H blocks of the past, most recent first:

====== ================================================== ======
index  input (block k = 1..H: the observation k steps ago) unit
====== ================================================== ======
0-25   the observation now (CfOvertake-v0's layout)
26+10(k-1) + 0-2  ego velocity, body frame, k steps ago   m/s
26+10(k-1) + 3-5  ego body rates, k steps ago             rad/s
26+10(k-1) + 6-9  the action sent k+1 steps ago           -
====== ================================================== ======

Every block is a body-frame quantity or an action, so it does not change under the
translations and turns the canonical frame removes (:mod:`cf_overtake.policies.canonical`),
and the airframe's symmetries map it as they map the observation's own velocity, rates
and previous action (:mod:`cf_overtake.policies.symmetry`). Before an episode has H
steps, the missing past is the first observation's own block (the drone starts at rest
at hover, so this is what it was doing).

:class:`ObservationHistory` builds the extended input step by step (the policy, the
DAgger rollouts); :func:`stack_history` builds it for whole recorded episodes (training).
Both give the same rows (a test pins it).
"""

from __future__ import annotations

import numpy as np

from cf_overtake.envs.observation import OBS_PREV_ACTION, OBS_RATE, OBS_SIZE, OBS_VEL

__all__ = [
    "HISTORY_BLOCK",
    "HISTORY_SOURCE",
    "MAX_HISTORY_STEPS",
    "extended_size",
    "check_history_steps",
    "history_block",
    "block_of",
    "stack_history",
    "pad_history",
    "ObservationHistory",
]

HISTORY_SOURCE = np.r_[
    np.arange(OBS_SIZE)[OBS_VEL],
    np.arange(OBS_SIZE)[OBS_RATE],
    np.arange(OBS_SIZE)[OBS_PREV_ACTION],
]
"""Observation entries of one block: body velocity (3), body rates (3), previous action (4)."""

HISTORY_BLOCK = int(HISTORY_SOURCE.size)
"""Inputs per remembered step (10)."""

MAX_HISTORY_STEPS = 25
"""Longest memory accepted (control steps; 0.5 s at 50 Hz)."""


def check_history_steps(value: object, name: str = "history_steps") -> int:
    """``value`` as a history length, or a ValueError naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise ValueError(f"{name} must be a whole number of control steps, got {value!r}")
    if not 0 <= int(value) <= MAX_HISTORY_STEPS:
        raise ValueError(f"{name} must lie in [0, {MAX_HISTORY_STEPS}] control steps, got {value}")
    return int(value)


def extended_size(history_steps: int) -> int:
    """Length of the student's input with ``history_steps`` remembered steps."""
    return OBS_SIZE + HISTORY_BLOCK * check_history_steps(history_steps)


def history_block(observations: np.ndarray) -> np.ndarray:
    """The block (..., 10) of observations (..., 26)."""
    return np.asarray(observations)[..., HISTORY_SOURCE]


def block_of(observation: list[float]) -> list[float]:
    """The block (10 floats) of one observation given as 26 floats (:func:`history_block`
    on plain floats, for the batch-1 path)."""
    o = observation
    return o[OBS_VEL] + o[OBS_RATE] + o[OBS_PREV_ACTION]


def pad_history(observation: np.ndarray, history_steps: int) -> np.ndarray:
    """An extended input (26 + 10 H,) for one observation whose past is unknown: each
    block is the observation's own (steady flight), as at an episode's first step."""
    obs = np.asarray(observation, dtype=np.float32)
    if history_steps == 0:
        return obs
    return np.concatenate((obs, np.tile(history_block(obs), history_steps)))


def stack_history(
    observations: np.ndarray, history_steps: int, episode: np.ndarray | None = None
) -> np.ndarray:
    """Extended inputs (T, 26 + 10 H) of recorded steps (T, 26), in time order.

    :param episode: episode index of each row (T,); rows of one episode are contiguous
        and in order; the past never reaches into another episode. None: one episode.
    """
    obs = np.asarray(observations, dtype=np.float32)
    h = check_history_steps(history_steps)
    if obs.ndim != 2 or obs.shape[1] != OBS_SIZE:
        raise ValueError(f"observations must be (T, {OBS_SIZE}), got {obs.shape}")
    if h == 0:
        return obs
    n = obs.shape[0]
    ep = np.zeros(n, np.int64) if episode is None else np.asarray(episode)
    if ep.shape != (n,):
        raise ValueError(f"episode must have one entry per row ({n}), got {ep.shape}")
    starts = np.ones(n, dtype=bool)
    starts[1:] = ep[1:] != ep[:-1]
    first = np.maximum.accumulate(np.where(starts, np.arange(n), 0))  # row of the episode start
    blocks = history_block(obs)
    out = np.empty((n, OBS_SIZE + HISTORY_BLOCK * h), np.float32)
    out[:, :OBS_SIZE] = obs
    rows = np.arange(n)
    for k in range(1, h + 1):
        src = np.maximum(rows - k, first)
        out[:, OBS_SIZE + HISTORY_BLOCK * (k - 1) : OBS_SIZE + HISTORY_BLOCK * k] = blocks[src]
    return out


class ObservationHistory:
    """The extended input, one step at a time: :meth:`push` each observation in order.

    The past is one preallocated array, most recent block first, shifted by one block
    per step (a few NumPy calls: ~2 us, on the student's batch-1 path).

    :param history_steps: remembered steps H.
    """

    def __init__(self, history_steps: int) -> None:
        self.history_steps = check_history_steps(history_steps)
        self._past = np.empty(HISTORY_BLOCK * self.history_steps, np.float32)
        self._started = False

    def reset(self) -> None:
        """A new episode: the next observation's past is itself."""
        self._started = False

    def push(self, observation: np.ndarray) -> np.ndarray:
        """The extended input (float32, 26 + 10 H) of ``observation``, the step after
        the last one pushed (a new array every call)."""
        obs = np.asarray(observation, dtype=np.float32)
        if self.history_steps == 0:
            return obs.copy()
        past = self._past
        if not self._started:
            block = obs[HISTORY_SOURCE]
            past.reshape(self.history_steps, HISTORY_BLOCK)[:] = block
            self._started = True
        out = np.concatenate((obs, past))
        past[HISTORY_BLOCK:] = past[:-HISTORY_BLOCK]  # numpy copies the overlap first
        past[0:3] = obs[OBS_VEL]
        past[3:6] = obs[OBS_RATE]
        past[6:10] = obs[OBS_PREV_ACTION]
        return out

    def push_into(self, out: np.ndarray, block: list[float]) -> None:
        """:meth:`push` without its allocations: write the past (10 H, the extended
        input's entries after the observation) into ``out``, then remember ``block``.

        :param out: where the past goes (float32, 10 H): the student's input buffer.
        :param block: this step's own block (10 floats: :func:`block_of`).
        """
        past = self._past
        if not self._started:
            past[:] = block * self.history_steps
            self._started = True
        out[:] = past
        past[HISTORY_BLOCK:] = past[:-HISTORY_BLOCK]
        past[:HISTORY_BLOCK] = block

    def copy(self) -> ObservationHistory:
        """An independent copy (to roll the student out on predictions)."""
        other = ObservationHistory(self.history_steps)
        other._past[:] = self._past
        other._started = self._started
        return other
