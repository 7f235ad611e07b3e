"""How to fly (:class:`FlightConfig`) and how a flight ended (:class:`FlightResult`)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from enum import StrEnum
from typing import Any

from cf_overtake.envs.actions import ControlMode
from cf_overtake.hardware.supervisor import SupervisorCounters
from cf_overtake.hardware.telemetry import FlightLog

__all__ = ["FlightConfig", "FlightResult", "Outcome", "Phase"]


class Phase(StrEnum):
    """Where the flight is."""

    TAKEOFF = "takeoff"
    POLICY = "policy"
    LAND = "land"
    BLIND_LAND = "blind_land"


class Outcome(StrEnum):
    """How the flight ended."""

    LANDED = "landed"
    """Landed with feedback, then stop/notify."""
    LANDED_BLIND = "landed_blind"
    """Landed open loop (no fresh estimate), then stop/notify."""
    STOPPED = "stopped"
    """Motors stopped by the supervisor (breach while low), or on an error / second Ctrl-C."""
    LINK_LOST = "link_lost"
    """Connection lost: stop/notify attempted, the firmware's watchdog takes over."""
    DRY_RUN = "dry_run"
    """Nothing was sent."""
    REFUSED = "refused"
    """Refused before take-off (supervisor, battery, estimate): nothing flew."""
    SIM_UNSTABLE = "sim_unstable"
    """The simulated drone's physics diverged (MuJoCo): the flight is void, a failure."""


@dataclass(frozen=True)
class FlightConfig:
    """How to fly.

    :param control: the policy's control mode ("attitude" or "rotor_speeds").
    :param control_dt_s: control period (s); 0.02 = 50 Hz, the state log's period.
    :param policy_delay_steps: the round trip an attitude-mode policy compensates (the
        report's tau_r + tau_c + tau_t), in control periods; 1 = 20 ms. Measured in the
        simulated link (5 + 10 ms radio): without it the attitude-mode MPC came within
        0.072 m of the obstacle in ``overtake``; with it, 0.146 m. Not given to
        rotor-speed policies: what they would predict with (rotor speeds) is not what
        the drone's PID applies.
    :param max_tilt_step_deg: attitude mode: roll and pitch setpoints move at most this
        far per control step from the ones sent before (deg; level at the hand-over),
        for any policy (:class:`~cf_overtake.policies.tilt_step_limit.TiltStepLimit`);
        None: as the policy asks. A student that learned the expert's jump from hover to
        its 20° tilt bound sends it in one 20 ms step at the hand-over (up to 24.6° in
        the env); within 7.5° it flew as well (docs/student.md §10). The fly path's MPC
        moves up to ~7.6° in a step: the limit binds it on rare steps.
    :param sync_to_estimates: tick on each new estimate (else on a fixed clock).
    :param min_tick_gap: never two ticks closer than this many periods (-).
    :param max_tick_gap: tick after this many periods even without an estimate (-).
    :param compute_deadline_s: longest policy compute time (s); None = 0.8 period.
    :param threaded_policy: run the policy in a worker thread (real time); off for a
        simulated clock.
    :param takeoff_speed_mps: climb speed of the take-off reference (m/s).
    :param transit_speed_mps: horizontal speed to the start point, if needed (m/s).
    :param settle_s: hover this long within settle_tolerance_m before the hand-over (s).
    :param settle_tolerance_m: position tolerance of the hover before the hand-over (m).
    :param takeoff_margin_s: land if the settled hover at the start is not reached
        this long after the planned climb, move and ``settle_s`` (s) (see
        :meth:`~cf_overtake.hardware.references.TakeoffPlan.budget_s`).
    :param liftoff_check_s: still on the floor this long into the take-off: arm and
        unlock again (a lost packet) (s). 2 s: a drone 20 % heavier than the model
        leaves the floor only once the climb reference has run ~0.9 s ahead of it.
    :param liftoff_attempts: give up (and stop) after this many take-off attempts (-).
    :param policy_timeout_s: land if the target is not reached by then (s).
    :param target_tolerance_m: the target counts as reached within this distance (m).
    :param hold_at_target_s: keep the policy flying this long after reaching it (s).
    :param landing_speed_mps: descent speed of the landing reference (m/s).
    :param motors_off_height_m: stop the motors below this height above the take-off
        point when landing (m).
    :param landing_timeout_s: stop the motors after this long landing (s).
    :param blind_descent_mps: descent speed of a landing without feedback (m/s).
    :param blind_brake_tilt_rad: tilt used to cancel the last known horizontal velocity (rad).
    :param arm_wait_s: wait after the arming request before unlocking (s), as cflib's examples.
    :param arming_attempts: send the arming request this many times if the supervisor
        does not report armed (a lost packet) before refusing (-).
    :param first_estimate_timeout_s: give up if no settled estimate arrives within this (s).
    :param settle_window_s: the estimate must stay still this long before arming (s).
    :param estimate_settle_m: ... within this range on each axis (m).
    :param dry_run: never command the motors (see module doc).
    :param dry_run_s: how long a dry run runs the policy (s).
    """

    control: str = "attitude"
    control_dt_s: float = 0.02
    policy_delay_steps: int = 1
    max_tilt_step_deg: float | None = 7.5
    sync_to_estimates: bool = True
    min_tick_gap: float = 0.5
    max_tick_gap: float = 1.25
    compute_deadline_s: float | None = None
    threaded_policy: bool = True
    takeoff_speed_mps: float = 0.3
    transit_speed_mps: float = 0.2
    settle_s: float = 1.0
    settle_tolerance_m: float = 0.05
    takeoff_margin_s: float = 5.0
    liftoff_check_s: float = 2.0
    liftoff_attempts: int = 3
    policy_timeout_s: float = 15.0
    target_tolerance_m: float = 0.05
    hold_at_target_s: float = 0.5
    landing_speed_mps: float = 0.3
    motors_off_height_m: float = 0.02
    landing_timeout_s: float = 10.0
    blind_descent_mps: float = 0.3
    blind_brake_tilt_rad: float = math.radians(6.0)
    arm_wait_s: float = 1.0
    arming_attempts: int = 3
    first_estimate_timeout_s: float = 5.0
    settle_window_s: float = 0.5
    estimate_settle_m: float = 0.01
    dry_run: bool = False
    dry_run_s: float = 5.0

    def env_config(self) -> dict[str, Any]:
        """The env kwargs the policy is made for (for ``load_policy``)."""
        attitude = str(self.control) == str(ControlMode.ATTITUDE)
        return {
            "control": self.control,
            "control_dt_s": self.control_dt_s,
            "action_delay_steps": self.policy_delay_steps if attitude else 0,
        }


@dataclass
class FlightResult:
    """What happened, in figures (JSON-able through :meth:`summary`)."""

    outcome: Outcome
    reason: str
    reached_target: bool = False
    time_to_target_s: float = float("nan")
    final_distance_to_target_m: float = float("nan")
    """Distance to the target at the end of the policy phase (m)."""
    min_obstacle_distance_m: float = float("nan")
    flight_time_s: float = 0.0
    policy_ticks: int = 0
    compute_ms_median: float = float("nan")
    compute_ms_p95: float = float("nan")
    compute_ms_max: float = float("nan")
    slipped_ticks: int = 0
    setpoint_step_rms_deg: float = float("nan")
    """RMS change of the roll and pitch setpoints from one policy tick to the next (deg)."""
    setpoint_step_max_deg: float = float("nan")
    """Largest such change (deg)."""
    hover_thrust_scale: float = float("nan")
    """Hover thrust the take-off measured over the nominal weight (-); the policy's
    thrust is scaled by it."""
    interrupted: bool = False
    min_true_separation_m: float = float("nan")
    """Closest the two true states came over the flight (m), simulator with an obstacle
    drone only: the clearance that counts."""
    max_obstacle_tracking_error_m: float = float("nan")
    """Largest distance of the measured obstacle drone from its path while the policy
    flew (m); nan without an obstacle drone."""
    obstacle_outcome: str = ""
    """How the obstacle drone ended ("landed", "stopped"); "" without one."""
    obstacle_reason: str = ""
    counters: SupervisorCounters = field(default_factory=SupervisorCounters)
    log: FlightLog = field(default_factory=FlightLog)

    def summary(self) -> dict[str, Any]:
        """The figures without the log."""
        out = {k: v for k, v in asdict(self).items() if k not in ("log", "counters")}
        out["outcome"] = str(self.outcome)
        out["counters"] = asdict(self.counters)
        return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in out.items()}
