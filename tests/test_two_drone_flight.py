"""A whole two-drone flight through cflib: the ego's CflibLink and the obstacle
drone's, two virtual Crazyflies in one MuJoCo world (real time).

The policy is fed the obstacle as measured: the obstacle drone is pushed off its path
during the policy and what the policy saw follows the drone, not the plan. The
obstacle's faults (its link lost, pushed far off its path) end the ego's policy and
both drones land or stop.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from doubles import GoToPolicy

from cf_overtake.envs.observation import split_observation
from cf_overtake.envs.scenarios import make_scenario
from cf_overtake.hardware.cflib_link import CflibLink
from cf_overtake.hardware.drone_config import DroneConfig
from cf_overtake.hardware.flight import FlightConfig, Outcome, fly
from cf_overtake.hardware.link import ArmingRefusedError, Link, LinkStats, StateEstimate
from cf_overtake.hardware.obstacle_drone import (
    ObstacleConfig,
    ObstacleDrone,
    ObstacleError,
    ObstaclePhase,
)
from cf_overtake.hardware.sim_link import FaultPlan
from cf_overtake.hardware.supervisor import SafetySupervisor, SupervisorConfig
from cf_overtake.hardware.two_drone_world import EGO, OBSTACLE, TwoDroneWorldConfig
from cf_overtake.hardware.virtual_cf.driver import (
    VirtualCrazyflieConfig,
    install,
    register_two_drones,
    running_world,
)
from cf_overtake.params import DEFAULT_FIRMWARE

SCENARIO = make_scenario("seed")
FAST = FlightConfig(settle_s=0.5, policy_timeout_s=8.0, arm_wait_s=0.5)
OBSTACLE_FAST = ObstacleConfig(takeoff_s=1.5, steady_s=0.5)
PUSH_N = (0.012, -0.012, 0.0)
"""Away from the ego's straight path (the start -> target line is along (1, 1, 0.5))."""


_URIS: list[str] = []


def _last_ego_uri() -> str:
    return _URIS[-1]


class PushingPolicy(GoToPolicy):
    """:class:`GoToPolicy` that pushes the obstacle drone at its first call and records
    the obstacle it is shown."""

    def __init__(self, uri: str, push_s: float) -> None:
        super().__init__()
        self.uri, self.push_s = uri, push_s
        self.seen: list[np.ndarray] = []

    def act(self, obs: np.ndarray) -> np.ndarray:
        if not self.seen and self.push_s > 0:
            running_world(self.uri).push(OBSTACLE, PUSH_N, self.push_s)
        self.seen.append(split_observation(obs)["obstacle_pos"].astype(float))
        return super().act(obs)


def _fly(
    tmp_path: Path,
    policy_for,
    obstacle_faults: FaultPlan | None = None,
    world: TwoDroneWorldConfig | None = None,
):
    install()
    obstacle = VirtualCrazyflieConfig(SCENARIO, faults=obstacle_faults or FaultPlan())
    ego_uri, obstacle_uri = register_two_drones(
        world or TwoDroneWorldConfig(SCENARIO), obstacle=obstacle
    )
    links = [
        CflibLink(
            uri,
            probe=False,
            cache_dir=tmp_path / "toc",
            truth=lambda uri=uri, role=role: running_world(uri).drone(role).true_state(),
        )
        for uri, role in ((ego_uri, EGO), (obstacle_uri, OBSTACLE))
    ]
    _URIS.append(ego_uri)
    policy = policy_for(ego_uri)
    with links[0], links[1]:
        drone = ObstacleDrone(
            links[1], SCENARIO, FAST, SafetySupervisor(SupervisorConfig()), OBSTACLE_FAST
        )
        result = fly(links[0], policy, SCENARIO, FAST, obstacle=drone)
    return result, policy, running_world(ego_uri)


@pytest.mark.slow
def test_pushed_obstacle_drone_is_what_the_policy_sees_and_both_land(tmp_path: Path) -> None:
    result, policy, world = _fly(tmp_path, lambda uri: PushingPolicy(uri, push_s=1.5))
    assert result.outcome == Outcome.LANDED and result.reached_target, result.reason
    assert result.obstacle_outcome == "landed"
    c = result.log.arrays()
    policy_rows = np.flatnonzero(c["phase"] == "policy")
    seen = np.stack([c[f"obstacle_{a}"] for a in "xyz"], axis=1)[policy_rows]
    true = np.stack([c[f"obstacle_true_{a}"] for a in "xyz"], axis=1)[policy_rows]
    planned = np.stack([c[f"obstacle_planned_{a}"] for a in "xyz"], axis=1)[policy_rows]
    off_plan = np.linalg.norm(true - planned, axis=1)
    assert off_plan.max() > 0.08  # pushed off its (static) path ...
    assert np.abs(seen - true).max() < 0.03  # ... and the log's "seen" is the drone
    # What the policy itself was given follows the drone, not the plan:
    shown = np.array(policy.seen)
    k = int(np.argmax(off_plan))
    nearest = np.argmin(np.linalg.norm(shown - seen[k], axis=1))
    assert np.linalg.norm(shown[nearest] - planned[k]) > 0.06
    assert np.linalg.norm(shown[nearest] - true[k]) < 0.03
    assert result.min_true_separation_m >= 0.138  # the keep-out, from the two true states
    assert world.contact_steps == 0
    for role in (EGO, OBSTACLE):
        drone = world.drone(role)
        assert drone.true_state()[2] < 0.02 and not drone.motors_running


@pytest.mark.slow
def test_obstacle_link_lost_ends_the_policy_and_its_watchdog_stops_it(tmp_path: Path) -> None:
    # The obstacle's link drops (world time) while the ego's policy flies.
    result, _, world = _fly(
        tmp_path, lambda uri: PushingPolicy(uri, push_s=0.0), FaultPlan(link_drop_at_s=9.0)
    )
    assert result.outcome == Outcome.LANDED, result.reason
    # Seen first as its estimate going stale (0.3 s) or as cflib's link lost:
    assert (
        result.reason.startswith("obstacle drone:")
        and "ms" in result.reason
        or ("connection lost" in result.reason)
    )
    assert result.obstacle_outcome == "stopped"
    world.advance_to(world.t)  # nothing reaches the obstacle any more: its watchdog did
    obstacle = world.drone(OBSTACLE)
    assert obstacle.fw.shutdown and not obstacle.motors_running


def test_a_locked_obstacle_drone_refuses_the_flight_before_anything_arms(tmp_path: Path) -> None:
    world = TwoDroneWorldConfig(SCENARIO, obstacle=DroneConfig(supervisor_locked=True))
    with pytest.raises(ArmingRefusedError, match="obstacle drone: refusing to fly.*locked"):
        _fly(tmp_path, lambda uri: PushingPolicy(uri, push_s=0.0), world=world)
    live = running_world(_last_ego_uri())
    for role in (EGO, OBSTACLE):
        assert not live.drone(role).fw.armed


def test_an_obstacle_drone_elsewhere_is_refused_as_another_world_frame(tmp_path: Path) -> None:
    world = TwoDroneWorldConfig(SCENARIO, obstacle=DroneConfig(start_offset_m=(0.8, 0.0)))
    with pytest.raises(ObstacleError, match="same world frame"):
        _fly(tmp_path, lambda uri: PushingPolicy(uri, push_s=0.0), world=world)


class FakeObstacleLink(Link):
    """An obstacle drone's link that records the high-level commands (no simulation)."""

    def __init__(self, position: tuple[float, float, float]) -> None:
        state = np.zeros(13)
        state[:3], state[3] = position, 1.0
        self.estimate = StateEstimate(state, 0.0, (1,))
        self.sent: list[tuple] = []
        self.t = 0.0

    def open(self) -> None: ...
    def close(self) -> None: ...
    def now(self) -> float:
        return self.t

    def sleep_until(self, t_s: float) -> None:
        self.t = max(self.t, t_s)

    def latest_estimate(self) -> StateEstimate:
        return self.estimate

    def battery_voltage(self) -> float:
        return 3.9

    def supervisor_state(self) -> None:
        return None

    def arm(self) -> None: ...
    def send_setpoint(self, setpoint) -> None: ...
    def send_stop(self) -> None:
        self.sent.append(("stop",))

    @property
    def link_lost(self) -> bool:
        return False

    def stats(self) -> LinkStats:
        return LinkStats()

    def takeoff(self, height_m: float, duration_s: float) -> None:
        self.sent.append(("takeoff", height_m))

    def go_to(self, position_m, duration_s: float, linear: bool) -> None:
        self.sent.append(("go_to", tuple(position_m), linear))

    def land(self, height_m: float, duration_s: float) -> None:
        self.sent.append(("land", height_m))

    def stop_high_level(self) -> None:
        self.sent.append(("hl_stop",))

    def feed_watchdog(self) -> None: ...


def _flying_obstacle(
    position: tuple[float, float, float],
) -> tuple[ObstacleDrone, FakeObstacleLink]:
    link = FakeObstacleLink(position)
    drone = ObstacleDrone(link, SCENARIO, FAST, SafetySupervisor(SupervisorConfig()))
    drone.phase = ObstaclePhase.PATH
    return drone, link


def test_a_close_obstacle_holds_until_the_ego_is_down_a_far_one_lands_at_once() -> None:
    close, close_link = _flying_obstacle((0.5, 0.5, 0.5))
    close.on_ego_landing(0.0, np.array([0.7, 0.5, 0.5]))  # 0.2 m: the ego first
    assert close.phase == ObstaclePhase.HOLD_FOR_EGO
    assert close_link.sent == [("go_to", (0.5, 0.5, 0.5), False)]  # hold where it is
    far, far_link = _flying_obstacle((0.5, 0.5, 0.5))
    far.on_ego_landing(0.0, np.array([1.5, 0.5, 0.5]))  # 1 m: both at once
    assert far.phase == ObstaclePhase.LANDING and far_link.sent[0][0] == "land"


def test_the_ego_lands_out_of_the_obstacle_drones_column() -> None:
    drone, _ = _flying_obstacle((0.5, 0.5, 0.5))
    spot = drone.landing_spot(np.array([0.6, 0.5, 0.8]))  # 0.1 m beside, above it
    np.testing.assert_allclose(spot, [0.5 + drone.config.clear_column_m, 0.5, 0.8])
    elsewhere = np.array([1.2, 0.5, 0.8])
    np.testing.assert_allclose(drone.landing_spot(elsewhere), elsewhere)  # clear already


def test_an_ego_whose_link_is_lost_is_not_waited_for_in_the_column_of_its_way_down() -> None:
    drone, link = _flying_obstacle((0.5, 0.5, 0.5))
    ego = np.zeros(13)
    ego[:3], ego[3], ego[7:9] = (0.3, 0.3, 0.65), 1.0, (0.15, 0.15)  # coming over it
    a, b = drone.ego_fall_way(ego)
    assert np.linalg.norm(b - a) > 0.4  # 2 s of its watchdog and the fall, at 0.21 m/s
    drone.finish("link_lost", ego)
    kind, goal, linear = link.sent[0]
    assert kind == "go_to" and not linear and goal[2] == 0.5  # sideways, at its height
    way = b - a
    s = np.clip((np.array(goal[:2]) - a) @ way / (way @ way), 0.0, 1.0)
    clearance = np.linalg.norm(np.array(goal[:2]) - (a + s * way))
    assert clearance >= drone.config.clear_column_m - 1e-9
    assert link.sent[1][0] == "land"  # then down, there
    assert link.t >= DEFAULT_FIRMWARE.watchdog_lock_s  # after the ego's watchdog


def test_without_an_obstacle_drone_the_policy_sees_the_planned_path_as_before() -> None:
    from cf_overtake.hardware.sim_link import SimLink, SimLinkConfig

    scenario = make_scenario("overtake")
    config = replace(FAST, threaded_policy=False)
    with SimLink(scenario, SimLinkConfig(realtime=False)) as link:
        result = fly(link, GoToPolicy(), scenario, config)
    c = result.log.arrays()
    policy = np.flatnonzero(c["phase"] == "policy")
    t_policy = c["t_s"][policy] - c["t_s"][policy[0]]
    planned = np.array([scenario.obstacle_state(t)[0] for t in t_policy])
    seen = np.stack([c[f"obstacle_{a}"] for a in "xyz"], axis=1)[policy]
    np.testing.assert_allclose(seen, planned, atol=1e-9)
    assert not c["obstacle_measured"].any() and np.all(c["obstacle_tracking_error_m"] == 0.0)
    assert result.obstacle_outcome == "" and np.isnan(result.min_true_separation_m)


def test_the_ego_lands_clear_of_where_a_moving_obstacle_may_come_down() -> None:
    drone, link = _flying_obstacle((0.5, 0.5, 0.5))
    state = link.estimate.state.copy()
    state[7] = 0.2  # moving along +x at 0.2 m/s: 0.3 m in the 1.5 s ahead
    link.estimate = StateEstimate(state, 0.0, (2,))
    ego = np.array([0.75, 0.6, 0.8])  # clear of it now (0.27 m), not of its way
    spot = drone.landing_spot(ego)
    way_end = np.array([0.5 + 0.2 * drone.config.drift_horizon_s, 0.5])
    nearest = np.array([min(max(spot[0], 0.5), way_end[0]), 0.5])
    assert np.linalg.norm(spot[:2] - nearest) >= drone.config.clear_column_m - 1e-9
    np.testing.assert_allclose(spot[:2], [0.75, 0.5 + drone.config.clear_column_m])


# --------------------------------------------------------------------------- aborts, end to end
# ``fly.py --sim --sim-obstacle-drone`` in process (``app.main``): a real SIGINT mid-flight,
# and the ego's own link dropped mid-flight; both drones must end on the floor, motors off.


@pytest.fixture
def default_ctrl_c():
    """Ctrl-C raises KeyboardInterrupt, as in a user's script, whatever the test runner's
    process had set (a pytest-xdist worker may run with SIGINT ignored); restored after."""
    import signal

    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


class MidFlight(GoToPolicy):
    """:class:`GoToPolicy` that runs ``strike()`` once, at its ``after_ticks``-th call
    (the policy's own thread), and remembers when (world time, s)."""

    def __init__(self, strike, after_ticks: int) -> None:
        super().__init__()
        self.strike, self.after_ticks = strike, after_ticks
        self.calls = 0
        self.struck_at_s: float | None = None

    def act(self, obs: np.ndarray) -> np.ndarray:
        self.calls += 1
        if self.calls == self.after_ticks:
            world = running_world(_URIS[-1])
            self.struck_at_s = world.t if world is not None else None
            self.strike()
        return super().act(obs)


def _fly_app(tmp_path: Path, policy_for) -> tuple[int, dict, MidFlight, str]:
    """``app.main`` on ``--sim --sim-obstacle-drone --scenario seed``, the policy made by
    ``policy_for(ego_uri)``: (exit code, JSON summary, the policy, the ego's URI)."""
    import json
    from unittest.mock import patch

    from cf_overtake.hardware import app, fly_links
    from cf_overtake.hardware.fly_args import FlyArgs

    made: dict[str, object] = {}
    real_pair = fly_links.virtual_pair

    def virtual_pair(*args, **kwargs):
        ego_link, obstacle_link, ego_uri = real_pair(*args, **kwargs)
        _URIS.append(ego_uri)
        made["policy"] = policy_for(ego_uri)
        return ego_link, obstacle_link, ego_uri

    summary_path = tmp_path / "summary.json"
    args = FlyArgs(
        sim=True,
        sim_obstacle_drone=True,
        scenario="seed",
        live=False,
        figures=False,
        out_dir=str(tmp_path / "out"),
        json_path=str(summary_path),
    )
    with (
        patch.object(fly_links, "virtual_pair", side_effect=virtual_pair),
        patch.object(app, "_load_policy", side_effect=lambda *a, **k: made["policy"]),
    ):
        code = app.main(args)
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    return code, summary, made["policy"], _URIS[-1]


def _history(uri: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A virtual Crazyflie's recorded (t s, true position m, motors on)."""
    from cf_overtake.hardware.virtual_cf.driver import running_firmware

    firmware = running_firmware(uri)
    assert firmware is not None
    t, states, motors = zip(*firmware.history, strict=True)
    return np.array(t), np.array(states)[:, :3], np.array(motors)


def _assert_both_down_the_ego_first(ego_uri: str, struck_at_s: float) -> None:
    world = running_world(ego_uri)
    for role in (EGO, OBSTACLE):
        drone = world.drone(role)
        assert drone.true_state()[2] < 0.03 and not drone.motors_running, role
    assert world.contact_steps == 0
    t_ego, ego, _ = _history(ego_uri)
    t_obs, obstacle, _ = _history(ego_uri.replace("-ego", "-obstacle"))
    at = np.searchsorted(t_ego, struck_at_s)
    apart = float(np.linalg.norm(ego[at] - obstacle[min(at, len(obstacle) - 1)]))
    assert apart < ObstacleConfig().close_m  # close when struck: the ego goes down first
    after = t_ego >= struck_at_s
    ego_down_s = t_ego[after][np.argmax(ego[after, 2] < 0.05)]
    hover_z = obstacle[np.searchsorted(t_obs, struck_at_s), 2]
    until = t_obs <= ego_down_s
    assert np.all(obstacle[until & (t_obs >= struck_at_s), 2] > hover_z - 0.05)  # held


@pytest.mark.slow
@pytest.mark.usefixtures("default_ctrl_c")
def test_ctrl_c_mid_flight_lands_both_the_ego_first_and_exits_130(tmp_path: Path) -> None:
    import os
    import signal

    code, summary, policy, ego_uri = _fly_app(
        tmp_path, lambda uri: MidFlight(lambda: os.kill(os.getpid(), signal.SIGINT), 60)
    )
    assert code == 130
    assert summary["interrupted"] and summary["outcome"] == "landed", summary["reason"]
    assert summary["obstacle_outcome"] == "landed"
    _assert_both_down_the_ego_first(ego_uri, policy.struck_at_s)


@pytest.mark.slow
def test_the_egos_link_lost_mid_flight_lands_both_the_ego_first_and_exits_1(
    tmp_path: Path,
) -> None:
    from cf_overtake.hardware.virtual_cf.driver import drop_link

    code, summary, policy, ego_uri = _fly_app(
        tmp_path, lambda uri: MidFlight(lambda: drop_link(uri), 60)
    )
    assert code == 1
    assert summary["outcome"] == "link_lost" and not summary["reached_target"]
    assert summary["obstacle_outcome"] == "landed"
    _assert_both_down_the_ego_first(ego_uri, policy.struck_at_s)


def _abort_figures(kind: str) -> str:
    """One end-to-end abort flight (``ctrl_c`` or ``link_lost``), in figures."""
    import os
    import signal
    import tempfile

    from cf_overtake.hardware.virtual_cf.driver import drop_link

    signal.signal(signal.SIGINT, signal.default_int_handler)

    def strike(uri: str):
        if kind == "ctrl_c":
            return lambda: os.kill(os.getpid(), signal.SIGINT)
        return lambda: drop_link(uri)

    code, summary, policy, ego_uri = _fly_app(
        Path(tempfile.mkdtemp()), lambda uri: MidFlight(strike(uri), 60)
    )
    t_ego, ego, _ = _history(ego_uri)
    t_obs, obstacle, _ = _history(ego_uri.replace("-ego", "-obstacle"))
    struck = policy.struck_at_s
    k, n = int(np.searchsorted(t_ego, struck)), min(len(ego), len(obstacle))

    def down_s(t: np.ndarray, p: np.ndarray) -> float:
        after = t >= struck
        return float(t[after][np.argmax(p[after, 2] < 0.05)] - struck)

    closest = np.linalg.norm(ego[k:n] - obstacle[k:n], axis=1).min()
    return (
        f"{kind}: exit {code}; ego {summary['outcome']}, obstacle {summary['obstacle_outcome']}; "
        f"{np.linalg.norm(ego[k] - obstacle[k]):.2f} m apart when struck; on the floor "
        f"{down_s(t_ego, ego):.2f} s (ego) and {down_s(t_obs, obstacle):.2f} s (obstacle) "
        f"after; closest after {closest:.3f} m; contacts {running_world(ego_uri).contact_steps}; "
        f"ego down at {np.round(ego[-1, :2], 2)}, obstacle at {np.round(obstacle[-1, :2], 2)}"
    )


if __name__ == "__main__":  # the figures of docs/two_drones.md §8
    import sys

    print(_abort_figures(sys.argv[1]))
