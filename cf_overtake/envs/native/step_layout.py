"""Where the compiled env step (``cf_env.c``) writes a step's results: the columns of its
float64 info block, the rows of its flag block, the near flags. One layout, read by
:mod:`~cf_overtake.envs.native.env_step` and written into the C's generated header by
:mod:`~cf_overtake.envs.native.build`, so the two cannot disagree.

Both blocks are column-major (``(columns, N)``): a per-world scalar of the info is one
contiguous row, an ``(N, k)`` entry a transposed view.
"""

from __future__ import annotations

from cf_overtake.envs.core_episode import INFO_KEYS
from cf_overtake.envs.observation import OBS_SIZE
from cf_overtake.envs.rewards import REWARD_KEYS

__all__ = ["INFO_COLUMNS", "INFO_SIZE", "FLAG_ROWS", "FLAG_SIZE", "NEAR", "header_lines"]

_WIDTHS = {"ego_state": 13, "obstacle_pos": 3, "obstacle_vel": 3, "target_pos": 3, "rotor_rpm": 4}
_FLAG_KEYS = ("is_success", "collision", "out_of_bounds", "floor_contact")

INFO_COLUMNS: dict[str, tuple[int, int]] = {}
"""Float info entry -> (first column, columns): :data:`~cf_overtake.envs.core_episode.INFO_KEYS`
but the flags, then :data:`~cf_overtake.envs.rewards.REWARD_KEYS` and the reward (their sum)."""
for _key in (*(k for k in INFO_KEYS if k not in _FLAG_KEYS), *REWARD_KEYS, "reward"):
    _start = sum(width for _, width in INFO_COLUMNS.values())
    INFO_COLUMNS[_key] = (_start, _WIDTHS.get(_key, 1))
del _key, _start
INFO_SIZE = sum(width for _, width in INFO_COLUMNS.values())

FLAG_ROWS: dict[str, int] = {
    key: k for k, key in enumerate((*_FLAG_KEYS, "terminated", "truncated", "success_completed"))
}
"""Boolean result -> its row of the flag block."""
FLAG_SIZE = len(FLAG_ROWS)

NEAR = {"obstacle": 1, "floor": 2}
"""Bits of a world's near flag: its shape may touch the other drone's, or the floor."""


def header_lines() -> list[str]:
    """``#define``s of the layout for ``cf_native_layout.h``."""
    lines = [f"#define OBS_SIZE {OBS_SIZE}"]
    lines += [f"#define INFO_{key.upper()} {start}" for key, (start, _) in INFO_COLUMNS.items()]
    lines += [
        f"#define INFO_SIZE {INFO_SIZE}",
        f"#define INFO_REWARD_TERMS {INFO_COLUMNS[REWARD_KEYS[0]][0]}",
        f"#define N_REWARD_TERMS {len(REWARD_KEYS)}",
    ]
    lines += [f"#define FLAG_{key.upper()} {row}" for key, row in FLAG_ROWS.items()]
    lines += [f"#define FLAG_SIZE {FLAG_SIZE}"]
    lines += [f"#define NEAR_{name.upper()} {bit}" for name, bit in NEAR.items()]
    return lines
