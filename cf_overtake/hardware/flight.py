"""One flight, the same on the radio and in the simulator.

    connect (the caller's ``with link:``) -> first estimate -> battery check (with
    the sag under load) -> the firmware supervisor's state (refuse if locked, tumbled,
    crashed ...) -> arm -> the supervisor says armed (the request again if lost)
    -> one zero-thrust setpoint (unlocks the thrust) -> take off to the scenario's start
    (the report's hover at z = 0.5 m) within a budget from the planned path, learning
    the hover thrust -> hand over to the policy at 50 Hz (its thrust scaled by the
    hover thrust learnt) -> on success, timeout or Ctrl-C: land
    -> ``send_stop_setpoint`` then ``send_notify_setpoint_stop`` -> (the caller closes
    the link)

With an obstacle drone (:class:`~cf_overtake.hardware.obstacle_drone.ObstacleDrone`):
its pre-flight checks come first, then the ego's; it takes off and is in place and
steady before the ego arms; the ego's hand-over waits for it to be steady; each tick its
verdict (link, estimate, battery, path) is checked and any fault lands the ego; when the
ego lands, the obstacle lands too (or holds until the ego is down if they are close);
after the ego's loop it is landed and stopped on every exit path.

The stop sequence is sent on every exit path once the drone is armed: a normal
landing, a safety stop, an exception anywhere, a second Ctrl-C. The
:class:`~cf_overtake.hardware.supervisor.SafetySupervisor` is consulted every tick;
see its module for what each fault triggers. Setpoints are streamed every tick
(50 Hz, above the firmware's 500 ms watchdog) from the unlock to the stop.

``dry_run``: connect, log, run the policy on the live estimate and print the state
and the setpoints it would send; nothing is ever sent to the motors (no arming, no
setpoint, no stop).

This module is the state machine (phases, ticks, aborts, the stop on every exit); the
pre-flight checks and the arming are :mod:`~cf_overtake.hardware.flight_checks`, the
figures of the result :mod:`~cf_overtake.hardware.flight_report`.
"""

from __future__ import annotations

import logging
import math

import numpy as np

from cf_overtake import quaternion as quat
from cf_overtake.envs.actions import AttitudeCommand, ControlMode, world_to_heading
from cf_overtake.envs.observation import build_observation
from cf_overtake.envs.scenarios import Scenario
from cf_overtake.hardware.control import HoverController, level_hover
from cf_overtake.hardware.conversions import ZERO_SETPOINT, AttitudeSetpoint, attitude_to_setpoint
from cf_overtake.hardware.flight_checks import (
    EstimateError,
    arm,
    check_firmware_supervisor,
    wait_for_settled_estimate,
)
from cf_overtake.hardware.flight_config import FlightConfig, FlightResult, Outcome, Phase
from cf_overtake.hardware.flight_report import summarise_flight
from cf_overtake.hardware.link import (
    Link,
    SimulationUnstableError,
    StateEstimate,
)
from cf_overtake.hardware.obstacle_drone import ObstacleSource, PlannedObstacle
from cf_overtake.hardware.policy_runner import PolicyError, PolicyRunner
from cf_overtake.hardware.references import (
    BlindLanding,
    TakeoffPlan,
    landing_reference,
    plan_blind_landing,
)
from cf_overtake.hardware.supervisor import (
    SafetyAction,
    SafetySupervisor,
    SupervisorConfig,
    Verdict,
)
from cf_overtake.hardware.telemetry import FlightLog, LiveView, TickRecord
from cf_overtake.params import DEFAULT_FIRMWARE, DEFAULT_PARAMS, CrazyflieParams, FirmwareParams
from cf_overtake.policies.base import Policy

__all__ = ["FlightConfig", "FlightResult", "Outcome", "Phase", "EstimateError", "fly"]

logger = logging.getLogger(__name__)


class _AbortFlightError(Exception):
    """Internal: leave the tick loop with an outcome (the stop is sent by the caller)."""

    def __init__(self, outcome: Outcome, reason: str) -> None:
        super().__init__(reason)
        self.outcome = outcome
        self.reason = reason


class _Flight:
    """The state machine of one flight (see :func:`fly`)."""

    def __init__(
        self,
        link: Link,
        policy: Policy,
        scenario: Scenario,
        config: FlightConfig,
        supervisor: SafetySupervisor,
        params: CrazyflieParams,
        firmware: FirmwareParams,
        live: LiveView,
        log: FlightLog | None = None,
        obstacle: ObstacleSource | None = None,
    ) -> None:
        self.link = link
        self.obstacle_source = obstacle or PlannedObstacle(scenario)
        self.scenario = scenario
        self.config = config
        self.supervisor = supervisor
        self.params = params
        self.firmware = firmware
        self.live = live
        self.runner = PolicyRunner(
            policy,
            ControlMode(config.control),
            params,
            config.control_dt_s,
            config.compute_deadline_s,
            threaded=config.threaded_policy,
        )
        self.hover = HoverController(params)
        self.hover_thrust_n = params.weight_n
        self.log = log if log is not None else FlightLog()
        self.result = FlightResult(Outcome.STOPPED, "not flown", log=self.log)
        self.target = np.asarray(scenario.target_m, dtype=float)
        self.start = np.asarray(scenario.start_m, dtype=float)
        self.phase = Phase.TAKEOFF
        self.phase_t0 = 0.0
        self.t0 = 0.0
        self.tick = 0
        self.policy_tick = 0
        self.policy_t0 = math.nan
        self.prev_action = np.zeros(4, dtype=np.float32)
        self.takeoff_origin = np.zeros(3)
        self.settled_since = math.nan
        self.reached_at = math.nan
        self.land_origin = np.zeros(3)
        self.blind: BlindLanding | None = None
        self.last_state: np.ndarray | None = None
        self.last_estimate_s = -math.inf
        self.interrupts = 0
        self.liftoff_attempts = 1
        self.armed = False
        self.stop_sent = False
        self.compute_ms: list[float] = []

    # ------------------------------------------------------------------ helpers
    def now_rel(self) -> float:
        return self.link.now() - self.t0

    def obstacle(self, t_rel: float) -> tuple[np.ndarray, np.ndarray]:
        """The obstacle the policy sees (m, m/s): a drone's measurement, or the plan."""
        view = self.obstacle_source.view(self.link.now())
        return view.position_m, view.velocity_mps

    def to_setpoint(self, target: AttitudeCommand) -> AttitudeSetpoint:
        return attitude_to_setpoint(
            target.roll_rad,
            target.pitch_rad,
            target.yaw_rate_radps,
            target.thrust_n,
            self.firmware,
        )

    def enter(self, phase: Phase, t_rel: float, reason: str = "") -> None:
        if phase == self.phase:
            return
        logger.info("%s -> %s %s", self.phase, phase, reason)
        if reason:
            self.result.reason = reason
        self.phase = phase
        self.phase_t0 = t_rel
        if phase == Phase.LAND and self.last_state is not None:
            self.land_origin = self.obstacle_source.landing_spot(self.last_state[:3])
        if phase in (Phase.LAND, Phase.BLIND_LAND) and self.last_state is not None:
            self.obstacle_source.on_ego_landing(self.link.now(), self.last_state[:3])
        if phase == Phase.BLIND_LAND:
            self.blind = self._blind_profile(t_rel)

    def _armed(self) -> None:
        self.armed = True  # from the first request on, every exit sends the stop

    def send_stop(self) -> None:
        if self.armed and not self.stop_sent:
            self.stop_sent = True
            self.link.send_stop()

    # ------------------------------------------------------------------ the flight
    def run(self) -> FlightResult:
        try:
            estimate = wait_for_settled_estimate(self.link, self.config)
            self.supervisor.preflight(self.link.battery_voltage())
            self.last_state = estimate.state
            self.obstacle_source.preflight(estimate.state[:3])
            if self.config.dry_run:
                return self.dry_run()
            check_firmware_supervisor(self.link, self.log, before_arming=True)
            self.obstacle_source.take_off()  # in place and steady before the ego arms
            arm(self.link, self.config, self.log, on_request=self._armed)
            self.link.send_setpoint(ZERO_SETPOINT)  # unlock the thrust
            self.t0 = self.link.now()
            latest = self.link.latest_estimate()
            self.takeoff_origin = (latest or estimate).state[:3].copy()
            self.loop()
        except _AbortFlightError as abort:
            self.result.outcome, self.result.reason = abort.outcome, abort.reason
        except SimulationUnstableError as diverged:  # a failed flight, whatever it reached
            self.result.outcome, self.result.reason = Outcome.SIM_UNSTABLE, str(diverged)
            self.result.reached_target = False
        finally:
            self.send_stop()  # on every exit path once armed: stop, then notify
            try:
                self.obstacle_source.finish(str(self.result.outcome), self.last_state)
            finally:
                self.finish()
        return self.result

    def loop(self) -> None:
        dt = self.config.control_dt_s
        last_tick = self.link.now() - dt
        while True:
            try:
                self._wait_for_tick(last_tick)
                now = self.link.now()
                if now - last_tick > 1.5 * dt:
                    self.result.slipped_ticks += 1
                last_tick = now
                self.step()
            except KeyboardInterrupt:
                self.interrupts += 1
                self.result.interrupted = True
                if self.interrupts > 1 or self.phase in (Phase.LAND, Phase.BLIND_LAND):
                    raise
                self.enter(Phase.LAND, self.now_rel(), "Ctrl-C: landing (Ctrl-C again stops)")
            self.tick += 1

    def _wait_for_tick(self, last_tick_s: float) -> None:
        """Until the next tick: a fixed clock, or the next estimate (``sync_to_estimates``).

        Ticking on each new estimate keeps the state the policy sees as fresh as the
        downlink allows (on a fixed clock it is 0..1 log period older); the tick still
        comes after ``max_tick_gap`` periods without an estimate, so the setpoint stream
        never stops, and not before ``min_tick_gap`` periods after the last one.
        """
        cfg, dt = self.config, self.config.control_dt_s
        if not cfg.sync_to_estimates:
            self.link.sleep_until(self.t0 + self.tick * dt)
            return
        self.link.sleep_until(last_tick_s + cfg.min_tick_gap * dt)
        self.link.wait_for_estimate(self.last_estimate_s, last_tick_s + cfg.max_tick_gap * dt)

    def step(self) -> None:
        """One control tick: check safety, compute and send one setpoint, log."""
        t_rel = self.now_rel()
        estimate = self.link.latest_estimate()
        verdict = self._verdict(estimate, check_floor=self.phase == Phase.POLICY)
        obstacle_verdict = self.obstacle_source.tick(self.link.now())
        if obstacle_verdict.action != SafetyAction.CONTINUE and self.phase in (
            Phase.TAKEOFF,
            Phase.POLICY,
        ):  # the obstacle not doing its part (or not seen): the ego's policy ends
            self.enter(Phase.LAND, t_rel, obstacle_verdict.reason)
        if estimate is not None and np.all(np.isfinite(estimate.state)):
            self.last_state = estimate.state  # a non-finite one is no estimate (stale)
            self.last_estimate_s = estimate.received_s
        state = self.last_state
        assert state is not None
        record = self._record(t_rel, state, verdict)
        target, action, compute_ms, overrun = self._decide(verdict, state, t_rel, record)
        if target is None:
            return
        setpoint = self.to_setpoint(target)
        self.link.send_setpoint(setpoint)
        record.setpoint = setpoint.as_args()
        record.action = action
        record.compute_ms = compute_ms
        record.overrun = overrun
        record.phase = str(self.phase)
        self.log.append(record)
        self.live.update(record)

    def _verdict(self, estimate: StateEstimate | None, check_floor: bool) -> Verdict:
        """The safety supervisor's verdict on this tick's estimate, link and battery."""
        return self.supervisor.check(
            self.link.now(),
            estimate,
            link_lost=self.link.link_lost,
            vbat_v=self.link.battery_voltage(),
            check_floor=check_floor,
        )

    def _decide(
        self, verdict: Verdict, state: np.ndarray, t_rel: float, record: TickRecord
    ) -> tuple[AttitudeCommand | None, np.ndarray | None, float, bool]:
        match verdict.action:
            case SafetyAction.LINK_LOST:
                self.log.append(record)
                raise _AbortFlightError(Outcome.LINK_LOST, verdict.reason)
            case SafetyAction.STOP:
                self.log.append(record)
                raise _AbortFlightError(Outcome.STOPPED, verdict.reason)
            case SafetyAction.HOVER_LEVEL:
                if self.phase != Phase.BLIND_LAND:
                    return level_hover(self.hover_thrust_n), None, math.nan, False
            case SafetyAction.BLIND_LAND:
                self.enter(Phase.BLIND_LAND, t_rel, verdict.reason)
            case SafetyAction.LAND:
                if self.phase in (Phase.TAKEOFF, Phase.POLICY):
                    self.enter(Phase.LAND, t_rel, verdict.reason)
            case SafetyAction.CONTINUE:
                if self.phase == Phase.BLIND_LAND:  # fresh estimates again: land properly
                    self.enter(Phase.LAND, t_rel, "estimate back: landing with feedback")
        match self.phase:
            case Phase.TAKEOFF:
                return self._takeoff(state, t_rel), None, math.nan, False
            case Phase.POLICY:
                return self._policy(state, t_rel)
            case Phase.LAND:
                return self._land(state, t_rel), None, math.nan, False
            case Phase.BLIND_LAND:
                return self._blind_land(t_rel), None, math.nan, False
        raise AssertionError(self.phase)

    # ------------------------------------------------------------------ phases
    def _takeoff_plan(self) -> TakeoffPlan:
        cfg = self.config
        return TakeoffPlan(
            self.takeoff_origin, self.start, cfg.takeoff_speed_mps, cfg.transit_speed_mps
        )

    def _takeoff(self, state: np.ndarray, t_rel: float) -> AttitudeCommand | None:
        cfg = self.config
        tau = t_rel - self.phase_t0
        if tau >= cfg.liftoff_check_s and state[2] < self.takeoff_origin[2] + 0.03:
            return self._retry_liftoff(t_rel)
        plan = self._takeoff_plan()
        ref, vel, acc = plan.reference(tau)
        target = self.hover.command(state, ref, vel, cfg.control_dt_s, acc)
        off_by = float(np.linalg.norm(state[:3] - self.start))
        if tau >= plan.duration_s:
            speed = float(np.linalg.norm(state[7:10]))
            steady = self.obstacle_source.ready(self.link.now())
            if off_by < cfg.settle_tolerance_m and speed < 0.1 and steady:
                if math.isnan(self.settled_since):
                    self.settled_since = t_rel
                if t_rel - self.settled_since >= cfg.settle_s:
                    self._hand_over(t_rel)
            else:
                self.settled_since = math.nan
        budget = plan.budget_s(cfg.settle_s, cfg.takeoff_margin_s)
        if tau > budget and self.phase == Phase.TAKEOFF:
            self.enter(
                Phase.LAND,
                t_rel,
                f"take-off aborted: hover at the start not reached within its budget of "
                f"{budget:.1f} s (climb {plan.climb_s:.1f} s + move {plan.transit_s:.1f} s + "
                f"settle {cfg.settle_s:.1f} s + margin {cfg.takeoff_margin_s:.1f} s); "
                f"{off_by:.2f} m from the start",
            )
        return target

    def _retry_liftoff(self, t_rel: float) -> None:
        """Still on the floor: the arming request or the unlock was lost; send both again."""
        if self.liftoff_attempts >= self.config.liftoff_attempts:
            self.enter(
                Phase.LAND,
                t_rel,
                f"no lift-off after {self.liftoff_attempts} attempts "
                "(arming or thrust unlock lost? propellers? battery?)",
            )
            return None
        self.liftoff_attempts += 1
        logger.warning(
            "no lift-off: arming and unlocking again (attempt %d)", self.liftoff_attempts
        )
        self.link.arm()
        self.link.send_setpoint(ZERO_SETPOINT)
        self.phase_t0 = t_rel
        self.hover.reset()
        return None

    def thrust_scale(self) -> float:
        """Measured over nominal hover thrust (-), at most +-40 %: the policy's model
        has the nominal mass and thrust map; its thrust is scaled by what the drone
        really needed to hover at the start (a deck, a battery, weaker motors)."""
        return float(np.clip(self.hover_thrust_n / self.params.weight_n, 0.6, 1.4))

    def _hand_over(self, t_rel: float) -> None:
        self.hover_thrust_n = self.hover.hover_thrust_n()
        self.result.hover_thrust_scale = self.thrust_scale()
        self.runner.reset()
        self.policy_t0 = t_rel
        self.obstacle_source.start_path(self.link.now())
        self.policy_tick = 0
        self.prev_action = np.zeros(4, dtype=np.float32)
        self.enter(Phase.POLICY, t_rel, "policy flying")

    def _policy(
        self, state: np.ndarray, t_rel: float
    ) -> tuple[AttitudeCommand | None, np.ndarray | None, float, bool]:
        cfg = self.config
        obstacle_p, obstacle_v = self.obstacle(t_rel)
        obs = build_observation(state, self.target, obstacle_p, obstacle_v, self.prev_action)
        try:
            step = self.runner.step(self.policy_tick, obs, state)
        except PolicyError as exc:
            self.enter(Phase.LAND, t_rel, str(exc))
            return self._land(state, t_rel), None, math.nan, False
        self.policy_tick += 1
        self.result.policy_ticks += 1
        if step.overrun:
            self.supervisor.record_overrun()
        if not math.isnan(step.compute_ms):
            self.compute_ms.append(step.compute_ms)
        if step.action is not None:
            self.prev_action = np.asarray(step.action, dtype=np.float32)
        distance = float(np.linalg.norm(state[:3] - self.target))
        if distance < cfg.target_tolerance_m and math.isnan(self.reached_at):
            self.reached_at = t_rel
            self.result.reached_target = True
            self.result.time_to_target_s = t_rel - self.policy_t0
        if not math.isnan(self.reached_at) and t_rel - self.reached_at >= cfg.hold_at_target_s:
            self.enter(Phase.LAND, t_rel, "target reached")
        elif t_rel - self.policy_t0 > cfg.policy_timeout_s:
            self.enter(Phase.LAND, t_rel, f"target not reached in {cfg.policy_timeout_s:.0f} s")
        target = step.target
        target = AttitudeCommand(
            target.roll_rad,
            target.pitch_rad,
            target.yaw_rate_radps,
            target.thrust_n * self.thrust_scale(),
        )
        return target, step.action, step.compute_ms, step.overrun

    def _land(self, state: np.ndarray, t_rel: float) -> AttitudeCommand | None:
        cfg = self.config
        tau = t_rel - self.phase_t0
        ground = float(self.takeoff_origin[2])
        ref, vel, acc, _ = landing_reference(
            self.land_origin, ground, tau, cfg.landing_speed_mps, cfg.control_dt_s
        )
        if state[2] < ground + cfg.motors_off_height_m or tau > cfg.landing_timeout_s:
            raise _AbortFlightError(Outcome.LANDED, self.result.reason or "landed")
        return self.hover.command(state, ref, vel, cfg.control_dt_s, acc)

    def _blind_profile(self, t_rel: float) -> BlindLanding:
        """Plan a landing without feedback from the last fresh estimate, dead-reckoned:
        level hover keeps the velocity the drone had, so its height now is the last one
        plus vz times the estimate's age (see :func:`plan_blind_landing`)."""
        cfg = self.config
        state = self.last_state
        v_world = np.zeros(3)
        z = float(self.start[2])
        if state is not None:
            v_world = quat.rotation_matrix(state[3:7]) @ state[7:10]
            age = min(self.supervisor.estimate_age_s(self.link.now()), 2.0)
            z = float(state[2]) + float(v_world[2]) * age
        return plan_blind_landing(
            t_rel,
            z,
            v_world,
            float(self.takeoff_origin[2]),
            cfg.blind_descent_mps,
            cfg.blind_brake_tilt_rad,
            self.params.gravity_mps2,
        )

    def _blind_land(self, t_rel: float) -> AttitudeCommand:
        """Braking then level attitude, 85 % (or 115 %) then 100 % hover thrust, motors off."""
        b = self.blind
        assert b is not None
        tau = t_rel - b.t0_s
        if tau > b.end_s:
            reason = self.result.reason or "landed without feedback"
            raise _AbortFlightError(Outcome.LANDED_BLIND, reason)
        roll = pitch = 0.0
        if tau < b.brake_s:
            # Tilt against the last known velocity (heading assumed unchanged).
            yaw = 0.0
            if self.last_state is not None:
                yaw = float(quat.to_euler(self.last_state[3:7])[2])
            ah, ahy = world_to_heading(b.brake_x, b.brake_y, yaw)
            tilt = self.config.blind_brake_tilt_rad
            pitch, roll = tilt * ah, -tilt * ahy
        thrust = self.hover_thrust_n * (b.thrust_factor if tau < b.accel_s else 1.0)
        return AttitudeCommand(roll, pitch, 0.0, thrust)

    # ------------------------------------------------------------------ dry run / end
    def dry_run(self) -> FlightResult:
        """Policy on the live estimate; print, never send."""
        cfg = self.config
        self.t0 = self.link.now()
        self.policy_t0 = 0.0
        self.obstacle_source.start_path(self.t0)
        self.runner.reset()
        self.phase = Phase.POLICY
        n = int(round(cfg.dry_run_s / cfg.control_dt_s))
        for k in range(n):
            self.link.sleep_until(self.t0 + k * cfg.control_dt_s)
            t_rel = self.now_rel()
            estimate = self.link.latest_estimate()
            verdict = self._verdict(estimate, check_floor=False)
            if verdict.action == SafetyAction.LINK_LOST:
                self.result.outcome, self.result.reason = Outcome.LINK_LOST, verdict.reason
                break
            state = estimate.state if estimate is not None else self.last_state
            assert state is not None
            record = self._record(t_rel, state, verdict)
            target, action, compute_ms, overrun = self._policy(state, t_rel)
            if target is not None:
                record.setpoint = self.to_setpoint(target).as_args()
            record.action, record.compute_ms, record.overrun = action, compute_ms, overrun
            self.log.append(record)
            self.live.update(record)
        else:
            self.result.outcome, self.result.reason = Outcome.DRY_RUN, "dry run: nothing sent"
        return self.result

    def _record(self, t_rel: float, state: np.ndarray, verdict: Verdict) -> TickRecord:
        view = self.obstacle_source.view(self.link.now())
        obstacle_p = view.position_m
        stats = self.link.stats()
        true_state = self.link.true_state()
        return TickRecord(
            t_s=t_rel,
            phase=str(self.phase),
            state=np.array(state, dtype=float),
            setpoint=None,
            obstacle_m=obstacle_p,
            dist_target_m=float(np.linalg.norm(state[:3] - self.target)),
            dist_obstacle_m=float(np.linalg.norm(state[:3] - obstacle_p)),
            safety=str(verdict.action),
            estimate_age_ms=self.supervisor.estimate_age_s(self.link.now()) * 1e3,
            latency_ms=stats.latency_ms,
            packet_loss=stats.packet_loss,
            true_state=None if true_state is None else np.array(true_state, dtype=float),
            obstacle_view=view,
        )

    def finish(self) -> None:
        self.runner.close()
        self.live.close()
        r = self.result
        r.counters = self.supervisor.counters
        r.obstacle_outcome, r.obstacle_reason = (
            self.obstacle_source.outcome,
            self.obstacle_source.reason,
        )
        r.flight_time_s = self.now_rel() if self.t0 else 0.0
        summarise_flight(r, self.log, self.compute_ms)
        self.log.metadata.update(
            outcome=str(r.outcome),
            reason=r.reason,
            scenario=self.scenario.name,
            control=self.config.control,
            target_m=",".join(f"{v:.4f}" for v in self.target),
        )


def fly(
    link: Link,
    policy: Policy,
    scenario: Scenario,
    config: FlightConfig | None = None,
    *,
    supervisor: SafetySupervisor | None = None,
    params: CrazyflieParams = DEFAULT_PARAMS,
    firmware: FirmwareParams = DEFAULT_FIRMWARE,
    live: LiveView | None = None,
    log: FlightLog | None = None,
    obstacle: ObstacleSource | None = None,
) -> FlightResult:
    """Fly one flight on an **open** link (see the module doc for the sequence).

    :param link: the link, already opened (``with link: fly(link, ...)``).
    :param policy: what flies the overtake, in ``config.control`` mode.
    :param scenario: start (the hover point), target and the obstacle's motion.
    :param config: flight settings.
    :param supervisor: the safety supervisor (one from params if None).
    :param live: the live terminal view (none if None).
    :param log: the flight log to append to (the caller's, so it survives a Ctrl-C);
        a new one if None.
    :param obstacle: the obstacle: a drone (:class:`~cf_overtake.hardware.obstacle_drone.
        ObstacleDrone`, on its own open link) or None, the scenario's planned path.
    :raises LinkError: no estimate, low battery (:class:`LowBatteryError`), link errors.
    :raises KeyboardInterrupt: on a second Ctrl-C, after the stop sequence was sent.
    """
    flight = _Flight(
        link,
        policy,
        scenario,
        config or FlightConfig(),
        supervisor or SafetySupervisor(SupervisorConfig.from_params(params, firmware)),
        params,
        firmware,
        live or LiveView(enabled=False),
        log,
        obstacle,
    )
    return flight.run()
