"""What a flight's figures are, from its log (:mod:`~cf_overtake.hardware.flight` fills
its :class:`~cf_overtake.hardware.flight_config.FlightResult` with them at the end):
the policy's compute times, the closest approach to the other drone, the distance to
the target when the policy handed over, how much the roll and pitch setpoints
changed from one policy tick to the next; with an obstacle drone, the closest the two
true states came (a simulator's) and its largest tracking error."""

from __future__ import annotations

import numpy as np

from cf_overtake.envs.actions import setpoint_steps_deg
from cf_overtake.hardware.flight_config import FlightResult, Phase
from cf_overtake.hardware.telemetry import FlightLog

__all__ = ["summarise_flight"]


def summarise_flight(result: FlightResult, log: FlightLog, compute_ms: list[float]) -> None:
    """Fill ``result``'s figures from the policy's ``compute_ms`` and the ``log``'s
    policy phase (those without data keep their NaN)."""
    r = result
    if compute_ms:
        ms = np.array(compute_ms)
        r.compute_ms_median = float(np.median(ms))
        r.compute_ms_p95 = float(np.percentile(ms, 95))
        r.compute_ms_max = float(ms.max())
    if not len(log):
        return
    columns = log.arrays()
    ego = np.stack([columns[f"true_{a}"] for a in "xyz"], axis=1)
    other = np.stack([columns[f"obstacle_true_{a}"] for a in "xyz"], axis=1)
    both = np.all(np.isfinite(ego), axis=1) & np.all(np.isfinite(other), axis=1)
    if np.any(both):
        r.min_true_separation_m = float(np.linalg.norm(ego[both] - other[both], axis=1).min())
    policy = columns["phase"] == Phase.POLICY
    if not np.any(policy):
        return
    r.min_obstacle_distance_m = float(columns["dist_obstacle_m"][policy].min())
    if np.any(columns["obstacle_measured"][policy]):
        r.max_obstacle_tracking_error_m = float(
            np.nanmax(columns["obstacle_tracking_error_m"][policy])
        )
    r.final_distance_to_target_m = float(columns["dist_target_m"][policy][-1])
    angles = np.stack(
        [columns["setpoint_roll_deg"][policy], columns["setpoint_pitch_deg"][policy]], axis=1
    )
    r.setpoint_step_rms_deg, r.setpoint_step_max_deg = setpoint_steps_deg(angles)
