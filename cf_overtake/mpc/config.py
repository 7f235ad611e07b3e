"""MPC configuration: horizon, weights, bounds, solver. Task config only; the physics
comes from :class:`cf_overtake.params.CrazyflieParams`.

The report's weights (section III) are kept as printed:

    Q = diag(120, 100, 100, 1e-3, 1e-3, 1e-3, 1, 1, 1, 1, 1e-5, 1e-5, 1e-5)
    R = diag(0.8, 0.8, 0.8, 0.8)

**How R is read.** Taken on raw RPM deviations, R = 0.8 costs 0.8 * (1000 RPM)^2 = 8e5
for a 1000 RPM change, which dwarfs Q (a 1 m position error costs ~100): the drone
barely moves (docs/mpc.md §2). We read R per *kRPM*: the control inside the solver is
``du = (Omega - hover_rpm) / control_scale_rpm`` with ``control_scale_rpm = 1000``, so
R applies to ``du``. That reading is this one parameter; set it to 1 for the literal one.

**What we add to the report's OCP, and why.**

- A terminal cost ``terminal_weight * Q`` on zeta_N: without it N = 10 oscillates
  9-15 cm around the target (docs/mpc.md §3). Measured on the model closed loop (N = 10):
  weight 10 still rings 2-7 cm around the target, 30 settles within ~1 cm, 100 within
  1 mm after 4.5 s, at +1 % closed-loop cost; we take 100.
- The velocity and rate bounds are soft (L1 + L2 slack penalties): hard, they make the
  end of the horizon infeasible (three integrations from the rotor speeds) and the
  RTI's QPs fail. The obstacle keep-out stays hard; positions stay hard.
- A 1 cm margin on the keep-out radius 3d in the OCP: the RTI plans on linearised
  dynamics and a linearised sphere, and without it the closed loop grazed the sphere
  by 0.2 mm on the moving-obstacle case (measured).
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import MISSING, asdict, dataclass, fields, replace
from enum import StrEnum
from pathlib import Path
from typing import Any

from cf_overtake.choices import ChoiceEnum

__all__ = [
    "MPCConfig",
    "MPCPolicySettings",
    "ExpertSettings",
    "SettingsError",
    "SolverName",
    "ModelName",
    "ObstaclePrediction",
    "REPORT_Q",
    "REPORT_R",
    "check_settings",
    "load_expert_settings",
]


class SettingsError(ValueError):
    """A settings table or override that does not fit its schema; the message names
    where it came from (file and table, or ``load_policy``) and the key."""


def _default_of(f: Any) -> Any:
    return f.default if f.default is not MISSING else f.default_factory()


def _check_value(where: str, name: str, value: Any, default: Any) -> Any:
    """``value`` converted to the type of ``default`` (bool, int, float, str or a tuple
    of floats), or a :class:`SettingsError` naming ``where`` and ``name``."""

    def wrong(kind: str) -> SettingsError:
        return SettingsError(f"{where}: {name} must be {kind}, got {value!r}")

    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise wrong("true or false (a boolean, not a string)")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise wrong("an integer")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise wrong("a number")
        return float(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise wrong("a string")
        return value
    if isinstance(default, tuple):
        if isinstance(value, str | bytes) or not isinstance(value, list | tuple):
            raise wrong("a list of numbers")
        if any(isinstance(v, bool) or not isinstance(v, int | float) for v in value):
            raise wrong("a list of numbers")
        return tuple(float(v) for v in value)
    return value  # pragma: no cover - every field has one of the types above


def check_settings(cls: type, table: Mapping[str, Any], where: str) -> dict[str, Any]:
    """Keys and value types of ``table`` checked against the dataclass ``cls``.

    :param where: what to name in errors, e.g. ``"agents/mpc_expert.toml [mpc]"``.
    :returns: the table with its values converted (lists to tuples, ints to floats).
    :raises SettingsError: an unknown key (the valid ones listed) or a wrong type.
    """
    if not isinstance(table, Mapping):
        raise SettingsError(f"{where} must be a table of settings, got {table!r}")
    known = {f.name: f for f in fields(cls)}
    unknown = sorted(set(table) - set(known))
    if unknown:
        raise SettingsError(f"{where}: unknown setting(s) {unknown}; valid: {sorted(known)}")
    return {k: _check_value(where, k, v, _default_of(known[k])) for k, v in table.items()}


REPORT_Q: tuple[float, ...] = (
    120.0, 100.0, 100.0,
    1e-3, 1e-3, 1e-3, 1.0,
    1.0, 1.0, 1.0,
    1e-5, 1e-5, 1e-5,
)  # fmt: skip
"""State weights of cost (1), as printed in the report (order of zeta)."""

REPORT_R: tuple[float, ...] = (0.8, 0.8, 0.8, 0.8)
"""Control weights of cost (1), as printed, read per control_scale_rpm^2."""


class ModelName(StrEnum):
    """Which model the OCP plans with."""

    ROTOR = "rotor"
    """The report's 13-state model; controls are the four rotor speeds."""
    ATTITUDE = "attitude"
    """The drone behind its onboard attitude controller (9 states; controls are roll,
    pitch, yaw-rate setpoints and collective thrust): for ``send_setpoint`` flight."""


ATTITUDE_Q: tuple[float, ...] = (120.0, 100.0, 100.0, 1.0, 1.0, 1.0, 1e-3, 1e-3, 1.0)
"""State weights of the attitude model (p, world v, roll, pitch, yaw): the report's
position and velocity weights, its attitude weights (1e-3 on tilt, 1 on yaw)."""

ATTITUDE_R: tuple[float, ...] = (300.0, 300.0, 10.0, 300.0)
"""Weights on (roll sp rad, pitch sp rad, yaw-rate sp rad/s, (T - m g) / (m g))."""


class SolverName(ChoiceEnum, what="MPC solver"):
    """Available OCP solvers."""

    IPOPT_SEED = "ipopt-seed"
    """The report's method: the NLP rebuilt with CasADi's Opti and solved by IPOPT each step."""
    IPOPT = "ipopt"
    """The same NLP built once as an IPOPT nlpsol, warm-started (a converged reference)."""
    ACADOS_RTI = "acados-rti"
    """acados SQP real-time iteration with partial-condensing HPIPM (the real-time solver)."""


_RANGES: tuple[tuple[str, float, float, str, str], ...] = (
    ("control_scale_rpm", 0.0, 1e5, "RPM", "the unit of the solver's control; R is per unit^2"),
    ("safety_margin_m", 0.0, 1.0, "m",
     "added to the keep-out radius 3d; < 0 would plan inside the keep-out"),
    ("max_tilt_rad", 0.0, math.pi / 2, "rad", "the roll / pitch setpoint bound"),
    ("max_yaw_rate_radps", 0.0, 4 * math.pi, "rad/s", "the yaw-rate setpoint bound"),
)  # fmt: skip
"""Physical range of each scalar setting of :class:`MPCConfig`: name, low, high, unit, why."""
_POSITIVE = {"control_scale_rpm", "max_tilt_rad", "max_yaw_rate_radps"}
"""Settings of :data:`_RANGES` that must exceed their low end (not equal it)."""


@dataclass(frozen=True)
class MPCConfig:
    """Everything that defines the OCP and how it is solved.

    :param horizon: number of shooting intervals N (-).
    :param dt_s: shooting interval tau_s (s).
    :param q_diag: state weights Q (13,), see module docstring.
    :param r_diag: control weights R (4,) per control_scale_rpm^2.
    :param control_scale_rpm: unit of the solver's control deviation from hover (RPM).
    :param offset_free_reference: R penalises the control's deviation from the steady
        hover of the model *with* the disturbance estimate (offset-free MPC's
        steady-state target), not from the nominal hover. Off, a drone 18 % lighter than
        the model oscillated about the target at the rate bound (docs/mpc.md §6).
    :param terminal_weight: Q_N = terminal_weight * Q on the last state (-); 0 = report.
    :param obstacle_avoidance: impose the keep-out constraint (5).
    :param safety_margin_m: added to params.safety_radius_m in the constraint (m); the
        keep-out that must hold in closed loop is params.safety_radius_m itself.
    :param keep_out_radii_m: None (default): the keep-out (5) is the sphere of radius
        params.safety_radius_m + safety_margin_m. (rx, ry, rz) (m, each > 0): the
        axis-aligned ellipsoid (dx/rx')^2 + (dy/ry')^2 + (dz/rz')^2 >= 1 instead, with
        r' = r + safety_margin_m on each axis: taller than wide keeps the ego out of the
        other drone's downwash (docs/downwash.md).
    :param slack_l1: L1 penalty on velocity / rate bound violations (per unit).
    :param slack_l2: L2 penalty on velocity / rate bound violations (per unit^2).
    :param solver: one of :class:`SolverName`.
    :param model: one of :class:`ModelName`; ``attitude`` uses ``attitude_q_diag``,
        ``attitude_r_diag`` and ``max_tilt_rad`` instead of q_diag / r_diag.
    :param attitude_q_diag: state weights of the attitude model (9,).
    :param attitude_r_diag: control weights of the attitude model (4,).
    :param attitude_change_r_diag: weights S (4,) of the attitude model's cost on the
        change of each control from the one before it, 1/2 |du_k - du_{k-1}|_S^2, the
        first measured from the control in flight (the last one sent), in the units of
        ``attitude_r_diag`` (zeros: the report's OCP, no such term). It smooths the
        setpoints (a plan from hover cannot ask for the full tilt in one step) and leaves
        the position loop (R) as stiff.
    :param max_tilt_rad: bound on the roll and pitch setpoints (rad).
    :param max_yaw_rate_radps: bound on the yaw-rate setpoint (rad/s).
    :param ipopt_max_iter: iteration cap for the IPOPT solvers (-).
    :param rti_warmup_iterations: RTI iterations on the first solve after a reset (-).
    :param rti_iterations: RTI iterations on every later solve (-): 1 is the real-time
        iteration; more converge further from a poor linearisation point (a teacher
        labelling states another policy drove into, :mod:`cf_overtake.policies.iterated_mpc`).
    :param max_plan_reuse: how many steps a shifted plan may stand in for failed solves (-).
    """

    horizon: int = 20
    dt_s: float = 0.02
    q_diag: tuple[float, ...] = REPORT_Q
    r_diag: tuple[float, ...] = REPORT_R
    control_scale_rpm: float = 1000.0
    offset_free_reference: bool = True
    terminal_weight: float = 100.0
    obstacle_avoidance: bool = True
    safety_margin_m: float = 0.01
    keep_out_radii_m: tuple[float, float, float] | None = None
    slack_l1: float = 1e4
    slack_l2: float = 1e4
    solver: str = SolverName.ACADOS_RTI.value
    ipopt_max_iter: int = 200
    rti_warmup_iterations: int = 10
    rti_iterations: int = 1
    max_plan_reuse: int = 5
    model: str = ModelName.ROTOR.value
    attitude_q_diag: tuple[float, ...] = ATTITUDE_Q
    attitude_r_diag: tuple[float, ...] = ATTITUDE_R
    attitude_change_r_diag: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    max_tilt_rad: float = math.radians(20.0)
    max_yaw_rate_radps: float = math.radians(90.0)

    def __post_init__(self) -> None:
        for f in fields(self):
            value = _check_value("MPCConfig", f.name, getattr(self, f.name), _default_of(f))
            object.__setattr__(self, f.name, value)
        object.__setattr__(self, "keep_out_radii_m", _radii(self.keep_out_radii_m))
        SolverName.parse(self.solver)
        try:
            ModelName(self.model)
        except ValueError:
            raise ValueError(
                f"unknown MPC model {self.model!r}; available: {[m.value for m in ModelName]}"
            ) from None
        for name in ("rti_warmup_iterations", "rti_iterations", "ipopt_max_iter"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)!r}")
        if self.max_plan_reuse < 0:
            raise ValueError(f"max_plan_reuse must be >= 0, got {self.max_plan_reuse!r}")
        if not (isinstance(self.horizon, int) and self.horizon >= 1):
            raise ValueError(f"horizon must be a positive integer, got {self.horizon!r}")
        if not (math.isfinite(self.dt_s) and self.dt_s > 0):
            raise ValueError(f"dt_s must be a positive time in seconds, got {self.dt_s!r}")
        if len(self.q_diag) != 13 or len(self.r_diag) != 4:
            raise ValueError(
                f"q_diag needs 13 weights and r_diag 4, got {len(self.q_diag)} and "
                f"{len(self.r_diag)}"
            )
        if len(self.attitude_q_diag) != 9 or len(self.attitude_r_diag) != 4:
            raise ValueError("attitude_q_diag needs 9 weights and attitude_r_diag 4")
        if len(self.attitude_change_r_diag) != 4:
            raise ValueError(
                f"attitude_change_r_diag needs 4 weights, got {len(self.attitude_change_r_diag)}"
            )
        for name in ("q_diag", "r_diag", "attitude_q_diag", "attitude_r_diag",
                     "attitude_change_r_diag", "terminal_weight", "slack_l1",
                     "slack_l2"):  # fmt: skip
            value = getattr(self, name)
            if not all(
                0 <= w < math.inf for w in (value if isinstance(value, tuple) else (value,))
            ):
                raise ValueError(f"{name} must be finite and >= 0 (weights), got {value!r}")
        for name in ("r_diag", "attitude_r_diag"):
            if not all(w > 0 for w in getattr(self, name)):
                raise ValueError(f"{name} must be > 0 (R is positive definite), got "
                                 f"{getattr(self, name)!r}")  # fmt: skip
        # Physical ranges, written so that NaN fails them (a comparison with NaN is False).
        for name, low, high, unit, why in _RANGES:
            value = getattr(self, name)
            if not low <= value <= high or (name in _POSITIVE and not value > low):
                raise ValueError(
                    f"{name} must lie in {'(' if name in _POSITIVE else '['}{low}, {high}] "
                    f"{unit} ({why}), got {value!r}"
                )

    def with_(self, **changes: Any) -> MPCConfig:
        """A copy with some fields changed (validated)."""
        return replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (TOML/JSON friendly)."""
        d = asdict(self)
        for key in ("q_diag", "r_diag", "attitude_q_diag", "attitude_r_diag",
                    "attitude_change_r_diag"):  # fmt: skip
            d[key] = list(d[key])
        if d["keep_out_radii_m"] is None:  # TOML has no None: absent means the sphere
            del d["keep_out_radii_m"]
        else:
            d["keep_out_radii_m"] = list(d["keep_out_radii_m"])
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], where: str = "MPC settings") -> MPCConfig:
        """Build from a dict; unknown keys and wrong types raise a :class:`SettingsError`
        naming ``where`` and the key (the valid keys listed)."""
        checked = check_settings(cls, d, where)
        try:
            return cls(**checked)
        except ValueError as e:
            raise SettingsError(f"{where}: {e}") from None

    @classmethod
    def from_toml(cls, path: str | Path, table: str = "mpc") -> MPCConfig:
        """Read the ``[table]`` of a TOML file (e.g. ``agents/mpc_expert.toml``)."""
        data = _read_toml(Path(path))
        if table not in data:
            raise SettingsError(f"{path} has no [{table}] table")
        return cls.from_dict(data[table], f"{path} [{table}]")


def _radii(value: Any) -> tuple[float, float, float] | None:
    """keep_out_radii_m: None, or three finite radii > 0 (m) as a tuple of floats."""
    if value is None:
        return None
    if (
        isinstance(value, str | bytes)
        or not isinstance(value, list | tuple)
        or len(value) != 3
        or any(isinstance(v, bool) or not isinstance(v, int | float) for v in value)
    ):
        raise ValueError(
            f"keep_out_radii_m must be three radii (rx, ry, rz) in m, or absent for the "
            f"sphere, got {value!r}"
        )
    radii = tuple(float(v) for v in value)
    if not all(0.0 < v < math.inf for v in radii):  # NaN fails too
        raise ValueError(
            f"keep_out_radii_m must be finite radii > 0 m (the keep-out ellipsoid), got {value!r}"
        )
    return radii  # type: ignore[return-value]


class ObstaclePrediction(ChoiceEnum, what="obstacle prediction"):
    """How the MPC policy predicts the other drone over the horizon."""

    CONSTANT_VELOCITY = "constant_velocity"
    """From the observed position and velocity (what a real flight can do)."""
    PRIVILEGED = "privileged"
    """The scenario's true motion (needs ``MPCPolicy.set_scenario``)."""


@dataclass(frozen=True)
class MPCPolicySettings:
    """How the MPC policy uses its MPC (the ``[policy]`` table of the expert's settings).

    :param obstacle_prediction: ``"constant_velocity"`` (from the observation) or
        ``"privileged"`` (the scenario's true motion).
    :param compensate_delay: predict the state over the known action / observation delays.
    :param disturbance_gain: per-step gain of the acceleration-disturbance estimate in
        [0, 1] (0 = off).
    :param disturbance_limit_mps2: bound on each component of that estimate (m/s^2).
    """

    obstacle_prediction: str = "constant_velocity"
    compensate_delay: bool = True
    disturbance_gain: float = 0.05
    disturbance_limit_mps2: float = 3.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = _check_value(
                "MPC policy settings", f.name, getattr(self, f.name), _default_of(f)
            )
            object.__setattr__(self, f.name, value)
        ObstaclePrediction.parse(self.obstacle_prediction)
        if not 0.0 <= self.disturbance_gain <= 1.0:
            raise ValueError(f"disturbance_gain must lie in [0, 1], got {self.disturbance_gain!r}")
        if not (math.isfinite(self.disturbance_limit_mps2) and self.disturbance_limit_mps2 >= 0):
            raise ValueError(
                "disturbance_limit_mps2 must be a finite acceleration >= 0 (m/s^2), "
                f"got {self.disturbance_limit_mps2!r}"
            )


@dataclass(frozen=True)
class ExpertSettings:
    """An MPC expert's settings file: its ``[mpc]`` and ``[policy]`` tables, validated."""

    mpc: MPCConfig = MPCConfig()
    policy: MPCPolicySettings = MPCPolicySettings()

    def with_overrides(
        self, overrides: Mapping[str, Any], where: str = "load_policy option"
    ) -> ExpertSettings:
        """A copy with keyword overrides applied: names of :class:`MPCPolicySettings`
        or :class:`MPCConfig` fields, checked like the file's keys.

        :raises SettingsError: an unknown name (both tables' names listed) or a wrong type.
        """
        policy_names = {f.name for f in fields(MPCPolicySettings)}
        mpc_names = {f.name for f in fields(MPCConfig)}
        unknown = sorted(set(overrides) - policy_names - mpc_names)
        if unknown:
            raise SettingsError(
                f"{where}: unknown MPC option(s) {unknown}; valid: [policy] "
                f"{sorted(policy_names)} or [mpc] {sorted(mpc_names)}"
            )
        policy = {k: v for k, v in overrides.items() if k in policy_names}
        mpc = {k: v for k, v in overrides.items() if k in mpc_names}
        try:
            return ExpertSettings(
                mpc=self.mpc.with_(**check_settings(MPCConfig, mpc, where)) if mpc else self.mpc,
                policy=replace(self.policy, **check_settings(MPCPolicySettings, policy, where)),
            )
        except SettingsError:
            raise
        except ValueError as e:
            raise SettingsError(f"{where}: {e}") from None


_TABLES = ("mpc", "policy")


def _read_toml(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise FileNotFoundError(f"MPC settings file {path} not found")
    try:
        with path.open("rb") as f:
            return tomllib.load(f)
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise SettingsError(f"{path} is not a valid TOML settings file: {e}") from None


def load_expert_settings(path: str | Path) -> ExpertSettings:
    """Read and validate an MPC expert's settings file (``[mpc]`` and ``[policy]``).

    :raises SettingsError: not TOML, an unknown table or key, a wrong type, no ``[mpc]``
        table (an empty file is not silently the defaults); the file and key are named.
    :raises FileNotFoundError: no such file.
    """
    path = Path(path)
    data = _read_toml(path)
    unknown = sorted(set(data) - set(_TABLES))
    if unknown:
        raise SettingsError(
            f"{path}: unknown table(s) {['[' + t + ']' for t in unknown]}; "
            f"valid: {['[' + t + ']' for t in _TABLES]}"
        )
    if "mpc" not in data:
        raise SettingsError(f"{path} has no [mpc] table (an MPC settings file needs one)")
    mpc = MPCConfig.from_dict(data["mpc"], f"{path} [mpc]")
    where = f"{path} [policy]"
    policy_table = check_settings(MPCPolicySettings, data.get("policy", {}), where)
    try:
        return ExpertSettings(mpc, MPCPolicySettings(**policy_table))
    except ValueError as e:
        raise SettingsError(f"{where}: {e}") from None
