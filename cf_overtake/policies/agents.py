"""Where the shipped agents live: the ``agents/`` folder (expert settings, students)."""

from __future__ import annotations

from pathlib import Path

__all__ = ["agents_dir", "EXPERT_SETTINGS_FILE"]

EXPERT_SETTINGS_FILE = "mpc_expert.toml"
"""The MPC expert's settings in ``agents/`` (also the safety filter's expert)."""


def agents_dir() -> Path:
    """The ``agents/`` folder: inside the installed package, or at the repository root."""
    package = Path(__file__).resolve().parents[1]
    for candidate in (package / "agents", package.parent / "agents"):
        if candidate.is_dir():
            return candidate
    raise FileNotFoundError(
        f"the agents/ folder was found neither in {package} nor in {package.parent}; "
        "reinstall cf-overtake (`make install`) or run from a checkout of the repository"
    )
