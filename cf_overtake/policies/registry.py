"""``load_policy``: a policy by name or path, built for a given env (or its configuration).

The student's MPC safety filter is put around the student here, so neither the
student nor the filter module needs the registry.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

from cf_overtake.mpc.config import SettingsError
from cf_overtake.policies.agents import EXPERT_SETTINGS_FILE, agents_dir
from cf_overtake.policies.base import Policy
from cf_overtake.policies.env_config import check_env_config
from cf_overtake.policies.tilt_step_limit import TiltStepLimit, check_max_tilt_step_deg

__all__ = ["load_policy", "agents_dir", "env_config_of", "POLICY_NAMES", "FILTER_OPTIONS"]

POLICY_NAMES = {"mpc": EXPERT_SETTINGS_FILE, "nn": "student.zip"}
"""Names :func:`load_policy` knows, and their files in ``agents/`` (``nn`` for the
rotor-speed env; see :data:`STUDENT_FILES` for the student of each control mode)."""

STUDENT_FILES = {"rotor_speeds": "student.zip", "attitude": "student_attitude.zip"}
"""The shipped student of each env control mode: ``load_policy("nn", env)`` picks the one
that matches ``env``'s ``control``."""

POLICY_SUFFIXES = (".toml", ".zip")
"""File kinds :func:`load_policy` loads: MPC settings, saved students."""

FILTER_OPTIONS = ("safety_filter", "filter_options")
"""Student options that put the MPC safety filter around it (see :func:`load_policy`)."""

_STUDENT_OPTIONS = ("plan_steps",)


@runtime_checkable
class ConfiguredEnv(Protocol):
    """An env that reports the keyword arguments it was built with (``CfOvertakeEnv``)."""

    @property
    def config(self) -> Mapping[str, Any]:
        """Its keyword arguments."""


def env_config_of(env: Any) -> dict[str, Any]:
    """The env configuration of ``env``: a dict of env keyword arguments as given, or a
    Gymnasium env (wrapped or not) whose unwrapped env reports its ``config``.

    :raises SettingsError: a dict key that is not a ``CfOvertakeEnv`` keyword argument.
    :raises TypeError: anything else.
    """
    if env is None:
        return {}
    if isinstance(env, Mapping):
        check_env_config(env, "load_policy env config")
        return dict(env)
    unwrapped = getattr(env, "unwrapped", env)
    if isinstance(unwrapped, ConfiguredEnv):
        return dict(unwrapped.config)
    raise TypeError(
        "load_policy needs the env (e.g. gym.make('CfOvertake-v0', ...)) or a dict of its "
        f"keyword arguments, got {type(env).__name__}"
    )


def _resolve(name_or_path: str | Path, control: str = "rotor_speeds") -> Path:
    key = str(name_or_path)
    if key in POLICY_NAMES:
        if key == "nn":
            if control not in STUDENT_FILES:
                raise ValueError(
                    f"unknown control mode {control!r}; choose from {sorted(STUDENT_FILES)}"
                )
            path = agents_dir() / STUDENT_FILES[control]
        else:
            path = agents_dir() / POLICY_NAMES[key]
        if not path.is_file():
            flag = " --control attitude" if control == "attitude" else ""
            hint = (
                f"run `python scripts/distill.py{flag} --install`" if key == "nn" else "reinstall"
            )
            raise FileNotFoundError(f"policy {key!r} expects {path}, which is missing: {hint}")
        return path
    path = Path(name_or_path)
    if path.suffix in POLICY_SUFFIXES and not path.is_file():
        kind = "MPC settings" if path.suffix == ".toml" else "student"
        raise FileNotFoundError(f"{kind} file {path} not found")
    if not path.is_file():
        raise ValueError(
            f"unknown policy {key!r}: use one of {sorted(POLICY_NAMES)}, an MPC settings "
            "file (.toml) or a saved student (.zip)"
        )
    return path


def load_mpc_policy(path: Path, env_config: Mapping[str, Any] | None, **overrides: Any) -> Policy:
    """The MPC expert from a settings file ([mpc] and [policy] tables)."""
    from cf_overtake.policies.mpc_policy import load_mpc_policy as load

    student_only = sorted(set(overrides) & {*FILTER_OPTIONS, *_STUDENT_OPTIONS})
    if student_only:
        raise SettingsError(
            f"load_policy option(s) {student_only} apply to a student (.zip / 'nn'), "
            f"not to the MPC expert {path}"
        )
    return load(path, env_config, **overrides)


def _load_student(
    path: Path, env_config: dict[str, Any], trust_pickle: bool, **overrides: Any
) -> Policy:
    """The student; with ``safety_filter=True`` inside the MPC safety filter, whose expert
    (``agents/mpc_expert.toml``) takes the MPC options and whose own arguments are
    ``filter_options``. ``trust_pickle``: see :func:`load_policy`."""
    from cf_overtake.policies.student import load_student_policy

    filtered = overrides.pop("safety_filter", False)
    if not isinstance(filtered, bool):
        raise SettingsError(f"safety_filter must be true or false, got {filtered!r}")
    filter_options = overrides.pop("filter_options", None) or {}
    if not isinstance(filter_options, Mapping):
        raise SettingsError(f"filter_options must be a dict, got {filter_options!r}")
    if filter_options and not filtered:
        raise SettingsError("filter_options configure the safety filter: add safety_filter=True")
    student_options = {k: overrides.pop(k) for k in _STUDENT_OPTIONS if k in overrides}
    if overrides and not filtered:
        raise SettingsError(
            f"{sorted(overrides)} configure the MPC; the student alone has no use for "
            "them (add safety_filter=True / --filter to give them to its safety filter)"
        )
    try:
        student = load_student_policy(
            path, env_config, trust_pickle=trust_pickle, **student_options
        )
    except AssertionError as e:  # SB3 (trust_pickle) asserts on a zip without its model data
        raise ValueError(
            f"{path} is not a saved student (a stable-baselines3 PPO zip as written by "
            f"scripts/distill.py): {e}"
        ) from None
    if not filtered:
        return student
    from cf_overtake.policies.safety_filter import SafetyFilter
    from cf_overtake.policies.student import StudentPolicy

    expert_env = dict(env_config)
    if isinstance(student, StudentPolicy):
        expert_env["control"] = student.control.value
    expert = load_mpc_policy(agents_dir() / EXPERT_SETTINGS_FILE, expert_env, **overrides)
    return SafetyFilter(student, expert, **dict(filter_options))


def load_policy(
    name_or_path: str | Path, env: Any = None, *, trust_pickle: bool = False, **overrides: Any
) -> Policy:
    """A policy for the env ``env``.

    :param name_or_path: ``"mpc"`` (the expert, ``agents/mpc_expert.toml``), ``"nn"`` (the
        shipped student of the env's control mode: ``agents/student.zip`` for rotor speeds,
        ``agents/student_attitude.zip`` for ``control="attitude"``), or a path to either
        kind of file.
    :param env: the env itself (``gym.make(...)``, wrapped or not: its configuration is
        read from it) or a dict of the env's keyword arguments (``CfOvertakeEnv``'s, an
        unknown key is an error); None: the defaults.
    :param trust_pickle: students only (no effect on the MPC). A student zip is read
        without unpickling anything: its JSON description and its weights
        (:mod:`cf_overtake.policies.student_file`); a zip without the description is
        refused. True also opens such zips (stable-baselines3 zips from elsewhere) with
        ``PPO.load``, which **runs code stored in the file**: only for files you trust.
    :param overrides: policy options. MPC: ``[policy]`` / ``[mpc]`` names of its settings
        file (e.g. ``obstacle_prediction="privileged"``). Student: ``plan_steps``;
        ``safety_filter=True`` wraps it in the MPC safety filter
        (:mod:`cf_overtake.policies.safety_filter`), whose expert then takes the MPC
        options and whose arguments are ``filter_options`` (a dict). Either, in
        attitude mode: ``max_tilt_step_deg`` moves roll and pitch setpoints at most that
        far per step (:class:`~cf_overtake.policies.tilt_step_limit.TiltStepLimit`).
    :raises SettingsError: an unknown option, env config key or a wrong type, naming it.
    :raises FileNotFoundError: a policy file that does not exist.
    :raises ValueError: an unknown policy name, or a student file refused (the message
        names why).
    """
    if not isinstance(trust_pickle, bool):
        raise SettingsError(f"trust_pickle must be true or false, got {trust_pickle!r}")
    env_config = env_config_of(env)
    control = str(env_config.get("control", "rotor_speeds"))  # ControlMode is a StrEnum
    max_tilt_step = overrides.pop("max_tilt_step_deg", None)
    if max_tilt_step is not None:
        try:
            max_tilt_step = check_max_tilt_step_deg(max_tilt_step)
        except ValueError as e:
            raise SettingsError(str(e)) from None
        if control != "attitude":
            raise SettingsError(
                "max_tilt_step_deg limits roll / pitch setpoints: it needs control='attitude'"
            )
    path = _resolve(name_or_path, control)
    if path.suffix == ".toml":
        policy = load_mpc_policy(path, env_config, **overrides)
    elif path.suffix == ".zip":
        policy = _load_student(path, env_config, trust_pickle, **overrides)
    else:
        raise ValueError(
            f"cannot load a policy from {path}: expected .toml (MPC) or .zip (student)"
        )
    return policy if max_tilt_step is None else TiltStepLimit(policy, max_tilt_step)
