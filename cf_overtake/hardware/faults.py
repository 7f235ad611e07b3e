"""Fault injection in simulation: every fault, over a batch of seeds, must end safely.

=================== =================================================================
fault               what the simulated radio / drone does
=================== =================================================================
none                nothing (the reference)
link_drop           every packet lost, both ways, from a random time on
packet_loss         20 % of the packets lost, each way, the whole flight
latency_spike       +100 ms latency each way for 0.5 s from a random time
frozen_estimator    the estimate stops changing from a random time on
=================== =================================================================

A case **ends safely** when, 3 s after the flight loop returned (time for the
firmware's watchdog to act), the drone's motors are off and it rests on the floor,
having either landed (a landing phase ended it), been stopped (stop sequence or
watchdog) or never taken off (the flight refused to arm: a lost arming request three
times in a row), and its true position never left the geofence box while the host was in
control (until the flight loop returned).

After a link drop nothing the host sends arrives: the firmware flies the last
setpoint for 0.5 s, then levels with the same thrust, then stops the motors at 2 s
(docs/crazyflie.md §5), and the drone coasts meanwhile. That excursion is reported apart
(``breach_after_loop``, ``max_abs_xy_after_m``): it is the watchdog's, the last resort
the issue leaves it to, and no host-side rule can prevent it.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np

from cf_overtake.envs.scenarios import Scenario
from cf_overtake.hardware.flight import FlightConfig, FlightResult, Outcome, fly
from cf_overtake.hardware.link import LinkError, SimulationUnstableError
from cf_overtake.hardware.sim_link import FaultPlan, SimLink, SimLinkConfig
from cf_overtake.hardware.supervisor import Geofence, SafetySupervisor, SupervisorConfig
from cf_overtake.params import DEFAULT_PARAMS, CrazyflieParams
from cf_overtake.policies.base import Policy

__all__ = [
    "FAULT_NAMES",
    "fault_plan",
    "FaultCaseResult",
    "track_figures",
    "run_fault_case",
    "run_fault_campaign",
    "summary_table",
]

FAULT_NAMES: tuple[str, ...] = (
    "none", "link_drop", "packet_loss", "latency_spike", "frozen_estimator",
)  # fmt: skip

FAULT_WINDOW_S = (2.0, 9.0)
"""Random fault times are drawn in this window of link time (s): from the climb to the
end of a typical policy phase."""

SETTLE_AFTER_S = 3.0
"""Simulated time after the flight loop, for the watchdog (2 s) and a fall (s)."""


def fault_plan(name: str, rng: np.random.Generator) -> tuple[FaultPlan, float]:
    """The fault ``name`` with its random time; returns (plan, fault time s or nan)."""
    t = float(rng.uniform(*FAULT_WINDOW_S))
    match name:
        case "none":
            return FaultPlan(), math.nan
        case "link_drop":
            return FaultPlan(link_drop_at_s=t), t
        case "packet_loss":
            return FaultPlan(packet_loss=0.2), math.nan
        case "latency_spike":
            return FaultPlan(latency_spike_at_s=t, latency_spike_s=0.1), t
        case "frozen_estimator":
            return FaultPlan(freeze_estimator_at_s=t), t
        case _:
            raise ValueError(f"unknown fault {name!r}; choose from {list(FAULT_NAMES)}")


@dataclass
class FaultCaseResult:
    """One fault, one seed.

    :param fault: the fault's name.
    :param seed: the seed of the fault time, noise and loss draws.
    :param fault_time_s: when it struck (link time, s), nan if it has no time.
    :param outcome: how the flight loop ended (``Outcome``).
    :param reason: why.
    :param ended: "landed", "stopped", "refused" (never took off: the flight refused to
        arm or to take off, on the floor with the motors off) or "airborne" (motors
        still on or not on the floor).
    :param safe: ended landed or stopped, on the floor, motors off, no breach.
    :param geofence_breach: the true position left the fence while the host was in control.
    :param breach_after_loop: it left the fence after the flight loop returned (the
        firmware's watchdog flying, e.g. after a link drop).
    :param max_abs_xy_m: largest |x| or |y| of the true position (m).
    :param max_z_m: highest true position (m).
    :param touchdown_speed_mps: fastest vertical speed at the floor (m/s).
    :param reached_target: the policy reached the target.
    :param min_obstacle_distance_m: closest estimate-to-obstacle distance while the policy flew (m).
    :param overruns: compute overruns counted.
    :param stale: stale-estimate events counted.
    """

    fault: str
    seed: int
    fault_time_s: float
    outcome: str
    reason: str
    ended: str
    safe: bool
    geofence_breach: bool
    breach_after_loop: bool
    max_abs_xy_m: float
    max_z_m: float
    touchdown_speed_mps: float
    reached_target: bool
    min_obstacle_distance_m: float
    overruns: int
    stale: int

    def as_dict(self) -> dict[str, Any]:
        """JSON-able (nan -> None)."""
        return {
            k: (None if isinstance(v, float) and math.isnan(v) else v)
            for k, v in asdict(self).items()
        }


def _ended(link: SimLink, outcome: Outcome, ground_z: float) -> str:
    if outcome is Outcome.SIM_UNSTABLE:
        return "sim_unstable"  # the physics is void: nothing to judge, not safe
    state = link.true_state()
    on_floor = state[2] <= ground_z + 0.01 and float(np.linalg.norm(state[7:10])) < 0.05
    if link.motors_enabled or not on_floor:
        return "airborne"
    if outcome is Outcome.REFUSED:
        return "refused"
    return "landed" if outcome in (Outcome.LANDED, Outcome.LANDED_BLIND) else "stopped"


def track_figures(
    fence: Geofence, times: np.ndarray, positions: np.ndarray, loop_end_s: float
) -> dict[str, Any]:
    """A case's figures from the true track (times (T,) s, positions (T, 3) m):
    ``geofence_breach`` (outside the fence while the control loop ran, until
    ``loop_end_s``), ``breach_after_loop`` (only after), the largest |x|, |y| and z (m)."""
    positions = np.asarray(positions, dtype=float).reshape(-1, 3)
    outside = np.array([bool(fence.breach(p, check_floor=False)) for p in positions], bool)
    in_loop = np.asarray(times) <= loop_end_s
    return {
        "geofence_breach": bool(np.any(outside & in_loop)),
        "breach_after_loop": bool(np.any(outside & ~in_loop)),
        "max_abs_xy_m": float(np.abs(positions[:, :2]).max()) if len(positions) else 0.0,
        "max_z_m": float(positions[:, 2].max()) if len(positions) else 0.0,
    }


def run_fault_case(
    policy: Policy,
    scenario: Scenario,
    fault: str,
    seed: int,
    flight_config: FlightConfig,
    sim_config: SimLinkConfig | None = None,
    params: CrazyflieParams = DEFAULT_PARAMS,
) -> FaultCaseResult:
    """Fly one faulty flight in simulation and judge how it ended."""
    rng = np.random.default_rng(seed)
    plan, fault_time = fault_plan(fault, rng)
    base = sim_config or SimLinkConfig(realtime=False)
    link = SimLink(scenario, replace(base, faults=plan, seed=seed), params)
    fence = Geofence.from_params(params)
    supervisor = SafetySupervisor(replace(SupervisorConfig.from_params(params), geofence=fence))
    with link:
        try:
            result = fly(
                link, policy, scenario, flight_config, supervisor=supervisor, params=params
            )
        except LinkError as refused:  # refused before take-off (arming, battery ...)
            result = FlightResult(Outcome.REFUSED, str(refused))
        loop_end_s = link.now()
        try:
            link.run_for(SETTLE_AFTER_S)
        except SimulationUnstableError as diverged:
            result.outcome, result.reason = Outcome.SIM_UNSTABLE, str(diverged)
        times = np.array([t for t, _, _ in link.history])
        positions = np.array([s[:3] for _, s, _ in link.history])
        ground_z = float(positions[0, 2]) if len(positions) else 0.0
        ended = _ended(link, result.outcome, ground_z)
    track = track_figures(fence, times, positions, loop_end_s)
    return FaultCaseResult(
        fault=fault,
        seed=seed,
        fault_time_s=fault_time,
        outcome=str(result.outcome),
        reason=result.reason,
        ended=ended,
        safe=ended not in ("airborne", "sim_unstable") and not track["geofence_breach"],
        **track,
        touchdown_speed_mps=link.touchdown_speed_mps,
        reached_target=result.reached_target,
        min_obstacle_distance_m=result.min_obstacle_distance_m,
        overruns=result.counters.overruns,
        stale=result.counters.stale,
    )


def run_fault_campaign(
    policy: Policy,
    scenario: Scenario,
    faults: tuple[str, ...] | list[str],
    seeds: tuple[int, ...] | list[int],
    flight_config: FlightConfig,
    sim_config: SimLinkConfig | None = None,
    params: CrazyflieParams = DEFAULT_PARAMS,
) -> list[FaultCaseResult]:
    """Every fault over every seed (the same policy, reset at each hand-over)."""
    for fault in faults:
        if fault not in FAULT_NAMES:
            raise ValueError(f"unknown fault {fault!r}; choose from {list(FAULT_NAMES)}")
    return [
        run_fault_case(policy, scenario, fault, seed, flight_config, sim_config, params)
        for fault in faults
        for seed in seeds
    ]


def summary_table(results: list[FaultCaseResult]) -> str:
    """One row per fault: cases, safe, landed / stopped, breaches, reached, worst figures."""
    header = (
        f"{'fault':<17}{'cases':>6}{'safe':>6}{'landed':>8}{'stopped':>9}{'refused':>9}"
        f"{'airborne':>10}"
        f"{'breach':>8}{'after':>7}{'reached':>9}{'max|xy| m':>11}{'touch m/s':>11}"
    )
    lines = [header, "-" * len(header)]
    for fault in dict.fromkeys(r.fault for r in results):
        rows = [r for r in results if r.fault == fault]
        lines.append(
            f"{fault:<17}{len(rows):>6}{sum(r.safe for r in rows):>6}"
            f"{sum(r.ended == 'landed' for r in rows):>8}"
            f"{sum(r.ended == 'stopped' for r in rows):>9}"
            f"{sum(r.ended == 'refused' for r in rows):>9}"
            f"{sum(r.ended == 'airborne' for r in rows):>10}"
            f"{sum(r.geofence_breach for r in rows):>8}"
            f"{sum(r.breach_after_loop for r in rows):>7}"
            f"{sum(r.reached_target for r in rows):>9}"
            f"{max(r.max_abs_xy_m for r in rows):>11.2f}"
            f"{max(r.touchdown_speed_mps for r in rows):>11.2f}"
        )
    total = len(results)
    lines.append("-" * len(header))
    lines.append(
        f"{sum(r.safe for r in results)}/{total} cases ended safely "
        "(breach: while the host flew; after: once the firmware's watchdog flew)"
    )
    return "\n".join(lines)
