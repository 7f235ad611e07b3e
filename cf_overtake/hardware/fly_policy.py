"""The policy ``scripts/fly.py`` flies: the MPC with its fly-path settings
(``agents/mpc_fly.toml``), the student of the right control mode, or a file."""

from __future__ import annotations

import logging
from dataclasses import replace
from pathlib import Path

from cf_overtake.envs.actions import ControlMode
from cf_overtake.hardware.flight_config import FlightConfig
from cf_overtake.hardware.fly_args import FlyArgs
from cf_overtake.policies.base import Policy

__all__ = [
    "FLY_MPC_SETTINGS_FILE",
    "fly_mpc_settings",
    "PolicyLoadError",
    "load_fly_policy",
    "policy_control",
]

logger = logging.getLogger(__name__)


class PolicyLoadError(RuntimeError):
    """The policy could not be loaded or built; nothing was sent to the drone."""


FLY_MPC_SETTINGS_FILE = "mpc_fly.toml"
"""The attitude MPC's settings on the fly.py path (``--policy mpc``), in ``agents/``: a
full MPC settings file, read and checked by the MPC's own loader
(:func:`cf_overtake.mpc.config.load_expert_settings`); the env's expert keeps
``agents/mpc_expert.toml``. The file says what it changes and why (the estimate's
noise). ``--policy PATH.toml`` flies another settings file instead, as it is."""


def fly_mpc_settings() -> Path:
    """The settings file ``--policy mpc`` flies in attitude mode (:data:`FLY_MPC_SETTINGS_FILE`)."""
    from cf_overtake.policies.agents import agents_dir

    return agents_dir() / FLY_MPC_SETTINGS_FILE


def load_fly_policy(args: FlyArgs, config: FlightConfig) -> Policy:
    """The policy of ``args`` for a flight of ``config``: ``--policy mpc`` in attitude
    mode flies :func:`fly_mpc_settings`, anything else is loaded as named; in attitude
    mode within ``config.max_tilt_step_deg`` per step."""
    from cf_overtake.policies import load_policy  # mpc, nn, paths

    env_config = config.env_config()
    name: str | Path = args.policy
    if args.policy == "mpc" and args.control in (None, str(ControlMode.ATTITUDE)):
        name = fly_mpc_settings()
    if args.control is None:
        if args.policy == "nn" and _attitude_student_exists():
            # An attitude-mode student's actions are the setpoints: flown as they are,
            # not a model rollout of a rotor-speed student.
            env_config = replace(config, control=str(ControlMode.ATTITUDE)).env_config()
        elif _is_mpc(args.policy):
            # The MPC plans with the attitude-controlled drone for send_setpoint flight
            # (cf_overtake/mpc/attitude_model.py): its commands are the setpoints.
            env_config = replace(config, control=str(ControlMode.ATTITUDE)).env_config()
        else:
            env_config.pop("control")  # let the policy keep its own
    limit = {}
    if config.max_tilt_step_deg is not None and str(env_config.get("control")) == str(
        ControlMode.ATTITUDE
    ):
        limit["max_tilt_step_deg"] = config.max_tilt_step_deg  # any attitude policy
    try:
        return load_policy(name, env_config, trust_pickle=args.trust_pickled_student, **limit)
    except (ValueError, FileNotFoundError):
        raise  # already a message for the user
    except Exception as exc:
        logger.debug("loading the policy failed", exc_info=True)
        raise PolicyLoadError(
            f"could not load policy {args.policy!r}: {type(exc).__name__}: {exc} "
            "(nothing was sent to the drone)"
        ) from exc


def _attitude_student_exists() -> bool:
    """The shipped attitude-mode student (``agents/student_attitude.zip``) is there."""
    from cf_overtake.policies.agents import agents_dir
    from cf_overtake.policies.registry import STUDENT_FILES

    try:
        return (agents_dir() / STUDENT_FILES[str(ControlMode.ATTITUDE)]).is_file()
    except (FileNotFoundError, KeyError):
        return False


def _is_mpc(policy: str) -> bool:
    """True for the MPC expert: ``mpc`` or an MPC settings file (.toml)."""
    return policy == "mpc" or str(policy).endswith(".toml")


def policy_control(policy: Policy, requested: str | None) -> str:
    """The control mode the policy acts in: the one asked for, else the one it declares
    (``policy.control`` or ``policy.env.control``), else the env's default."""
    if requested is not None:
        return requested
    declared = getattr(policy, "control", None) or getattr(
        getattr(policy, "env", None), "control", None
    )
    return str(ControlMode(declared)) if declared is not None else str(ControlMode.ROTOR_SPEEDS)
