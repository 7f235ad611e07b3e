"""The obstacle as a second Crazyflie, flown by its firmware's high-level commander.

What the flight (:mod:`~cf_overtake.hardware.flight`) asks of the obstacle, one
:class:`ObstacleSource` either way:

- :class:`PlannedObstacle`: no drone, the scenario's path (the one-drone flight);
- :class:`ObstacleDrone`: a Crazyflie on its own link, which the policy sees **as
  measured**: its state estimate from its log stream (position, and the velocity turned
  into the world frame), never the plan; both are logged side by side with the
  tracking error.

The obstacle drone's flight::

    pre-flight: a settled estimate, the battery (with the sag), the firmware supervisor,
        standing below its path's start (one world frame with the ego) and apart from
        the ego -> arm -> emergency-stop watchdog fed from then on (a lost link stops
        its motors within 1 s) -> take off (high-level commander) -> go to the path's
        start -> in place and steady for ``steady_s`` -> (the ego takes off; at the
        hand-over) the path: the scenario's constant-velocity segment, then a hover at
        its end, as a trajectory uploaded to its memory in the pre-flight
        (:func:`~cf_overtake.hardware.trajectory.obstacle_path_pieces`: the segment
        with its two corners blended, started with ``start_trajectory``); a drone
        without a trajectory memory flies the segment as one linear ``go_to`` (the
        velocity steps as planned; logged as ``obstacle_path_commands``) -> land when
        the ego lands -> stop. Go-tos fly what they fly exactly: to the path's start,
        and holding where it is.

Its faults (link lost, a stale or frozen estimate, its supervisor's limits, drifting
more than ``max_tracking_error_m`` off its path, e.g. pushed, or landing early) are
verdicts the flight turns into an abort of the ego's policy: both land, the ego first
if they are within ``close_m`` (the obstacle holds where it is until the ego is down).
When the ego's own link is lost the ego flies on for its firmware's watchdog and then
falls: the obstacle first moves sideways out of the column of that way down
(:meth:`ObstacleDrone.ego_fall_way`), holds until the watchdog has ended, then lands.
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum
from typing import NamedTuple

import numpy as np

from cf_overtake import quaternion as quat
from cf_overtake.envs.scenarios import FLIGHT_BOX_M, Scenario
from cf_overtake.hardware.flight_checks import (
    arm,
    check_firmware_supervisor,
    wait_for_settled_estimate,
)
from cf_overtake.hardware.flight_config import FlightConfig
from cf_overtake.hardware.link import HighLevelCommander, Link, LinkError
from cf_overtake.hardware.supervisor import SafetyAction, SafetySupervisor, Verdict
from cf_overtake.hardware.telemetry import FlightLog
from cf_overtake.hardware.trajectory import (
    END_BLEND_S,
    START_BLEND_S,
    TrajectoryCommander,
    obstacle_path_pieces,
)
from cf_overtake.params import DEFAULT_FIRMWARE, DEFAULT_PARAMS

__all__ = [
    "ObstacleView",
    "ObstacleSource",
    "PlannedObstacle",
    "ObstacleConfig",
    "ObstaclePhase",
    "PathCommands",
    "ObstacleDrone",
    "ObstacleError",
]

logger = logging.getLogger(__name__)

CONTINUE = Verdict(SafetyAction.CONTINUE)


class ObstacleError(LinkError):
    """The obstacle drone cannot fly its part (where it stands, its take-off)."""


class ObstacleView(NamedTuple):
    """The obstacle this tick (world frame).

    :param position_m: what the policy sees (m): measured with a drone, else planned.
    :param velocity_mps: ... its velocity (m/s).
    :param planned_m: where the scenario's path has it (m).
    :param measured: the view is a drone's estimate.
    :param age_s: age of that estimate (s); 0 for a plan.
    :param true_m: a simulator's true position (m), None otherwise.
    """

    position_m: np.ndarray
    velocity_mps: np.ndarray
    planned_m: np.ndarray
    measured: bool
    age_s: float
    true_m: np.ndarray | None

    @property
    def tracking_error_m(self) -> float:
        """How far the obstacle is from its plan (m); 0 for a plan."""
        return float(np.linalg.norm(self.position_m - self.planned_m))


class ObstacleSource:
    """The obstacle of a flight; this base is :class:`PlannedObstacle`'s no-op hooks."""

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self.path_t0_s = math.nan
        self.outcome = ""
        self.reason = ""

    def planned(self, now_s: float) -> tuple[np.ndarray, np.ndarray]:
        """The path's position (m) and velocity (m/s) now (at its start before it began)."""
        t = 0.0 if math.isnan(self.path_t0_s) else now_s - self.path_t0_s
        return self.scenario.obstacle_state(t)

    def view(self, now_s: float) -> ObstacleView:
        """What the policy sees and the log records now."""
        p, v = self.planned(now_s)
        return ObstacleView(p, v, p, False, 0.0, None)

    def preflight(self, ego_position_m: np.ndarray) -> None:
        """Before the ego arms: check the obstacle (raise a LinkError to refuse)."""

    def take_off(self) -> None:
        """Arm it, take it off and wait until it is in place and steady."""

    def tick(self, now_s: float) -> Verdict:
        """Each tick of the ego: keep it flying; a non-CONTINUE verdict aborts the policy."""
        return CONTINUE

    def ready(self, now_s: float) -> bool:
        """In place and steady: the ego may hand over to its policy."""
        return True

    def start_path(self, now_s: float) -> None:
        """The ego's policy starts: the obstacle starts its path."""
        self.path_t0_s = now_s

    def on_ego_landing(self, now_s: float, ego_position_m: np.ndarray) -> None:
        """The ego begins to land (any reason): land, or hold if close."""

    def landing_spot(self, ego_position_m: np.ndarray) -> np.ndarray:
        """Where the ego should land from (m): its own position, moved sideways out of
        the other drone's column if it is (nearly) above or below it."""
        return np.array(ego_position_m, dtype=float)

    def finish(self, ego_outcome: str, ego_state: np.ndarray | None) -> None:
        """The ego's flight loop has ended (``ego_outcome``, its last state estimate
        ``ego_state``: (13,) position m, quaternion, body velocity m/s, body rates):
        land it (if it flies) and stop it."""


class PlannedObstacle(ObstacleSource):
    """The one-drone flight's obstacle: the scenario's path, nothing to fly."""


class PathCommands(StrEnum):
    """How the obstacle drone's path is flown (the flight log's ``obstacle_path_commands``)."""

    NONE = "none"
    """A static obstacle: no path."""
    GO_TO = "go_to"
    """One linear go-to over the segment (a drone without a trajectory memory)."""
    TRAJECTORY = "trajectory"
    """The uploaded trajectory of :func:`~cf_overtake.hardware.trajectory.obstacle_path_pieces`."""


class ObstaclePhase(StrEnum):
    """Where the obstacle drone is."""

    GROUND = "ground"
    CLIMB = "climb"
    MOVE = "move"
    HOLD = "hold"
    PATH = "path"
    HOLD_FOR_EGO = "hold_for_ego"
    LANDING = "landing"
    LANDED = "landed"
    LOST = "lost"


_AIRBORNE = (
    ObstaclePhase.CLIMB,
    ObstaclePhase.MOVE,
    ObstaclePhase.HOLD,
    ObstaclePhase.PATH,
    ObstaclePhase.HOLD_FOR_EGO,
)


@dataclass(frozen=True)
class ObstacleConfig:
    """How the obstacle drone flies its part.

    :param takeoff_s: the high-level take-off's duration (s).
    :param transit_speed_mps: speed from above where it stands to its path's start (m/s).
    :param steady_tolerance_m: in place: within this of the path's start (m) ...
    :param steady_speed_mps: ... slower than this (m/s) ...
    :param steady_s: ... for this long before the ego may start its policy (s).
    :param ready_timeout_s: give up (land it, refuse the flight) if it is not in place
        and steady this long after the take-off began (s).
    :param max_tracking_error_m: farther than this from its path is a fault (m): the
        ego's keep-out (3d = 0.138 m) plus margin; the ego's policy sees the measured
        obstacle up to then.
    :param stale_abort_s: the obstacle's estimate older than this aborts the ego's
        policy (s); younger, the policy sees the last one (its age is in the log). 0.3 s:
        at the scenarios' 0.12 m/s at most 3.6 cm of motion unseen; two real-time
        virtual links on a loaded 2-core machine had gaps of 125 ms.
    :param clear_column_m: the ego lands at least this far (horizontally) from the
        obstacle drone's column (m): two extents (0.137 m) plus the downwash's width
        (its half-force radius 0.086 m) plus margin; a drone falling (its link lost,
        its watchdog's stop) or landing must not meet the other below it.
    :param drift_horizon_s: the ego's landing spot keeps ``clear_column_m`` from where
        the obstacle may be this long ahead at its measured velocity (s): 1 s of its
        watchdog after a lost link, plus its fall.
    :param close_m: nearer to the ego than this when the ego lands: the obstacle holds
        until the ego is down (m).
    :param landing_speed_mps: the obstacle's landing speed (m/s).
    :param landed_height_m: landed below this height above where it took off (m).
    :param landing_timeout_s: stop its motors if it has not landed by then (s).
    :param stand_tolerance_m: it must stand within this of below its path's start (m):
        a drone farther off is elsewhere, or in another world frame.
    :param min_apart_m: the two drones must stand at least this far apart (m).
    :param watchdog_period_s: how often the emergency-stop watchdog is fed (s), from a
        thread of its own from the arming on (the ego's arming and checks block the
        flight's ticks for over a second).
    :param escape_speed_mps: how fast it moves out of the way of an ego whose link is
        lost (m/s, mean over the go-to) ...
    :param escape_min_s: ... in no less than this (s).
    :param path_by_trajectory: fly a moving path as an uploaded trajectory (False: one
        linear ``go_to``, the velocity steps as planned).
    :param start_blend_s: the uploaded path's start blend, at least (s) ...
    :param end_blend_s: ... and its end blend (s).
    """

    takeoff_s: float = 2.5
    transit_speed_mps: float = 0.2
    steady_tolerance_m: float = 0.05
    steady_speed_mps: float = 0.1
    steady_s: float = 1.0
    ready_timeout_s: float = 20.0
    max_tracking_error_m: float = 0.3
    stale_abort_s: float = 0.3
    clear_column_m: float = 0.35
    drift_horizon_s: float = 1.5
    close_m: float = 0.6
    landing_speed_mps: float = 0.3
    landed_height_m: float = 0.03
    landing_timeout_s: float = 8.0
    stand_tolerance_m: float = 0.3
    min_apart_m: float = 0.3
    watchdog_period_s: float = 0.2
    escape_speed_mps: float = 0.5
    escape_min_s: float = 0.6
    path_by_trajectory: bool = True
    start_blend_s: float = START_BLEND_S
    end_blend_s: float = END_BLEND_S


PATH_TRAJECTORY_ID = 1
"""The id the obstacle's path is defined under in its high-level commander."""


class ObstacleDrone(ObstacleSource):
    """A Crazyflie flying the scenario's obstacle path (see the module doc).

    :param link: its link, open, a :class:`~cf_overtake.hardware.link.HighLevelCommander`.
    :param scenario: its path.
    :param flight: the flight's settings (the estimate's settling, the arming).
    :param config: how it flies its part.
    :param supervisor: its safety supervisor (stale estimate, fence, battery).
    :param log: its pre-flight facts go into this log's metadata as ``obstacle_*``.
    :param on_path_start: called with the link time (s) when its path starts (the
        ego's hand-over): a fault campaign strikes from there.
    """

    def __init__(
        self,
        link: Link,
        scenario: Scenario,
        flight: FlightConfig,
        supervisor: SafetySupervisor,
        config: ObstacleConfig | None = None,
        log: FlightLog | None = None,
        on_path_start: Callable[[float], None] | None = None,
    ) -> None:
        if not isinstance(link, HighLevelCommander):
            raise TypeError(
                f"the obstacle drone's link {type(link).__name__} has no high-level "
                "commander: fly it through CflibLink (--obstacle-uri or --sim-obstacle-drone)"
            )
        super().__init__(scenario)
        self.link: Link = link
        self.commander: HighLevelCommander = link
        self.flight = flight
        self.config = config or ObstacleConfig()
        self.supervisor = supervisor
        self.log = log if log is not None else FlightLog()
        self.phase = ObstaclePhase.GROUND
        self.phase_t0_s = 0.0
        self.phase_until_s = 0.0
        self.armed = False
        self.ground_z = 0.0
        self.steady_since_s = math.nan
        self._stop_feeding = threading.Event()
        self._feeder: threading.Thread | None = None
        self.on_path_start = on_path_start
        self.start = np.asarray(scenario.obstacle_start_m, dtype=float)
        self.end = np.asarray(scenario.obstacle_end_m, dtype=float)
        self.path_commands = (
            PathCommands.NONE if scenario.obstacle_duration_s <= 0 else PathCommands.GO_TO
        )
        """How its path is flown (set by :meth:`upload_path`)."""

    # ------------------------------------------------------------------ measured
    def measured(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Its estimate's position (m) and world velocity (m/s), or None before one."""
        estimate = self.link.latest_estimate()
        if estimate is None:
            return None
        state = estimate.state
        return state[:3].copy(), quat.rotation_matrix(state[3:7]) @ state[7:10]

    def view(self, now_s: float) -> ObstacleView:
        planned_p, _ = self.planned(now_s)
        measured = self.measured()
        truth = self.link.true_state()
        true_m = None if truth is None else np.asarray(truth, dtype=float)[:3]
        if measured is None:  # before the first estimate (the pre-flight waits for one)
            return ObstacleView(planned_p, np.zeros(3), planned_p, True, math.inf, true_m)
        p, v = measured
        age = self.supervisor.estimate_age_s(now_s)
        return ObstacleView(p, v, planned_p, True, age, true_m)

    # ------------------------------------------------------------------ before
    def preflight(self, ego_position_m: np.ndarray) -> None:
        try:
            estimate = wait_for_settled_estimate(self.link, self.flight)
            self.supervisor.preflight(self.link.battery_voltage())
            check_firmware_supervisor(self.link, self.log, before_arming=True)
        except LinkError as exc:
            raise type(exc)(f"obstacle drone: {exc}") from exc
        cfg = self.config
        where = estimate.state[:3]
        self.ground_z = float(where[2])
        off = float(np.linalg.norm(where[:2] - self.start[:2]))
        if not off <= cfg.stand_tolerance_m:
            raise ObstacleError(
                f"the obstacle drone stands at ({where[0]:.2f}, {where[1]:.2f}) m, {off:.2f} m "
                f"from below its path's start ({self.start[0]:.2f}, {self.start[1]:.2f}) m: "
                f"put it there (within {cfg.stand_tolerance_m} m), and check that both "
                "drones' positioning uses the same world frame (origin and axes)"
            )
        apart = float(np.linalg.norm(np.asarray(ego_position_m)[:3] - where))
        if not apart >= cfg.min_apart_m:
            raise ObstacleError(
                f"the two drones stand {apart:.2f} m apart (at least {cfg.min_apart_m} m "
                "needed): are both estimates from the same drone, or is one URI wrong?"
            )
        self.log.metadata["obstacle_stand_m"] = ",".join(f"{v:.4f}" for v in where)
        self.upload_path()

    def upload_path(self) -> None:
        """Upload a moving path as a trajectory (see the module doc); a LinkError if the
        write fails (the flight is refused), ``go_to`` if the drone has no memory for it."""
        cfg = self.config
        pieces = obstacle_path_pieces(self.scenario, cfg.start_blend_s, cfg.end_blend_s)
        if pieces and cfg.path_by_trajectory:
            if not isinstance(self.link, TrajectoryCommander):
                why = f"its link {type(self.link).__name__} cannot upload a trajectory"
            else:
                try:
                    uploaded = self.link.upload_trajectory(PATH_TRAJECTORY_ID, pieces)
                except LinkError as exc:
                    raise type(exc)(f"obstacle drone: {exc}") from exc
                why = "it reports no trajectory memory"
                if uploaded:
                    self.path_commands = PathCommands.TRAJECTORY
            if self.path_commands != PathCommands.TRAJECTORY:
                logger.warning("obstacle drone: %s; its path is one linear go_to", why)
        self.log.metadata["obstacle_path_commands"] = str(self.path_commands)

    def take_off(self) -> None:
        arm(self.link, self.flight, self.log, on_request=self._armed)
        now = self.link.now()
        self.commander.takeoff(float(self.start[2]), self.config.takeoff_s)
        self._enter(ObstaclePhase.CLIMB, now, now + self.config.takeoff_s)
        deadline = now + self.config.ready_timeout_s
        while True:
            now = self.link.now()
            verdict = self.tick(now)
            if verdict.action != SafetyAction.CONTINUE:
                raise ObstacleError(f"obstacle drone, taking off: {verdict.reason}")
            if self.ready(now):
                return
            if now > deadline:
                raise ObstacleError(
                    f"the obstacle drone was not in place and steady within "
                    f"{self.config.ready_timeout_s:.0f} s of its take-off: landing it"
                )
            self.link.sleep_until(now + self.flight.control_dt_s)

    def _armed(self) -> None:
        self.armed = True
        if self._feeder is None:  # its own thread: the ego's arming and waits block ticks
            self._feeder = threading.Thread(
                target=self._feed_watchdog, name="obstacle-watchdog", daemon=True
            )
            self._feeder.start()

    def _feed_watchdog(self) -> None:
        """Feed the emergency-stop watchdog every ``watchdog_period_s`` until stopped."""
        while not self.link.link_lost:
            try:
                self.commander.feed_watchdog()
            except LinkError:  # the link closed
                return
            if self._stop_feeding.wait(self.config.watchdog_period_s):
                return

    # ------------------------------------------------------------------ in flight
    def tick(self, now_s: float) -> Verdict:
        if self.phase in (ObstaclePhase.GROUND, ObstaclePhase.LANDED, ObstaclePhase.LOST):
            return CONTINUE
        self._advance(now_s)
        verdict = self.supervisor.check(
            now_s,
            self.link.latest_estimate(),
            link_lost=self.link.link_lost,
            vbat_v=self.link.battery_voltage(),
            check_floor=False,
        )
        if verdict.action == SafetyAction.LINK_LOST:
            self._enter(ObstaclePhase.LOST, now_s)
            self.outcome, self.reason = "stopped", "link lost: its watchdog stops it within 1 s"
            return Verdict(SafetyAction.LINK_LOST, "obstacle drone: connection lost")
        short_gap = verdict.action == SafetyAction.HOVER_LEVEL and (
            self.supervisor.estimate_age_s(now_s) <= self.config.stale_abort_s
        )  # the policy sees the last measurement, at most stale_abort_s old (logged)
        if verdict.action != SafetyAction.CONTINUE and not short_gap:
            return Verdict(verdict.action, f"obstacle drone: {verdict.reason}")
        if self.phase == ObstaclePhase.PATH:
            error = self.view(now_s).tracking_error_m
            if not error <= self.config.max_tracking_error_m:
                return Verdict(
                    SafetyAction.LAND,
                    f"obstacle drone {error:.2f} m off its path (limit "
                    f"{self.config.max_tracking_error_m} m)",
                )
        return CONTINUE

    def ready(self, now_s: float) -> bool:
        return self.phase == ObstaclePhase.HOLD and (
            not math.isnan(self.steady_since_s)
            and now_s - self.steady_since_s >= self.config.steady_s
        )

    def start_path(self, now_s: float) -> None:
        super().start_path(now_s)
        duration = self.scenario.obstacle_duration_s
        if duration > 0 and self.phase == ObstaclePhase.HOLD:
            if self.path_commands == PathCommands.TRAJECTORY:
                assert isinstance(self.link, TrajectoryCommander)  # checked when uploaded
                self.link.start_trajectory(PATH_TRAJECTORY_ID)
            else:
                self.commander.go_to(self.end, duration, linear=True)
        if self.phase == ObstaclePhase.HOLD:
            self._enter(ObstaclePhase.PATH, now_s)
        if self.on_path_start is not None:
            self.on_path_start(now_s)

    def landing_spot(self, ego_position_m: np.ndarray) -> np.ndarray:
        ego = np.array(ego_position_m, dtype=float)
        measured = self.measured()
        if measured is None or self.phase not in (*_AIRBORNE, ObstaclePhase.LANDING):
            return ego
        # Where it may be over the next seconds: on its way (a lost link leaves its plan
        # running until its watchdog stops it, then it falls, still moving).
        p, v = measured[0][:2], measured[1][:2]
        way = v * self.config.drift_horizon_s
        s = float(np.clip((ego[:2] - p) @ way / max(float(way @ way), 1e-12), 0.0, 1.0))
        nearest = p + s * way
        apart = ego[:2] - nearest
        distance = float(np.linalg.norm(apart))
        clear = self.config.clear_column_m
        if distance >= clear:
            return ego
        away = apart / distance if distance > 1e-6 else np.array([1.0, 0.0])
        ego[:2] = nearest + clear * away  # straight away from where it may come down
        return ego

    def on_ego_landing(self, now_s: float, ego_position_m: np.ndarray) -> None:
        if self.phase not in _AIRBORNE or self.phase == ObstaclePhase.HOLD_FOR_EGO:
            return
        measured = self.measured()
        here = self.start if measured is None else measured[0]
        distance = float(np.linalg.norm(np.asarray(ego_position_m)[:3] - here))
        if distance < self.config.close_m:  # the ego goes down first
            self.commander.go_to(here, 1.0, linear=False)
            self._enter(ObstaclePhase.HOLD_FOR_EGO, now_s)
        else:
            self._land(now_s)

    def finish(self, ego_outcome: str, ego_state: np.ndarray | None) -> None:
        try:
            self._finish(ego_outcome, ego_state)
        except KeyboardInterrupt:
            self._stop_motors()
            raise
        finally:
            if self.phase not in (ObstaclePhase.LANDED, ObstaclePhase.LOST):
                self._stop_motors()
                if self.phase != ObstaclePhase.GROUND:
                    self.outcome = self.outcome or "stopped"
                    self.reason = self.reason or "not landed in time: motors stopped"

    def _finish(self, ego_outcome: str, ego_state: np.ndarray | None) -> None:
        if self.phase not in _AIRBORNE and self.phase != ObstaclePhase.LANDING:
            return
        now = self.link.now()
        if ego_outcome == "link_lost" and self.phase in _AIRBORNE and ego_state is not None:
            moved = self._clear_of_falling_ego(now, ego_state)
            if not moved:
                self.on_ego_landing(now, ego_state[:3])  # hold if close, else land now
        if self.phase == ObstaclePhase.HOLD_FOR_EGO and ego_outcome == "link_lost":
            # The ego may still fly on its firmware's watchdog (level, then off at 2 s).
            self._wait(now + DEFAULT_FIRMWARE.watchdog_lock_s + 0.5)
        if self.phase in _AIRBORNE:
            self._land(self.link.now())
        deadline = self.link.now() + self.config.landing_timeout_s + 1.0
        while self.phase == ObstaclePhase.LANDING and self.link.now() < deadline:
            self.tick(self.link.now())
            self.link.sleep_until(self.link.now() + self.flight.control_dt_s)

    def ego_fall_way(self, ego_state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Where an ego whose link is lost may come down: (from, to), horizontal (m).

        Its firmware flies on without setpoints (the last one for ``watchdog_level_s``,
        then level at that thrust) until ``watchdog_lock_s``, then stops the motors and
        it falls: about its last velocity for that long plus the fall."""
        ego = np.asarray(ego_state, dtype=float)
        velocity = quat.rotation_matrix(ego[3:7]) @ ego[7:10]
        height = max(float(ego[2]) - self.ground_z, 0.0)
        fall_s = math.sqrt(2.0 * height / DEFAULT_PARAMS.gravity_mps2)
        ahead_s = DEFAULT_FIRMWARE.watchdog_lock_s + fall_s
        return ego[:2].copy(), ego[:2] + velocity[:2] * ahead_s

    def _clear_of_falling_ego(self, now_s: float, ego_state: np.ndarray) -> bool:
        """The ego's link is lost: move sideways out of the column of its way down
        (:meth:`ego_fall_way`, ``clear_column_m``) and hold there until it is down;
        False if already clear (nothing sent)."""
        measured = self.measured()
        here = (self.start if measured is None else measured[0]).copy()
        a, b = self.ego_fall_way(ego_state)
        way = b - a
        s = float(np.clip((here[:2] - a) @ way / max(float(way @ way), 1e-12), 0.0, 1.0))
        nearest = a + s * way
        apart = here[:2] - nearest
        distance = float(np.linalg.norm(apart))
        clear = self.config.clear_column_m
        if distance >= clear:
            return False
        if distance > 1e-6:
            away = apart / distance
        elif float(np.linalg.norm(way)) > 1e-6:
            away = np.array([-way[1], way[0]]) / float(np.linalg.norm(way))
        else:
            away = np.array([1.0, 0.0])
        (x_lo, x_hi), (y_lo, y_hi) = FLIGHT_BOX_M[:2]
        goal = here.copy()
        for side in (away, -away):  # straight away; across the way if that leaves the box
            goal[:2] = nearest + clear * side
            if x_lo <= goal[0] <= x_hi and y_lo <= goal[1] <= y_hi:
                break
        step = float(np.linalg.norm(goal - here))
        duration = max(step / self.config.escape_speed_mps, self.config.escape_min_s)
        logger.warning(
            "obstacle drone: the ego's link is lost; moving %.2f m out of its way down", step
        )
        self.commander.go_to(goal, duration, linear=False)
        self._enter(ObstaclePhase.HOLD_FOR_EGO, now_s)
        return True

    def _wait(self, until_s: float) -> None:
        while self.link.now() < until_s and self.phase not in (ObstaclePhase.LOST,):
            self.tick(self.link.now())
            self.link.sleep_until(self.link.now() + self.flight.control_dt_s)

    # ------------------------------------------------------------------ helpers
    def _enter(self, phase: ObstaclePhase, now_s: float, until_s: float = math.nan) -> None:
        if phase != self.phase:
            logger.info("obstacle drone: %s -> %s", self.phase, phase)
        self.phase, self.phase_t0_s, self.phase_until_s = phase, now_s, until_s
        self.steady_since_s = math.nan

    def _advance(self, now_s: float) -> None:
        cfg = self.config
        measured = self.measured()
        match self.phase:
            case ObstaclePhase.CLIMB if now_s >= self.phase_until_s:
                here = self.start if measured is None else measured[0]
                duration = max(
                    float(np.linalg.norm(self.start - here)) / cfg.transit_speed_mps, 1.0
                )
                self.commander.go_to(self.start, duration, linear=False)
                self._enter(ObstaclePhase.MOVE, now_s, now_s + duration)
            case ObstaclePhase.MOVE if now_s >= self.phase_until_s:
                self._enter(ObstaclePhase.HOLD, now_s)
            case ObstaclePhase.HOLD if measured is not None:
                p, v = measured
                still = float(np.linalg.norm(p - self.start)) < cfg.steady_tolerance_m
                if still and float(np.linalg.norm(v)) < cfg.steady_speed_mps:
                    if math.isnan(self.steady_since_s):
                        self.steady_since_s = now_s
                else:
                    self.steady_since_s = math.nan
            case ObstaclePhase.LANDING if measured is not None:
                landed = measured[0][2] < self.ground_z + cfg.landed_height_m
                if landed or now_s > self.phase_until_s:
                    self._stop_motors()
                    self.outcome = "landed" if landed else "stopped"
                    self.reason = self.reason or ("landed" if landed else "landing timed out")
                    self._enter(ObstaclePhase.LANDED, now_s)

    def _land(self, now_s: float) -> None:
        measured = self.measured()
        height = float(self.start[2] if measured is None else measured[0][2])
        duration = max((height - self.ground_z) / self.config.landing_speed_mps, 1.0)
        self.commander.land(self.ground_z, duration)
        self._enter(ObstaclePhase.LANDING, now_s, now_s + self.config.landing_timeout_s)

    def _stop_motors(self) -> None:
        self._stop_feeding.set()
        if not self.armed or self.link.link_lost:
            return
        try:
            self.commander.stop_high_level()
            self.link.send_stop()
        except LinkError as exc:  # the link went meanwhile: its watchdog stops it
            logger.warning("obstacle drone: stop not sent (%s)", exc)
