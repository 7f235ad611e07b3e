"""The obstacle drone's path as an uploaded trajectory, end to end through cflib: its
``TrajectoryMemory`` written over the memory port, ``define_trajectory`` and
``start_trajectory`` to the virtual Crazyflie's high-level commander, the pieces flown
by the obstacle drone of a two-drone world (real time).

The virtual firmware answers the memory port with its trajectory memory and gives port
8's trajectory commands to the drone's high-level commander (``virtual_cf/firmware.py``).
A drone without a trajectory memory flies its path as one linear go-to (tested with a
link that reports no trajectory memory).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from doubles import GoToPolicy
from test_two_drone_flight import FakeObstacleLink

from cf_overtake.envs.scenarios import make_scenario
from cf_overtake.hardware.cflib_link import CflibLink
from cf_overtake.hardware.flight import FlightConfig, Outcome, fly
from cf_overtake.hardware.link import LinkError
from cf_overtake.hardware.obstacle_drone import (
    PATH_TRAJECTORY_ID,
    ObstacleConfig,
    ObstacleDrone,
    PathCommands,
)
from cf_overtake.hardware.supervisor import SafetySupervisor, SupervisorConfig
from cf_overtake.hardware.telemetry import FlightLog
from cf_overtake.hardware.trajectory import (
    TrajectoryUploadError,
    obstacle_path_pieces,
    pack_pieces,
)
from cf_overtake.hardware.two_drone_world import EGO, OBSTACLE, TwoDroneWorldConfig
from cf_overtake.hardware.virtual_cf import driver

BASE = make_scenario("overtake")
_u = np.subtract(BASE.target_m, BASE.start_m)
_side = np.array([_u[1], -_u[0], 0.0]) / np.hypot(_u[0], _u[1])
SCENARIO = BASE.with_overrides(
    obstacle_start_m=tuple(np.add(BASE.obstacle_start_m, 0.45 * _side)),
    name="overtake_aside",
)
"""The overtake's obstacle path moved 0.45 m sideways: the straight-flying test policy
passes it (the path, its timing and speed are the overtake's)."""
FAST = FlightConfig(settle_s=0.5, policy_timeout_s=10.0, arm_wait_s=0.5)


def _fly_two(tmp_path: Path, scenario, config: ObstacleConfig):
    driver.install()
    ego_uri, obstacle_uri = driver.register_two_drones(TwoDroneWorldConfig(scenario))
    links = [
        CflibLink(
            uri,
            probe=False,
            cache_dir=tmp_path / "toc",
            truth=lambda uri=uri, role=role: driver.running_world(uri).drone(role).true_state(),
        )
        for uri, role in ((ego_uri, EGO), (obstacle_uri, OBSTACLE))
    ]
    log = FlightLog()
    with links[0], links[1]:
        drone = ObstacleDrone(
            links[1], scenario, FAST, SafetySupervisor(SupervisorConfig()), config, log
        )
        result = fly(links[0], GoToPolicy(), scenario, FAST, log=log, obstacle=drone)
    return result, drone, driver.running_firmware(obstacle_uri)


@pytest.mark.slow
def test_the_obstacle_flies_its_uploaded_path_through_cflib_and_both_land(
    tmp_path: Path,
) -> None:
    config = ObstacleConfig(takeoff_s=1.5, steady_s=0.5)
    result, drone, firmware = _fly_two(tmp_path, SCENARIO, config)
    assert result.outcome == Outcome.LANDED and result.reached_target, result.reason
    assert result.obstacle_outcome == "landed"
    assert result.log.metadata["obstacle_path_commands"] == "trajectory"
    pieces = obstacle_path_pieces(SCENARIO, config.start_blend_s, config.end_blend_s)
    data = pack_pieces(pieces)
    commander = firmware.drone.fw.high_level
    assert bytes(commander.memory[: len(data)]) == data  # what cflib wrote, byte for byte
    assert commander.definitions[PATH_TRAJECTORY_ID] == (1, 0, 0, len(pieces))
    c = result.log.arrays()
    policy = c["phase"] == "policy"
    true = np.stack([c[f"obstacle_true_{a}"] for a in "xyz"], axis=1)[policy]
    planned = np.stack([c[f"obstacle_planned_{a}"] for a in "xyz"], axis=1)[policy]
    moved = np.linalg.norm(true[-1] - true[0])
    assert moved > 0.25  # it flew its path (0.1 m/s while the policy flew) ...
    assert np.linalg.norm(true - planned, axis=1).max() < 0.08  # ... on the plan
    assert result.min_true_separation_m >= 0.138


class _Link:
    """What :class:`ObstacleDrone` is asked at its pre-flight, for the upload alone."""

    def __init__(self, answer) -> None:
        self.answer = answer
        self.uploaded: list[tuple] = []

    def upload_trajectory(self, trajectory_id: int, pieces) -> bool:
        self.uploaded.append((trajectory_id, len(pieces)))
        if isinstance(self.answer, Exception):
            raise self.answer
        return self.answer

    def start_trajectory(self, trajectory_id: int, time_scale: float = 1.0) -> None: ...


def _upload_with(answer) -> ObstacleDrone:
    class Link(FakeObstacleLink, _Link):
        def __init__(self) -> None:
            FakeObstacleLink.__init__(self, SCENARIO.obstacle_start_m)
            _Link.__init__(self, answer)

    drone = ObstacleDrone(Link(), SCENARIO, FAST, SafetySupervisor(SupervisorConfig()))
    drone.upload_path()
    return drone


def test_a_drone_without_a_trajectory_memory_flies_its_path_as_one_linear_go_to() -> None:
    drone = _upload_with(False)
    assert drone.path_commands == PathCommands.GO_TO
    assert drone.log.metadata["obstacle_path_commands"] == "go_to"
    assert drone.link.uploaded == [(PATH_TRAJECTORY_ID, 4)]


def test_a_failed_upload_refuses_the_flight() -> None:
    with pytest.raises(LinkError, match="obstacle drone: .*memory"):
        _upload_with(TrajectoryUploadError("writing the trajectory to its memory failed"))
