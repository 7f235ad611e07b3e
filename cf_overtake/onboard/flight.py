"""The host's side of an on-board flight: the Crazyflie's app flies, the host only says
where the target and the obstacle are (``fly.py --onboard``).

    connect (the caller's ``with link:``) -> settled estimate, battery -> the app is
    there (its ``cfo`` parameters) -> supervisor -> target and start height (params
    ``cfo.tgtX/Y/Z``, ``cfo.startZ``) -> arm -> ``cfo.start = 1`` -> every control
    period: one obstacle packet on the app channel (position and velocity, world; the
    scenario's path, started when the app reports its policy flying) -> target reached
    and held, a timeout, the safety supervisor's land or stop, Ctrl-C: a land packet
    -> the app lands and stops its motors (``cfo.phase`` = done) -> stop and notify.

The app holds, then lands **on its own** when the obstacle packets stop (a lost link):
the host can do nothing then, and waits for the drone to be down (``wait_down``: in
simulation, the virtual drone at rest; on the radio, the app's landing time bound) so
the link is not closed mid-air. The protocol is the app's (:mod:`cf_overtake.onboard.app`:
:func:`~cf_overtake.onboard.app.encode_obstacle_packet`,
:class:`~cf_overtake.onboard.app.AppCommand`).
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Callable
from dataclasses import dataclass
from enum import IntEnum
from typing import Any

import numpy as np

from cf_overtake.envs.scenarios import Scenario
from cf_overtake.hardware.cflib_params import set_param
from cf_overtake.hardware.flight_checks import (
    arm,
    check_firmware_supervisor,
    wait_for_settled_estimate,
)
from cf_overtake.hardware.flight_config import FlightConfig, FlightResult, Outcome
from cf_overtake.hardware.flight_report import summarise_flight
from cf_overtake.hardware.link import Link, LinkError
from cf_overtake.hardware.obstacle_drone import PlannedObstacle
from cf_overtake.hardware.supervisor import SafetyAction, SafetySupervisor, SupervisorConfig
from cf_overtake.hardware.telemetry import FlightLog, LiveView, TickRecord
from cf_overtake.onboard.app import AppCommand, encode_obstacle_packet
from cf_overtake.onboard.host_app import APP_GROUP

__all__ = ["AppPhase", "AppStatus", "AppLink", "AppMissingError", "fly_onboard", "FLASH_HINT"]

logger = logging.getLogger(__name__)

FLASH_HINT = (
    "build and flash the on-board app first: python scripts/export_onboard.py --student "
    "agents/onboard/student_attitude.zip --out OUT --app, then make -C OUT/app "
    "CRAZYFLIE_BASE=/path/to/crazyflie-firmware and flash cf2.bin (docs/onboard.md §4; "
    "the app's source is cf_overtake/onboard/app); in simulation: fly.py --sim --onboard"
)
"""What to do when the Crazyflie has no cf-overtake app."""

SUPERVISOR_COMMAND_CHANNEL = 1
EMERGENCY_STOP = 0x03
"""The supervisor's ``CMD_EMERGENCY_STOP`` (``crtp_supervisor.c``)."""

APP_LOG_PERIOD_MS = 20
"""Period of the app's log block (``cfo.phase`` ...) (ms)."""

DOWN_MARGIN_S = 3.0
"""Waited beyond the app's own hold, landing and timeout bound for a lost link (s)."""


class AppPhase(IntEnum):
    """``cfo.phase``: the app's ``cfo_phase_t``."""

    IDLE = 0
    TAKEOFF = 1
    POLICY = 2
    HOLD = 3
    LAND = 4
    DONE = 5


@dataclass(frozen=True)
class AppStatus:
    """The app's log block as last received.

    :param phase: where it is.
    :param obstacle_age_ms: age of its last obstacle update (ms; 2^32 - 1: none yet).
    :param inference_us: its last policy step, measured on board (us).
    :param thrust: its last thrust command (0..65535).
    :param received_s: when it arrived (link clock, s).
    """

    phase: AppPhase
    obstacle_age_ms: int
    inference_us: int
    thrust: int
    received_s: float


class AppMissingError(LinkError):
    """The Crazyflie has no cf-overtake app (its firmware lacks the ``cfo`` group)."""


class AppLink:
    """The app's parameters, log block and app channel, through cflib's ``Crazyflie``.

    :param link: the open link (its clock and stop sequence).
    :param crazyflie: the link's cflib ``Crazyflie``.
    :param param_timeout_s: longest wait for each parameter write (s).
    """

    def __init__(self, link: Link, crazyflie: Any, param_timeout_s: float = 5.0) -> None:
        self.link = link
        self.cf = crazyflie
        self.param_timeout_s = param_timeout_s
        self._sequence = 0
        self._status: AppStatus | None = None
        self._lock = threading.Lock()
        self._log: Any = None

    def check_present(self) -> None:
        """Raise :class:`AppMissingError` (saying how to flash it) if the app's
        parameters and log variables are not in the Crazyflie's TOCs."""
        params = self.cf.param.toc.toc.get(APP_GROUP, {})
        logs = self.cf.log.toc.toc.get(APP_GROUP, {})
        if not {"tgtX", "tgtY", "tgtZ", "startZ", "start"} <= set(params) or "phase" not in logs:
            raise AppMissingError(
                f"{getattr(self.link, 'uri', 'the Crazyflie')} has no cf-overtake app (no "
                f"{APP_GROUP}.* parameters): {FLASH_HINT}"
            )

    def start_status_log(self) -> None:
        """Start the app's log block (phase, obstacle age, inference time, thrust)."""
        from cflib.crazyflie.log import LogConfig

        config = LogConfig(name="cf_overtake_app", period_in_ms=APP_LOG_PERIOD_MS)
        for name, kind in (("phase", "uint8_t"), ("obsAgeMs", "uint32_t"),
                           ("inferUs", "uint32_t"), ("thrust", "uint16_t")):  # fmt: skip
            config.add_variable(f"{APP_GROUP}.{name}", kind)
        self.cf.log.add_config(config)
        config.data_received_cb.add_callback(self._on_status)
        config.start()
        self._log = config

    def stop_status_log(self) -> None:
        """Stop the app's log block (if started)."""
        if self._log is not None:
            try:
                self._log.stop()
            except Exception:  # a closed link: nothing to stop
                logger.debug("stopping the app's log block failed", exc_info=True)
            self._log = None

    def _on_status(self, timestamp_ms: int, data: dict[str, int], config: Any) -> None:
        status = AppStatus(
            AppPhase(int(data[f"{APP_GROUP}.phase"])),
            int(data[f"{APP_GROUP}.obsAgeMs"]),
            int(data[f"{APP_GROUP}.inferUs"]),
            int(data[f"{APP_GROUP}.thrust"]),
            self.link.now(),
        )
        with self._lock:
            self._status = status

    def status(self) -> AppStatus | None:
        """The last status received (None before one)."""
        with self._lock:
            return self._status

    def set_target(self, target_m: np.ndarray, start_z_m: float) -> None:
        """The target (world, m) and the take-off height (m)."""
        for axis, value in zip("XYZ", target_m, strict=True):
            set_param(self.cf, f"{APP_GROUP}.tgt{axis}", repr(float(value)), self.param_timeout_s)
        set_param(self.cf, f"{APP_GROUP}.startZ", repr(float(start_z_m)), self.param_timeout_s)

    def start(self) -> None:
        """``cfo.start = 1``: the app takes off and flies."""
        set_param(self.cf, f"{APP_GROUP}.start", "1", self.param_timeout_s)

    def send_obstacle(self, position_m: np.ndarray, velocity_mps: np.ndarray) -> None:
        """One obstacle packet (world, m and m/s)."""
        self._send(AppCommand.OBSTACLE, position_m, velocity_mps)

    def send_land(self, position_m: np.ndarray, velocity_mps: np.ndarray) -> None:
        """A land packet (it carries the obstacle too)."""
        self._send(AppCommand.LAND, position_m, velocity_mps)

    def _send(self, command: AppCommand, p: np.ndarray, v: np.ndarray) -> None:
        self._sequence = (self._sequence + 1) % 256
        self.cf.appchannel.send_packet(encode_obstacle_packet(self._sequence, p, v, command))

    def emergency_stop(self) -> None:
        """The supervisor's emergency stop: motors off, locked until a restart."""
        from cflib.crtp.crtpstack import CRTPPacket, CRTPPort

        packet = CRTPPacket()
        packet.set_header(CRTPPort.SUPERVISOR, SUPERVISOR_COMMAND_CHANNEL)
        packet.data = (EMERGENCY_STOP,)
        self.cf.send_packet(packet)


class _OnboardFlight:
    """The host's loop of one on-board flight (see the module doc)."""

    def __init__(
        self,
        app: AppLink,
        scenario: Scenario,
        config: FlightConfig,
        supervisor: SafetySupervisor,
        live: LiveView,
        log: FlightLog,
        wait_down: Callable[[float], bool] | None,
    ) -> None:
        self.app, self.link = app, app.link
        self.scenario, self.config, self.supervisor = scenario, config, supervisor
        self.live, self.log = live, log
        self.wait_down = wait_down
        self.obstacle = PlannedObstacle(scenario)
        self.target = np.asarray(scenario.target_m, dtype=float)
        self.result = FlightResult(Outcome.LANDED, "", log=log)
        self.armed = False
        self.landing_sent_s = math.nan
        self.policy_t0 = math.nan
        self.reached_at = math.nan
        self.t0 = 0.0
        self.app_phases: list[str] = []

    def now_rel(self) -> float:
        return self.link.now() - self.t0

    def run(self) -> FlightResult:
        cfg = self.config
        try:
            estimate = wait_for_settled_estimate(self.link, cfg)
            self.supervisor.preflight(self.link.battery_voltage())
            self.app.check_present()
            check_firmware_supervisor(self.link, self.log, before_arming=True)
            self.app.set_target(self.target, float(self.scenario.start_m[2]))
            self.app.start_status_log()
            arm(self.link, cfg, self.log, on_request=self._armed)
            self.t0 = self.link.now()
            self._obstacle_packet()  # fresh before the app looks
            self.app.start()
            self.result.outcome, self.result.reason = self.loop(estimate.state)
        finally:
            self._end()
        return self.result

    def _armed(self) -> None:
        self.armed = True

    def _obstacle_packet(self) -> tuple[np.ndarray, np.ndarray]:
        view = self.obstacle.view(self.link.now())
        self.app.send_obstacle(view.position_m, view.velocity_mps)
        return view.position_m, view.velocity_mps

    def _land(self, reason: str) -> None:
        """Ask the app to land (once)."""
        if math.isnan(self.landing_sent_s):
            logger.info("asking the app to land: %s", reason)
            self.landing_sent_s = self.now_rel()
            self.result.reason = reason
            p, v = self.obstacle.view(self.link.now())[:2]
            self.app.send_land(p, v)

    def loop(self, state: np.ndarray) -> tuple[Outcome, str]:
        cfg, dt = self.config, self.config.control_dt_s
        takeoff_budget_s = (
            float(self.scenario.start_m[2]) / cfg.takeoff_speed_mps
            + cfg.settle_s
            + cfg.takeoff_margin_s
        )
        landing_bound_s = cfg.landing_timeout_s + DOWN_MARGIN_S
        interrupts, tick = 0, 0
        while True:
            try:
                self.link.sleep_until(self.t0 + (tick + 1) * dt)
                tick += 1
                t_rel = self.now_rel()
                estimate = self.link.latest_estimate()
                if estimate is not None and np.all(np.isfinite(estimate.state)):
                    state = estimate.state
                verdict = self.supervisor.check(
                    self.link.now(), estimate, link_lost=self.link.link_lost,
                    vbat_v=self.link.battery_voltage(), check_floor=False,
                )  # fmt: skip
                status = self.app.status()
                phase = status.phase if status is not None else AppPhase.IDLE
                self._record(t_rel, state, phase, str(verdict.action))
                if verdict.action == SafetyAction.LINK_LOST:
                    return Outcome.LINK_LOST, (
                        f"{verdict.reason}: the on-board app holds, then lands on its own"
                    )
                if phase == AppPhase.DONE:
                    return Outcome.LANDED, self.result.reason or "landed by the app"
                if phase == AppPhase.IDLE and not math.isnan(self.landing_sent_s):
                    return Outcome.REFUSED, f"{self.result.reason}; the app never took off"
                if not math.isnan(self.landing_sent_s) and phase != AppPhase.LAND:
                    self._land_again()
                else:
                    self._obstacle_packet()
                if verdict.action in (SafetyAction.STOP, SafetyAction.LAND):
                    self._land(verdict.reason)
                if phase == AppPhase.POLICY and math.isnan(self.policy_t0):
                    self.policy_t0 = t_rel
                    self.obstacle.start_path(self.link.now())
                if phase == AppPhase.POLICY:
                    self.result.policy_ticks += 1
                    self._policy_tick(state, t_rel)
                elif math.isnan(self.policy_t0) and t_rel > takeoff_budget_s:
                    self._land(f"take-off aborted: the app did not fly its policy within "
                               f"{takeoff_budget_s:.1f} s")  # fmt: skip
                landing_s = t_rel - self.landing_sent_s
                if landing_s > landing_bound_s:
                    self.app.emergency_stop()
                    return Outcome.STOPPED, (
                        f"the app did not land within {landing_bound_s:.0f} s of the land "
                        "packet: emergency stop"
                    )
            except KeyboardInterrupt:
                interrupts += 1
                self.result.interrupted = True
                if interrupts > 1 or not math.isnan(self.landing_sent_s):
                    self.app.emergency_stop()
                    raise
                self._land("Ctrl-C: the app lands (Ctrl-C again: emergency stop)")

    def _land_again(self) -> None:
        """A land packet the app did not act on yet (lost?): once per tick until it lands."""
        p, v = self.obstacle.view(self.link.now())[:2]
        self.app.send_land(p, v)

    def _policy_tick(self, state: np.ndarray, t_rel: float) -> None:
        cfg = self.config
        distance = float(np.linalg.norm(state[:3] - self.target))
        if distance < cfg.target_tolerance_m and math.isnan(self.reached_at):
            self.reached_at = t_rel
            self.result.reached_target = True
            self.result.time_to_target_s = t_rel - self.policy_t0
        if not math.isnan(self.reached_at) and t_rel - self.reached_at >= cfg.hold_at_target_s:
            self._land("target reached")
        elif t_rel - self.policy_t0 > cfg.policy_timeout_s:
            self._land(f"target not reached in {cfg.policy_timeout_s:.0f} s")

    def _record(self, t_rel: float, state: np.ndarray, phase: AppPhase, safety: str) -> None:
        view = self.obstacle.view(self.link.now())
        stats = self.link.stats()
        truth = self.link.true_state()
        name = phase.name.lower()
        if not self.app_phases or self.app_phases[-1] != name:
            self.app_phases.append(name)
        record = TickRecord(
            t_s=t_rel,
            phase=name,
            state=np.array(state, dtype=float),
            setpoint=None,
            obstacle_m=view.position_m,
            dist_target_m=float(np.linalg.norm(state[:3] - self.target)),
            dist_obstacle_m=float(np.linalg.norm(state[:3] - view.position_m)),
            safety=safety,
            estimate_age_ms=self.supervisor.estimate_age_s(self.link.now()) * 1e3,
            latency_ms=stats.latency_ms,
            packet_loss=stats.packet_loss,
            true_state=None if truth is None else np.array(truth, dtype=float),
            obstacle_view=view,
        )
        self.log.append(record)
        self.live.update(record)

    def _end(self) -> None:
        """Down before the link closes: after a lost link wait for the app's landing;
        else (the app done, or never started) stop and notify."""
        cfg = self.config
        try:
            if not self.armed:
                return
            if self.link.link_lost:
                bound = (
                    SupervisorConfig().blind_land_after_s
                    + float(self.scenario.start_m[2] + 1.0) / cfg.landing_speed_mps
                    + cfg.landing_timeout_s
                )
                down = self.wait_down(bound) if self.wait_down is not None else False
                if self.wait_down is None:
                    self.link.sleep_until(self.link.now() + bound)
                self.result.reason += "; down" if down else ""
                return
            self.link.send_stop()
            if self.wait_down is not None:  # the last centimetres after the app's motors off
                self.wait_down(DOWN_MARGIN_S)
        finally:
            self.app.stop_status_log()
            self.live.close()
            self.result.counters = self.supervisor.counters
            self.result.flight_time_s = self.now_rel() if self.t0 else 0.0
            summarise_flight(self.result, self.log, [])
            self.log.metadata.update(
                outcome=str(self.result.outcome),
                reason=self.result.reason,
                scenario=self.scenario.name,
                control="attitude",
                onboard=1,
                app_phases=",".join(self.app_phases),
                target_m=",".join(f"{v:.4f}" for v in self.target),
            )


def fly_onboard(
    app: AppLink,
    scenario: Scenario,
    config: FlightConfig | None = None,
    *,
    supervisor: SafetySupervisor | None = None,
    live: LiveView | None = None,
    log: FlightLog | None = None,
    wait_down: Callable[[float], bool] | None = None,
) -> FlightResult:
    """Fly one on-board flight on an **open** link (see the module doc).

    :param app: the app's side of the open link.
    :param scenario: target, start height and the obstacle's path.
    :param config: the flight's settings (tolerances, hold, timeouts; its control period
        is the obstacle packets' period).
    :param wait_down: after a lost link, wait at most this long (s) for the drone to
        be down; True if it is (a simulator's view). None: wait the bound.
    :raises LinkError: no estimate, low battery, no app (:class:`AppMissingError`),
        a refusing supervisor.
    """
    flight = _OnboardFlight(
        app,
        scenario,
        config or FlightConfig(),
        supervisor or SafetySupervisor(SupervisorConfig.from_params()),
        live or LiveView(enabled=False),
        log if log is not None else FlightLog(),
        wait_down,
    )
    return flight.run()
