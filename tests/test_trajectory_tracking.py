"""How closely the obstacle drone flies its path: the uploaded trajectory against one
linear go-to, in the two-drone world without cflib (its firmware fed directly, faster
than real time), the same take-off, the same hover at the path's start.

A linear go-to commands the path's velocity steps (from rest at once, to rest at once):
the drone's position loop lags behind the start and overshoots the end. The uploaded
path blends both corners (:func:`~cf_overtake.hardware.trajectory.obstacle_path_pieces`)
and is closer to the plan at both. Run as a script for the table of docs/two_drones.md
§7: ``python tests/test_trajectory_tracking.py``.
"""

from __future__ import annotations

import numpy as np
import pytest

from cf_overtake.envs.scenarios import Scenario, make_scenario
from cf_overtake.hardware.trajectory import obstacle_path_pieces, pack_pieces
from cf_overtake.hardware.two_drone_world import OBSTACLE, TwoDroneWorld, TwoDroneWorldConfig

START_WINDOW_S = 1.5
"""The path's start: its first 1.5 s (s)."""
END_WINDOW_S = (0.75, 1.5)
"""The path's end: from 0.75 s before it to 1.5 s after (s)."""


def track(scenario: Scenario, commands: str) -> dict[str, float]:
    """Fly the obstacle drone of ``scenario`` along its path with ``commands`` (``go_to``
    or ``trajectory``): its largest distance from the plan (m) over the path's start,
    its end and all of it, and the RMS (m), from the true state every 20 ms."""
    world = TwoDroneWorld(TwoDroneWorldConfig(scenario, downwash=None))
    drone = world.drone(OBSTACLE)
    firmware, start = drone.fw, np.asarray(scenario.obstacle_start_m)
    firmware.receive(0.0, "arm")
    firmware.receive(0.0, ("takeoff", float(start[2]), 2.0))
    world.advance_to(2.5)
    firmware.receive(world.t, ("go_to", tuple(start), 2.0, False, False))
    world.advance_to(6.0)  # in place and steady
    t0, duration = world.t, scenario.obstacle_duration_s
    if commands == "go_to":
        firmware.receive(t0, ("go_to", tuple(scenario.obstacle_end_m), duration, False, True))
    else:
        pieces = obstacle_path_pieces(scenario)
        firmware.high_level.write_memory(0, pack_pieces(pieces))
        firmware.high_level.define_trajectory(1, 1, 0, 0, len(pieces))
        firmware.high_level.start_trajectory(t0, 1)
    t, error = [], []
    while world.t < t0 + duration + END_WINDOW_S[1]:
        world.advance_to(world.t + 0.02)
        t.append(world.t - t0)
        error.append(np.linalg.norm(drone.true_state()[:3] - scenario.obstacle_state(t[-1])[0]))
    t_s, e = np.array(t), np.array(error)
    end = t_s >= duration - END_WINDOW_S[0]
    return {
        "start_m": float(e[t_s <= START_WINDOW_S].max()),
        "end_m": float(e[end].max()),
        "max_m": float(e.max()),
        "rms_m": float(np.sqrt(np.mean(e**2))),
    }


def _faster(scenario: Scenario, speed_mps: float) -> Scenario:
    v = np.asarray(scenario.obstacle_velocity_mps)
    v = v / np.linalg.norm(v) * speed_mps
    return scenario.with_overrides(
        obstacle_velocity_mps=tuple(v), obstacle_duration_s=0.6 / speed_mps, name="fast"
    )


CASES = {
    "overtake": make_scenario("overtake"),
    "crossing": make_scenario("crossing"),
    "overtake at 0.3 m/s": _faster(make_scenario("overtake"), 0.3),
}


@pytest.mark.parametrize("name", ["overtake", "crossing"])
def test_the_uploaded_path_is_closer_to_the_plan_than_a_linear_go_to(name: str) -> None:
    go_to, uploaded = (track(CASES[name], commands) for commands in ("go_to", "trajectory"))
    assert uploaded["start_m"] < 0.7 * go_to["start_m"]
    assert uploaded["end_m"] < 0.4 * go_to["end_m"]
    assert uploaded["rms_m"] < 0.6 * go_to["rms_m"]


if __name__ == "__main__":
    print("| path | commands | start (first 1.5 s) | end (-0.75..+1.5 s) | largest | RMS |")
    print("|---|---|---|---|---|---|")
    for name, scenario in CASES.items():
        for commands in ("go_to", "trajectory"):
            f = track(scenario, commands)
            cells = " | ".join(
                f"{100 * f[k]:.1f} cm" for k in ("start_m", "end_m", "max_m", "rms_m")
            )
            print(f"| {name} | {commands} | {cells} |")
