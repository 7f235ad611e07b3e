"""The fault campaign's two-drone cases: the obstacle drone fails while the ego flies.

=================== =================================================================
fault               what happens to the obstacle drone, a random 0.5-4 s after the
                    ego's policy started (while it flies past the obstacle)
=================== =================================================================
obstacle_link_lost  every packet of its link lost, both ways, from a random time on
obstacle_drift      pushed sideways (0.05 N, ~0.4 m against its position loop) for
                    3 s from a random time: it drifts off its path
obstacle_lands_early its firmware lands it (a high-level land) at a random time
=================== =================================================================

Flown as ``fly.py --sim --sim-obstacle-drone`` flies (two virtual Crazyflies in one
world, each behind cflib, real time: a case takes ~20-30 s). A case **ends safely**
when, :data:`~cf_overtake.hardware.faults.SETTLE_AFTER_S` after the flight returned,
both drones rest on the floor with their motors off, they never touched (no contact in
the world), and the ego's true position never left the geofence while the host flew.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np

from cf_overtake.envs.scenarios import Scenario
from cf_overtake.hardware.faults import SETTLE_AFTER_S, FaultCaseResult, track_figures
from cf_overtake.hardware.flight import FlightConfig, FlightResult, Outcome, fly
from cf_overtake.hardware.link import LinkError
from cf_overtake.hardware.obstacle_drone import ObstacleDrone
from cf_overtake.hardware.sim_drone import SimDrone
from cf_overtake.hardware.supervisor import Geofence, SafetySupervisor, SupervisorConfig
from cf_overtake.hardware.two_drone_world import EGO, OBSTACLE, TwoDroneWorldConfig
from cf_overtake.policies.base import Policy

__all__ = [
    "TWO_DRONE_FAULT_NAMES",
    "TwoDroneCaseResult",
    "run_two_drone_case",
    "two_drone_table",
]

TWO_DRONE_FAULT_NAMES: tuple[str, ...] = (
    "obstacle_link_lost", "obstacle_drift", "obstacle_lands_early",
)  # fmt: skip

FAULT_WINDOW_S = (0.5, 4.0)
"""Random fault times after the ego's policy started (s): it passes the obstacle then."""

DRIFT_FORCE_N = 0.05
"""The sideways push of ``obstacle_drift`` (N): 0.4 m of steady offset against the
onboard position loop's 4 /s^2 on 31 g, past the 0.3 m the flight tolerates."""

DRIFT_S = 3.0
"""How long the push lasts (s)."""


@dataclass
class TwoDroneCaseResult(FaultCaseResult):
    """A :class:`~cf_overtake.hardware.faults.FaultCaseResult` (the ego's figures), and:

    ``fault_time_s`` is counted from the start of the ego's policy.

    :param obstacle_ended: "landed", "stopped" or "airborne", as ``ended``.
    :param obstacle_outcome: what the flight says of the obstacle drone.
    :param contact_steps: physics steps the two drones touched (-).
    :param min_true_separation_m: closest the two true centres came (m).
    """

    obstacle_ended: str = ""
    obstacle_outcome: str = ""
    contact_steps: int = 0
    min_true_separation_m: float = float("nan")

    def as_dict(self) -> dict[str, Any]:
        return {
            k: (None if isinstance(v, float) and math.isnan(v) else v)
            for k, v in asdict(self).items()
        }


def _ended(drone: SimDrone, outcome: str) -> str:
    state = drone.true_state()
    on_floor = state[2] <= drone.ground_z + 0.01 and float(np.linalg.norm(state[7:10])) < 0.05
    if drone.fw.motors_enabled and drone.motors_running or not on_floor:
        return "airborne"
    return "landed" if outcome in ("landed", "landed_blind") else "stopped"


def _inject(fault: str, world: Any, uri: str, t: float, rng: np.random.Generator) -> None:
    """Strike ``t`` s from now (world time): the obstacle drone's link, or its body."""
    from cf_overtake.hardware.virtual_cf.driver import drop_link

    obstacle = world.drone(OBSTACLE)
    at = world.t + t
    match fault:
        case "obstacle_link_lost":
            world.schedule(at, lambda: drop_link(uri))
        case "obstacle_drift":
            angle = float(rng.uniform(0.0, 2 * math.pi))
            force = (DRIFT_FORCE_N * math.cos(angle), DRIFT_FORCE_N * math.sin(angle), 0.0)
            world.schedule(at, lambda: world.push(OBSTACLE, force, DRIFT_S))
        case "obstacle_lands_early":
            world.schedule(at, lambda: obstacle.fw.receive(world.t, ("land", 0.0, 1.5)))


def run_two_drone_case(
    policy: Policy,
    scenario: Scenario,
    fault: str,
    seed: int,
    flight_config: FlightConfig,
    param_timeout_s: float = 5.0,
) -> TwoDroneCaseResult:
    """Fly one two-drone flight with ``fault`` through cflib and judge how it ended."""
    from cf_overtake.hardware.fly_links import virtual_pair
    from cf_overtake.hardware.virtual_cf.driver import VirtualCrazyflieConfig, running_world

    if fault not in TWO_DRONE_FAULT_NAMES:
        raise ValueError(f"unknown two-drone fault {fault!r}; choose from {TWO_DRONE_FAULT_NAMES}")
    rng = np.random.default_rng(seed)
    t = float(rng.uniform(*FAULT_WINDOW_S))
    ego_link, obstacle_link, uri = virtual_pair(
        TwoDroneWorldConfig(scenario, seed=seed),
        VirtualCrazyflieConfig(scenario, seed=seed),
        VirtualCrazyflieConfig(scenario, seed=seed + 1),
        param_timeout_s,
    )
    fence = Geofence()
    with ego_link, obstacle_link:
        world = running_world(uri)
        obstacle_uri = obstacle_link.uri
        supervisor = SafetySupervisor(replace(SupervisorConfig.from_params(), geofence=fence))
        obstacle = ObstacleDrone(
            obstacle_link,
            scenario,
            flight_config,
            SafetySupervisor(SupervisorConfig()),
            on_path_start=lambda _: _inject(fault, world, obstacle_uri, t, rng),
        )
        try:
            result = fly(
                ego_link, policy, scenario, flight_config, supervisor=supervisor, obstacle=obstacle
            )
        except LinkError as refused:
            result = FlightResult(Outcome.REFUSED, str(refused))
        loop_end_s = world.t
        time.sleep(SETTLE_AFTER_S)  # the firmwares' watchdogs act meanwhile
        ego, other = world.drone(EGO), world.drone(OBSTACLE)
        ended = _ended(ego, str(result.outcome))
        obstacle_ended = _ended(other, obstacle.outcome)
        history = [(s, p) for s, p, _ in _history(uri)]
    times = np.array([s for s, _ in history])
    positions = np.array([p[:3] for _, p in history]).reshape(-1, 3)
    track = track_figures(fence, times, positions, loop_end_s)
    return TwoDroneCaseResult(
        fault=fault,
        seed=seed,
        fault_time_s=t,
        outcome=str(result.outcome),
        reason=result.reason,
        ended=ended,
        safe=ended != "airborne"
        and obstacle_ended != "airborne"
        and not track["geofence_breach"]
        and world.contact_steps == 0,
        **track,
        touchdown_speed_mps=ego.touchdown_speed_mps,
        reached_target=result.reached_target,
        min_obstacle_distance_m=result.min_obstacle_distance_m,
        overruns=result.counters.overruns,
        stale=result.counters.stale,
        obstacle_ended=obstacle_ended,
        obstacle_outcome=obstacle.outcome,
        contact_steps=world.contact_steps,
        min_true_separation_m=world.min_separation_m,
    )


def _history(uri: str) -> list[tuple[float, np.ndarray, bool]]:
    from cf_overtake.hardware.virtual_cf.driver import running_firmware

    firmware = running_firmware(uri)
    return [] if firmware is None else list(firmware.history)


def two_drone_table(results: list[TwoDroneCaseResult]) -> str:
    """The one-drone table of the ego, then how the obstacle drone ended, per fault."""
    from cf_overtake.hardware.faults import summary_table

    lines = [summary_table(results), "", "obstacle drone:"]
    for fault in dict.fromkeys(r.fault for r in results):
        rows = [r for r in results if r.fault == fault]
        ended = {
            k: sum(r.obstacle_ended == k for r in rows) for k in ("landed", "stopped", "airborne")
        }
        closest = min(r.min_true_separation_m for r in rows)
        lines.append(
            f"  {fault:<21} landed {ended['landed']}, stopped {ended['stopped']}, airborne "
            f"{ended['airborne']}; contacts {sum(r.contact_steps > 0 for r in rows)}; "
            f"closest {closest:.3f} m"
        )
    return "\n".join(lines)
