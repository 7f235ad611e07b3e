"""The scenario families drawn anywhere in the flight box: geometry, names, and the expert."""

from __future__ import annotations

import numpy as np
import pytest

from cf_overtake.envs.scenarios import (
    CLEARANCE_M,
    FAMILY_NAMES,
    FLIGHT_BOX_M,
    SCENARIO_NAMES,
    _segment_distance,
    make_scenario,
)

LOW, HIGH = np.array(FLIGHT_BOX_M).T


def _path(s) -> tuple[np.ndarray, np.ndarray]:  # noqa: ANN001
    return np.asarray(s.obstacle_start_m), np.asarray(s.obstacle_end_m)


@pytest.mark.parametrize("name", [*FAMILY_NAMES, "mixed"])
def test_family_keeps_the_obstacle_path_in_the_box_and_clear_of_start_and_target(
    name: str,
) -> None:
    rng = np.random.default_rng(11)
    for _ in range(300):
        s = make_scenario(name, rng)
        a, b = _path(s)
        start, target = np.asarray(s.start_m), np.asarray(s.target_m)
        for p in (start, target, a, b):
            assert np.all(p >= LOW - 1e-12) and np.all(p <= HIGH + 1e-12), (name, p)
        assert _segment_distance(start, a, b) >= CLEARANCE_M - 1e-9
        assert _segment_distance(target, a, b) >= CLEARANCE_M - 1e-9
        assert 0.8 - 1e-9 <= np.linalg.norm(target - start) <= 1.6 + 1e-9 or (
            s.name == "report_moved"
        )


@pytest.mark.parametrize("name", ["blocking", "overtake_any", "head_on", "crossing_any"])
def test_family_puts_the_obstacle_in_the_way(name: str) -> None:
    """The obstacle's path comes within a few cm of the straight start-target segment."""
    rng = np.random.default_rng(5)
    for _ in range(100):
        s = make_scenario(name, rng)
        start, target = np.asarray(s.start_m), np.asarray(s.target_m)
        a, b = _path(s)
        # sample the obstacle's path and measure its distance to the ego's straight path
        gap = min(_segment_distance(a + f * (b - a), start, target) for f in np.linspace(0, 1, 50))
        assert gap < 0.06, (name, gap)


def test_families_cover_all_directions_and_heights() -> None:
    rng = np.random.default_rng(2)
    scenarios = [make_scenario("mixed", rng) for _ in range(400)]
    d = np.array([np.subtract(s.target_m, s.start_m) for s in scenarios])
    heading = np.degrees(np.arctan2(d[:, 1], d[:, 0]))
    assert np.histogram(heading, bins=8, range=(-180, 180))[0].min() > 20
    assert np.ptp([s.start_m[2] for s in scenarios]) > 0.9
    assert {s.name for s in scenarios} == set(FAMILY_NAMES)


def test_report_moved_is_the_report_geometry_turned_and_moved() -> None:
    rng = np.random.default_rng(0)
    bases = {n: make_scenario(n) for n in ("seed", "overtake", "crossing")}
    for _ in range(50):
        s = make_scenario("report_moved", rng)
        rel = np.subtract(s.target_m, s.start_m)
        rel_o = np.subtract(s.obstacle_start_m, s.start_m)
        matches = [
            b
            for b in bases.values()
            if np.isclose(np.linalg.norm(rel), np.linalg.norm(np.subtract(b.target_m, b.start_m)))
            and np.isclose(rel[2], b.target_m[2] - b.start_m[2])
            and np.isclose(
                np.linalg.norm(rel_o), np.linalg.norm(np.subtract(b.obstacle_start_m, b.start_m))
            )
            and np.isclose(s.obstacle_duration_s, b.obstacle_duration_s)
        ]
        assert matches


def test_same_seed_same_scenario_and_names_kept() -> None:
    a = make_scenario("mixed", np.random.default_rng(7))
    b = make_scenario("mixed", np.random.default_rng(7))
    assert a == b
    for name in ("seed", "overtake", "crossing", "random"):
        assert name in SCENARIO_NAMES
        make_scenario(name, np.random.default_rng(0))


def test_unknown_scenario_lists_every_name() -> None:
    with pytest.raises(ValueError, match="head_on") as err:
        make_scenario("head-on")
    for name in SCENARIO_NAMES:
        assert name in str(err.value)


@pytest.mark.slow
@pytest.mark.parametrize("name", FAMILY_NAMES)
def test_expert_flies_one_of_each_family_to_the_target(name: str) -> None:
    from cf_overtake.evaluate import EvalConfig, evaluate

    result = evaluate(
        EvalConfig("mpc", name, episodes=1, seed=123, workers=1,
                   env_options={"action_delay_steps": 1}),
        progress=False,
    )  # fmt: skip
    assert result["success_rate"] == 1.0 and result["collision_rate"] == 0.0
    assert result["min_separation_m"]["min"] > 0.138
