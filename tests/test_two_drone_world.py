"""Two Crazyflies in one MuJoCo world, and the obstacle's high-level commander.

The planner's polynomials, the world's physics (a collision moves both drones, the
downwash pushes the lower one), the emergency-stop watchdog, and the high-level
commander flown through cflib's own ``HighLevelCommander`` to the virtual Crazyflie.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from cf_overtake.envs.downwash import DEFAULT_DOWNWASH
from cf_overtake.envs.scenarios import make_scenario
from cf_overtake.hardware.cflib_link import CflibLink
from cf_overtake.hardware.link import HighLevelCommander
from cf_overtake.hardware.sim_high_level import HighLevelCommander as Planner
from cf_overtake.hardware.sim_high_level import PlannerState, PolynomialPlan
from cf_overtake.hardware.two_drone_world import EGO, OBSTACLE, TwoDroneWorld, TwoDroneWorldConfig
from cf_overtake.hardware.virtual_cf.driver import install, register_two_drones, running_world

SCENARIO = make_scenario("seed")


def _hover(world: TwoDroneWorld, role: str, position: tuple[float, float, float]) -> None:
    state = np.zeros(13)
    state[:3], state[3] = position, 1.0
    world.drone(role).place(state)


def test_plan_meets_its_boundary_conditions_and_a_linear_one_is_a_line() -> None:
    start = (np.array([0.0, 0.0, 0.5]), np.array([0.1, 0.0, 0.0]), np.array([0.0, 0.2, 0.0]))
    end = (np.array([1.0, -0.5, 0.8]), np.zeros(3), np.zeros(3))
    plan = PolynomialPlan.between(2.0, 3.0, start, end)
    for got, want in zip(plan.evaluate(2.0), start, strict=True):
        np.testing.assert_allclose(got, want, atol=1e-9)
    np.testing.assert_allclose(plan.evaluate(5.0)[0], end[0], atol=1e-9)
    velocity = np.array([0.3, 0.0, 0.0])
    line = PolynomialPlan.between(
        0.0, 2.0, (np.zeros(3), velocity, np.zeros(3)), (2 * velocity, velocity, np.zeros(3))
    )
    for t in (0.3, 1.0, 1.7):
        np.testing.assert_allclose(line.evaluate(t)[0], velocity * t, atol=1e-9)
        np.testing.assert_allclose(line.evaluate(t)[1], velocity, atol=1e-9)


def test_planner_states_follow_the_firmware() -> None:
    planner = Planner()
    planner.tell_state(np.array([0.2, 0.3, 0.0]), np.zeros(3))
    assert planner.goal(0.0) is None and planner.stopped  # IDLE: motors off
    assert planner.takeoff(0.0, 0.5, 2.0) == 0
    assert planner.takeoff(0.1, 0.7, 2.0) == 1  # only from IDLE
    np.testing.assert_allclose(planner.goal(2.0)[0], [0.2, 0.3, 0.5], atol=1e-9)
    assert planner.land(2.0, 0.0, 1.0) == 0 and planner.state == PlannerState.LANDING
    assert planner.goal(2.5) is not None
    assert planner.goal(3.01) is None and planner.state == PlannerState.IDLE  # landed: stop


def test_a_collision_is_physical_and_pushes_the_other_drone() -> None:
    world = TwoDroneWorld(TwoDroneWorldConfig(SCENARIO, downwash=None))
    _hover(world, OBSTACLE, (0.5, 0.5, 0.5))
    state = np.zeros(13)
    state[:3], state[3], state[7] = (0.3, 0.5, 0.5), 1.0, 2.0  # 2 m/s at the obstacle
    world.drone(EGO).place(state)
    world.advance_to(0.1)
    assert world.contact_steps > 0
    assert world.drone(OBSTACLE).true_state()[7] > 0.05  # the obstacle was knocked along +x
    assert world.drone(EGO).true_state()[7] < 1.5  # and the ego slowed


def test_downwash_pushes_the_lower_drone_only() -> None:
    falls = {}
    for downwash in (None, DEFAULT_DOWNWASH):
        world = TwoDroneWorld(TwoDroneWorldConfig(SCENARIO, downwash=downwash))
        _hover(world, OBSTACLE, (0.5, 0.5, 0.8))
        _hover(world, EGO, (0.5, 0.5, 0.6))  # 0.2 m below: near the jet's peak
        world.advance_to(0.2)  # both unpowered: free fall, plus the jet on the ego
        falls[downwash is None] = (
            0.6 - world.drone(EGO).true_state()[2],
            0.8 - world.drone(OBSTACLE).true_state()[2],
        )
    extra_ego = falls[False][0] - falls[True][0]
    expected = 0.5 * DEFAULT_DOWNWASH.force_n((0, 0, 0.6), (0, 0, 0.8)) / 0.031 * 0.2**2
    assert extra_ego == pytest.approx(expected, rel=0.15)
    assert falls[False][1] == pytest.approx(falls[True][1], abs=1e-9)  # none on the upper


def test_obstacle_flies_takeoff_go_to_and_land_through_cflib(tmp_path: Path) -> None:
    install()
    _, obstacle_uri = register_two_drones(TwoDroneWorldConfig(SCENARIO))
    link = CflibLink(obstacle_uri, probe=False, cache_dir=tmp_path / "toc")
    assert isinstance(link, HighLevelCommander)
    with link:
        world = running_world(obstacle_uri)
        drone = world.drone(OBSTACLE)
        link.arm()
        time.sleep(0.3)
        link.takeoff(0.6, 1.5)
        time.sleep(2.0)
        np.testing.assert_allclose(drone.true_state()[:3], [0.5, 0.5, 0.6], atol=0.03)
        link.go_to((0.8, 0.5, 0.6), 1.5, linear=True)
        time.sleep(0.75)
        assert 0.55 < drone.true_state()[0] < 0.75  # on its way, near halfway
        time.sleep(2.25)  # the line stops abruptly: the position loop overshoots, settles
        np.testing.assert_allclose(drone.true_state()[:3], [0.8, 0.5, 0.6], atol=0.05)
        link.land(0.0, 1.5)
        time.sleep(2.0)
        assert drone.true_state()[2] < 0.02 and not drone.motors_running  # landed: stopped
        np.testing.assert_allclose(
            link.latest_estimate().state[:3], drone.true_state()[:3], atol=0.02
        )
        # untouched: on the floor, to within one 2 ms physics step of gravity (g dt^2 =
        # 3.9e-5 m) when the world thread is read between its step and its floor clamp
        assert world.drone(EGO).true_state()[2] == pytest.approx(0.0, abs=1e-4)


def test_a_fed_watchdog_stops_the_drone_when_the_feeds_stop() -> None:
    world = TwoDroneWorld(TwoDroneWorldConfig(SCENARIO))
    drone = world.drone(OBSTACLE)
    drone.fw.receive(0.0, "arm")
    drone.fw.receive(0.0, "watchdog")
    drone.fw.receive(0.0, ("takeoff", 0.5, 1.0))
    world.advance_to(0.9)
    assert drone.motors_running
    world.advance_to(1.1)  # 1 s without a feed: emergency stop, locked
    assert not drone.motors_running and drone.fw.shutdown
