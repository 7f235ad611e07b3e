"""Physical constants of the Crazyflie 2.1: the one source of truth.

Table I of the report, its state and input limits, the obstacle keep-out radius
(3 arm lengths) and the onboard firmware's constants. The MJCF scene, the dynamics,
the MPC and the hardware wrapper all read their numbers from here; nothing else in
the package writes a physical constant.

Derived values (hover speed, safety radius, ...) are properties, so a randomised
copy made with :func:`dataclasses.replace` stays self-consistent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

__all__ = [
    "CrazyflieParams",
    "FirmwareParams",
    "DEFAULT_PARAMS",
    "DEFAULT_FIRMWARE",
    "ROTOR_SIGNS_XY",
    "ROTOR_SPIN_Z",
    "PROP_RADIUS_M",
    "COLLISION_HALF_HEIGHT_M",
]

PROP_RADIUS_M: float = 0.0225
"""Propeller radius of the Crazyflie 2.1 (45 mm propellers) (m). A drone's extent from
its centre is the arm plus this: d + 0.0225 = 0.0685 m, and two drones' propeller disks
touch at 2 * 0.0685 = 0.137 m, just inside the keep-out 3d = 0.138 m."""

COLLISION_HALF_HEIGHT_M: float = 0.005
"""Half thickness of the flat collision cylinder of each drone (m). Small enough that the
cylinder's bounding sphere, sqrt((d + prop)^2 + h^2) = 0.0687 m, stays within 1.5 d:
two drones can then touch, in any attitude, only at a centre distance below 3d."""


@dataclass(frozen=True)
class CrazyflieParams:
    """Rigid-body and rotor model of the Crazyflie 2.1 (report, Table I) and its limits.

    :param mass_kg: total mass m (kg).
    :param arm_m: arm length d, centre to rotor (m).
    :param ixx_kgm2: moment of inertia about body x (kg m^2).
    :param iyy_kgm2: moment of inertia about body y (kg m^2).
    :param izz_kgm2: moment of inertia about body z (kg m^2).
    :param ct_n_per_rpm2: thrust coefficient Ct: thrust = Ct * Omega^2 (N / RPM^2).
    :param cd_nm_per_rpm2: drag-torque coefficient Cd: torque = Cd * Omega^2 (N m / RPM^2).
    :param gravity_mps2: gravitational acceleration g (m/s^2).
    :param rpm_max: rotor speed limit U_max (RPM); rotor speeds lie in [0, rpm_max].
    :param position_bound_m: |x|, |y|, |z| <= this (m), constraint (6).
    :param velocity_bound_mps: |v_i| <= this for body-frame velocity (m/s), constraint (6).
    :param rate_bound_radps: |omega_i| <= this for body rates (rad/s), constraint (6).
    :param safety_radius_arms: obstacle keep-out radius in arm lengths (constraint (5): 3d).
    """

    mass_kg: float = 0.031
    arm_m: float = 0.046
    ixx_kgm2: float = 1.395e-5
    iyy_kgm2: float = 1.395e-5
    izz_kgm2: float = 2.173e-5
    ct_n_per_rpm2: float = 3.25e-10
    cd_nm_per_rpm2: float = 7.93e-12
    gravity_mps2: float = 9.81
    rpm_max: float = 22000.0
    position_bound_m: float = 1.5
    velocity_bound_mps: float = 0.25
    rate_bound_radps: float = math.pi / 4
    safety_radius_arms: float = 3.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(
                    f"CrazyflieParams.{f.name} must be a finite positive number, got {value!r}"
                )

    # ------------------------------------------------------------------ derived
    @property
    def weight_n(self) -> float:
        """Weight m g (N)."""
        return self.mass_kg * self.gravity_mps2

    @property
    def hover_rpm(self) -> float:
        """Rotor speed at which the four rotors carry the weight: sqrt(m g / (4 Ct)) (RPM)."""
        return math.sqrt(self.weight_n / (4.0 * self.ct_n_per_rpm2))

    @property
    def thrust_max_n(self) -> float:
        """Collective thrust at U_max on all four rotors (N)."""
        return 4.0 * self.ct_n_per_rpm2 * self.rpm_max**2

    @property
    def thrust_to_weight(self) -> float:
        """Thrust-to-weight ratio at U_max (-)."""
        return self.thrust_max_n / self.weight_n

    @property
    def safety_radius_m(self) -> float:
        """Minimum centre-to-centre distance to the obstacle drone, 3d (m)."""
        return self.safety_radius_arms * self.arm_m

    @property
    def extent_radius_m(self) -> float:
        """Centre to propeller tip, d + PROP_RADIUS_M: the radius of the collision
        cylinder (m)."""
        return self.arm_m + PROP_RADIUS_M

    @property
    def rotor_offset_m(self) -> float:
        """|x| = |y| of each rotor in the body frame, d / sqrt(2) (m)."""
        return self.arm_m / math.sqrt(2.0)

    @property
    def yaw_torque_per_thrust_m(self) -> float:
        """Reaction torque per unit rotor thrust, Cd / Ct (m)."""
        return self.cd_nm_per_rpm2 / self.ct_n_per_rpm2

    @property
    def inertia_kgm2(self) -> tuple[float, float, float]:
        """Diagonal of the inertia matrix J (kg m^2)."""
        return (self.ixx_kgm2, self.iyy_kgm2, self.izz_kgm2)

    def scaled(self, **factors: float) -> CrazyflieParams:
        """A copy with fields multiplied by factors, e.g. ``scaled(mass_kg=1.1)``."""
        unknown = set(factors) - {f.name for f in fields(self)}
        if unknown:
            raise ValueError(
                f"unknown parameter(s) {sorted(unknown)}; "
                f"choose from {[f.name for f in fields(self)]}"
            )
        return replace(self, **{k: getattr(self, k) * v for k, v in factors.items()})


# Rotor layout (docs/model.md §5): body x forward, y left, z up.
# M1 front-right, M2 back-right, M3 back-left, M4 front-left.
ROTOR_SIGNS_XY: tuple[tuple[int, int], ...] = ((1, -1), (-1, -1), (-1, 1), (1, 1))
"""(sign of x, sign of y) of rotors M1..M4; each rotor sits at (sx d/sqrt2, sy d/sqrt2, 0)."""

ROTOR_SPIN_Z: tuple[int, ...] = (-1, 1, -1, 1)
"""Sign of each rotor's reaction torque about body z: M1, M3 counter-clockwise (-z)."""


@dataclass(frozen=True)
class FirmwareParams:
    """Constants of the Crazyflie firmware that the hardware wrapper and the
    onboard-like attitude controller of the simulator need (docs/crazyflie.md).

    Gains are the firmware's defaults (``platform_defaults_cf2.h``) for
    ``attitude_pid_controller.c``: attitude loop in degrees, rate loop in deg/s with its
    output in motor-command units (0..65535 per motor).

    :param motor_thrust_max_n: thrust of one motor at command 65535 (N); 0.12 N in
        current firmware for the CF2.1 with standard propellers (0.1125 N in older ones).
    :param thrust_cmd_max: full-scale thrust command (-).
    :param thrust_cmd_clip: the firmware clips commands above this (-).
    :param thrust_cmd_min_active: commands below this are treated as 0 (-).
    :param watchdog_level_s: the firmware levels the drone after this long without setpoints (s).
    :param watchdog_lock_s: ... and locks it until reboot after this long (s).
    :param emergency_stop_watchdog_s: once the supervisor's emergency-stop watchdog has
        been fed, a feed later than this stops the motors until reboot (s);
        ``DEFAULT_EMERGENCY_STOP_WATCHDOG_TIMEOUT`` of ``supervisor.c``.
    :param vbat_low_v: battery voltage below which take-off is refused (V).
    :param vbat_critical_v: battery voltage at which a flight is ended (V).
    """

    motor_thrust_max_n: float = 0.12
    thrust_cmd_max: int = 65535
    thrust_cmd_clip: int = 60000
    thrust_cmd_min_active: int = 1000
    attitude_kp: tuple[float, float, float] = (6.0, 6.0, 6.0)
    attitude_ki: tuple[float, float, float] = (3.0, 3.0, 1.0)
    attitude_kd: tuple[float, float, float] = (0.0, 0.0, 0.35)
    rate_kp: tuple[float, float, float] = (250.0, 250.0, 120.0)
    rate_ki: tuple[float, float, float] = (500.0, 500.0, 16.7)
    rate_kd: tuple[float, float, float] = (2.5, 2.5, 0.0)
    attitude_integral_limit_deg: tuple[float, float, float] = (20.0, 20.0, 360.0)
    rate_integral_limit_dps: tuple[float, float, float] = (33.3, 33.3, 166.7)
    watchdog_level_s: float = 0.5
    watchdog_lock_s: float = 2.0
    emergency_stop_watchdog_s: float = 1.0
    vbat_low_v: float = 3.2
    vbat_critical_v: float = 3.0


DEFAULT_PARAMS = CrazyflieParams()
DEFAULT_FIRMWARE = FirmwareParams()
