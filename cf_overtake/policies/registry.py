"""``load_policy``: a policy by name or path, built for a given env configuration."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from cf_overtake.mpc.config import MPCConfig
from cf_overtake.policies.base import Policy

__all__ = ["load_policy", "agents_dir", "POLICY_NAMES"]

POLICY_NAMES = {"mpc": "mpc_expert.toml", "nn": "student.zip"}
"""Names :func:`load_policy` knows, and their files in ``agents/``."""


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


def _resolve(name_or_path: str | Path) -> Path:
    key = str(name_or_path)
    if key in POLICY_NAMES:
        path = agents_dir() / POLICY_NAMES[key]
        if not path.is_file():
            hint = "run `python scripts/distill.py --install`" if key == "nn" else "reinstall"
            raise FileNotFoundError(f"policy {key!r} expects {path}, which is missing: {hint}")
        return path
    path = Path(name_or_path)
    if not path.is_file():
        raise ValueError(
            f"unknown policy {key!r}: use one of {sorted(POLICY_NAMES)}, an MPC settings "
            "file (.toml) or a saved student (.zip)"
        )
    return path


def load_mpc_policy(path: Path, env_config: dict[str, Any] | None, **overrides: Any) -> Policy:
    """The MPC expert from a settings file ([mpc] and [policy] tables)."""
    from cf_overtake.policies.mpc_policy import EnvSpec, MPCPolicy

    with path.open("rb") as f:
        data = tomllib.load(f)
    config = MPCConfig.from_dict(data.get("mpc", {}))
    policy_cfg = {**data.get("policy", {}), **overrides}
    return MPCPolicy(
        config,
        EnvSpec.from_env_config(env_config),
        prediction=policy_cfg.get("obstacle_prediction", "constant_velocity"),
        compensate_delay=bool(policy_cfg.get("compensate_delay", True)),
        disturbance_gain=float(policy_cfg.get("disturbance_gain", 0.05)),
    )


def load_policy(
    name_or_path: str | Path, env_config: dict[str, Any] | None = None, **overrides: Any
) -> Policy:
    """A policy for an env built with ``env_config`` (its keyword arguments).

    :param name_or_path: ``"mpc"`` (the expert, ``agents/mpc_expert.toml``), ``"nn"`` (the
        shipped student, ``agents/student.zip``), or a path to either kind of file.
    :param overrides: policy options, e.g. ``obstacle_prediction="privileged"``.
    """
    path = _resolve(name_or_path)
    if path.suffix == ".toml":
        return load_mpc_policy(path, env_config, **overrides)
    if path.suffix == ".zip":
        from cf_overtake.policies.student import load_student_policy

        return load_student_policy(path, env_config, **overrides)
    raise ValueError(f"cannot load a policy from {path}: expected .toml (MPC) or .zip (student)")
