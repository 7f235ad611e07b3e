"""The student monitor of the safety filter: hands the step to the expert when the student
is out of its training distribution or makes no progress, counted by reason."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import cf_overtake  # noqa: F401  (registers the env)
from cf_overtake.envs.actions import AttitudeCommand, attitude_to_action, rpm_to_action
from cf_overtake.envs.observation import OBS_SIZE, OBS_VEL
from cf_overtake.evaluate import EpisodeResult, aggregate, run_episode
from cf_overtake.policies import PolicyDiagnostics, load_policy
from cf_overtake.policies.agents import agents_dir
from cf_overtake.policies.monitor import (
    REASONS,
    FeatureStats,
    MonitorConfig,
    Reason,
    StudentMonitor,
    feature_stats_for,
    monitor_config,
)
from cf_overtake.policies.mpc_policy import MPCPolicy
from cf_overtake.policies.safety_filter import SafetyFilter
from cf_overtake.policies.student import StudentNetwork, StudentPolicy

ENV = {"scenario": "seed", "action_delay_steps": 1}
DT = 0.02


def _hover_student(params) -> StudentPolicy:  # noqa: ANN001
    """A 'student' that always sends the hover rotor speeds: it never leaves the start."""
    hover = rpm_to_action(np.full(4, params.hover_rpm), params).astype(np.float32)
    weights = (np.zeros((4, OBS_SIZE), np.float32),)
    return StudentPolicy(StudentNetwork(weights, (hover,)))


@pytest.fixture(scope="module")
def expert() -> MPCPolicy:
    policy = load_policy("mpc", ENV)
    assert isinstance(policy, MPCPolicy)
    return policy


@pytest.fixture(scope="module")
def shipped_stats() -> FeatureStats:
    return FeatureStats.from_student_zip(agents_dir() / "student.zip")


def _observations(scenario: str, seeds: range) -> list[np.ndarray]:
    env = gym.make("CfOvertake-v0", scenario=scenario, action_delay_steps=1)
    out = [env.reset(seed=s)[0] for s in seeds]
    env.close()
    return out


# ---------------------------------------------------------------- no progress
def test_no_progress_hands_a_hovering_student_to_the_expert_which_reaches_the_target(
    expert: MPCPolicy,
) -> None:
    config = MonitorConfig(progress_window_s=1.5, progress_hold_s=8.0)
    filtered = SafetyFilter(_hover_student(expert.env.params), expert, monitor=config)
    env = gym.make("CfOvertake-v0", max_episode_steps=500, **ENV)
    result = run_episode(env, filtered, seed=0)
    env.close()
    assert result.success and not result.collision
    by_reason = filtered.interventions_by_reason
    assert by_reason["no_progress"] > 0 and by_reason["ood"] == 0
    assert filtered.monitor is not None and filtered.monitor.no_progress_triggers == 1
    # the student flew the first 1.5 s (the window) untouched
    assert result.statuses["ok"] >= int(1.5 / DT)
    # counted once per handed step, by reason, and the evaluator sees the same counts
    assert filtered.interventions == sum(by_reason.values()) == result.interventions
    assert result.interventions_by_reason == {k: v for k, v in by_reason.items() if v}


def test_without_the_monitor_the_hovering_student_is_never_helped(expert: MPCPolicy) -> None:
    filtered = SafetyFilter(_hover_student(expert.env.params), expert, monitor=None)
    env = gym.make("CfOvertake-v0", max_episode_steps=150, **ENV)
    result = run_episode(env, filtered, seed=0)
    env.close()
    assert not result.success and result.interventions == 0
    assert filtered.diagnostics.extra["monitor"] is False


def test_no_progress_window_hold_and_growth_on_distances() -> None:
    """Fed distances only: the trigger fires W after the last approach, the expert holds
    for the hold (then twice as long), and a steady approach never triggers."""
    config = MonitorConfig(progress_window_s=0.5, progress_min_m=0.05, progress_hold_s=0.2,
                           progress_radius_m=0.08, settle_window_s=math.inf)  # fmt: skip
    monitor = StudentMonitor(config, None, DT)
    obs = np.zeros(OBS_SIZE, np.float32)
    obs[6] = 1.0
    obs[3] = 0.5  # 0.5 m from the target, not moving
    reasons = [monitor.update(obs) for _ in range(85)]
    first = reasons.index(Reason.NO_PROGRESS)
    assert first == 25  # 0.5 s window
    assert reasons[first : first + 10] == [Reason.NO_PROGRESS] * 10  # 0.2 s hold
    assert reasons[first + 10 : first + 35] == [None] * 25  # the window restarts
    assert reasons[first + 35 : first + 55] == [Reason.NO_PROGRESS] * 20  # hold doubled
    monitor.reset()
    approach = []
    for k in range(200):  # 0.2 m/s: 10 cm per window of 0.5 s
        obs[3] = 1.5 - 0.2 * k * DT
        approach.append(monitor.update(obs))
    assert Reason.NO_PROGRESS not in approach


def test_settle_window_hands_over_a_drone_that_never_settles_at_the_target() -> None:
    config = MonitorConfig(settle_window_s=1.0, progress_hold_s=0.1)
    monitor = StudentMonitor(config, None, DT)
    obs = np.zeros(OBS_SIZE, np.float32)
    obs[6] = 1.0
    reasons = []
    for k in range(80):
        obs[3] = 0.02 * math.sin(k)  # within 2 cm of the target, never still
        reasons.append(monitor.update(obs))
    assert reasons.index(Reason.NO_PROGRESS) == 50


# ---------------------------------------------------------------- out of distribution
def test_shipped_student_stats_are_found_from_its_network(shipped_stats: FeatureStats) -> None:
    student = load_policy("nn", {"scenario": "mixed", "action_delay_steps": 1})
    found = feature_stats_for(student)
    assert found is not None and found.features == "canonical"
    np.testing.assert_allclose(found.std, shipped_stats.std)
    assert feature_stats_for(_hover_student(cf_overtake.params.DEFAULT_PARAMS)) is None


def test_ood_fires_on_far_features_and_not_on_typical_ones(shipped_stats: FeatureStats) -> None:
    config = MonitorConfig()
    monitor = StudentMonitor(config, shipped_stats, DT)
    typical = _observations("seed", range(3)) + _observations("overtake", range(3))
    for obs in typical:
        monitor.reset()
        assert monitor.update(obs) is None
        assert monitor.scores["ood_rms_z"] < config.ood_rms_z
    monitor.reset()
    far = typical[0].copy()
    far[OBS_VEL] = (3.0, -3.0, 2.0)  # m/s, body frame: far beyond the training flights
    far[13:16] = (25.0, -25.0, 10.0)  # rad/s
    assert monitor.update(far) is Reason.OOD
    assert monitor.scores["ood_rms_z"] > config.ood_rms_z
    hold = int(round(config.ood_hold_s / DT))
    after = [monitor.update(typical[0]) for _ in range(hold + 2)]
    assert after[: hold - 1] == [Reason.OOD] * (hold - 1) and after[-1] is None
    # one feature alone beyond ood_max_z
    one = typical[0].copy()
    one[5] = 3.9  # target 3.9 m above (m): |z| of that feature ~22
    strict = StudentMonitor(MonitorConfig(ood_max_z=10.0, ood_rms_z=math.inf), shipped_stats, DT)
    assert strict.update(one) is Reason.OOD and strict.scores["ood_feature"] == 2


def test_nan_features_or_distance_go_to_the_expert(shipped_stats: FeatureStats) -> None:
    obs = _observations("seed", range(1))[0]
    for stats in (shipped_stats, None):
        for index in (3, 10, 24):  # target (the distance), velocity, previous action
            monitor = StudentMonitor(MonitorConfig(), stats, DT)
            bad = obs.copy()
            bad[index] = np.nan
            assert monitor.update(bad) is Reason.OOD


class _NanTolerantExpert:
    """A stand-in expert that hovers whatever it is given (the real MPC refuses NaN)."""

    def __init__(self, env: object) -> None:
        self.env = env
        self.disturbance_mps2 = np.zeros(3)
        self._action = rpm_to_action(np.full(4, env.params.hover_rpm), env.params)
        self.diagnostics = PolicyDiagnostics(compute_ms=0.0)

    def reset(self) -> None:
        pass

    def act(self, obs: np.ndarray) -> np.ndarray:
        return self._action.astype(np.float32)

    def record_applied(self, action: np.ndarray) -> None:
        pass


class _MustNotAct:
    network = None

    def reset(self) -> None:
        pass

    def act(self, obs: np.ndarray) -> np.ndarray:
        raise AssertionError("the student was asked to act on a NaN observation")

    @property
    def diagnostics(self) -> PolicyDiagnostics:
        return PolicyDiagnostics()


def test_filter_with_a_nan_observation_flies_the_expert(expert: MPCPolicy) -> None:
    stand_in = _NanTolerantExpert(expert.env)
    filtered = SafetyFilter(_MustNotAct(), stand_in, rollout="hold")
    obs = _observations("seed", range(1))[0]
    obs[12] = np.nan
    action = filtered.act(obs)
    np.testing.assert_array_equal(action, stand_in.act(obs))
    extra = filtered.diagnostics.extra
    assert filtered.diagnostics.status == "filtered" and extra["intervention_reason"] == "ood"
    assert extra["interventions_by_reason"] == {"safety": 0, "ood": 1, "no_progress": 0}


# ---------------------------------------------------------------- reporting
def _result(scenario: str, steps: int, by_reason: dict[str, int]) -> EpisodeResult:
    return EpisodeResult(
        seed=0, success=True, collision=False, crashed=False, steps=steps,
        time_to_target_s=1.0, min_separation_m=1.0, control_effort_krpm2=0.0,
        compute_ms=[0.1], statuses={"ok": steps}, scenario=scenario,
        interventions=sum(by_reason.values()), interventions_by_reason=by_reason,
    )  # fmt: skip


def test_intervention_rate_by_reason_overall_and_per_scenario() -> None:
    results = [
        _result("blocking", 100, {"safety": 2, "no_progress": 8}),
        _result("head_on", 100, {"ood": 4}),
    ]
    metrics = aggregate(results, budget_ms=20.0)
    assert metrics["intervention_rate"] == pytest.approx(0.07)
    assert metrics["intervention_rate_by_reason"] == pytest.approx(
        {"safety": 0.01, "no_progress": 0.04, "ood": 0.02}
    )
    assert metrics["by_scenario"]["blocking"]["intervention_rate_by_reason"] == pytest.approx(
        {"safety": 0.02, "no_progress": 0.08}
    )
    assert results[0].summary()["interventions_by_reason"] == {"safety": 2, "no_progress": 8}
    assert set(REASONS) == {"safety", "ood", "no_progress"}
    # robustness.py's row per condition carries the split too
    from cf_overtake.robustness import summary_row

    row = summary_row(metrics)
    assert row["intervention_rate_by_reason"] == metrics["intervention_rate_by_reason"]


# ---------------------------------------------------------------- settings
@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("ood_rms_z", math.nan),
        ("ood_rms_z", -1.0),
        ("ood_max_z", 0.0),
        ("ood_hold_s", -0.1),
        ("ood_hold_s", math.inf),
        ("progress_window_s", math.nan),
        ("progress_window_s", 0.0),
        ("progress_min_m", -0.05),
        ("progress_radius_m", math.nan),
        ("settle_window_s", -1.0),
        ("progress_hold_s", -1.0),
        ("progress_hold_growth", 0.5),
        ("progress_hold_growth", math.nan),
        ("progress_window_s", "1.5"),
        ("progress_window_s", True),
    ],
)
def test_bad_settings_raise_naming_the_field(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=field):
        MonitorConfig(**{field: value})


def test_monitor_settings_from_a_dict_and_refusals(expert: MPCPolicy) -> None:
    assert monitor_config({"progress_window_s": 2.0}) == MonitorConfig(progress_window_s=2.0)
    assert monitor_config(None) is None and monitor_config(False) is None
    assert monitor_config(True) == MonitorConfig()
    with pytest.raises(ValueError, match="unknown monitor setting"):
        monitor_config({"window": 2.0})
    with pytest.raises(ValueError, match="ood_rms_z"):
        SafetyFilter(_hover_student(expert.env.params), expert, monitor={"ood_rms_z": -1})
    off = MonitorConfig(ood_rms_z=math.inf, ood_max_z=math.inf, progress_window_s=math.inf)
    assert not off.ood_enabled and not off.progress_enabled


# ---------------------------------------------------------------- attitude mode
ATT_ENV = {**ENV, "control": "attitude"}


def _attitude_hover_student(params) -> StudentPolicy:  # noqa: ANN001
    """An attitude 'student' that always asks for level hover: it never leaves the start."""
    command = AttitudeCommand(0.0, 0.0, 0.0, params.mass_kg * params.gravity_mps2)
    weights = (np.zeros((4, OBS_SIZE), np.float32),)
    network = StudentNetwork(weights, (attitude_to_action(command, params),))
    return StudentPolicy(network, "attitude", plan_steps=0)


@pytest.fixture(scope="module")
def attitude_expert() -> MPCPolicy:
    policy = load_policy("mpc", ATT_ENV)
    assert isinstance(policy, MPCPolicy)
    return policy


@pytest.fixture(scope="module")
def attitude_student() -> StudentPolicy:
    student = load_policy("nn", ATT_ENV)
    assert isinstance(student, StudentPolicy) and student.network.history_steps == 6
    return student


def _attitude_observations(scenario: str, seeds: range) -> list[np.ndarray]:
    env = gym.make("CfOvertake-v0", scenario=scenario, action_delay_steps=1, control="attitude")
    out = [env.reset(seed=s)[0] for s in seeds]
    env.close()
    return out


def test_no_progress_hands_a_hovering_attitude_student_to_the_expert(
    attitude_expert: MPCPolicy,
) -> None:
    config = MonitorConfig(progress_window_s=1.5, progress_hold_s=8.0)
    student = _attitude_hover_student(attitude_expert.env.params)
    filtered = SafetyFilter(student, attitude_expert, monitor=config)
    env = gym.make("CfOvertake-v0", max_episode_steps=500, **ATT_ENV)
    result = run_episode(env, filtered, seed=0)
    env.close()
    assert result.success and not result.collision
    by_reason = filtered.interventions_by_reason
    assert by_reason["no_progress"] > 0 and by_reason["ood"] == 0
    assert result.statuses["ok"] >= int(1.5 / DT)
    assert filtered.interventions == sum(by_reason.values()) == result.interventions


def test_attitude_student_stats_with_history_are_found_and_flag_far_features(
    attitude_student: StudentPolicy,
) -> None:
    """The shipped attitude student remembers 6 steps; its monitor reads the normaliser
    of its features now (30 canonical ones), found from its network."""
    stats = feature_stats_for(attitude_student)
    assert stats is not None and stats.features == "canonical" and stats.mean.shape == (30,)
    from_zip = FeatureStats.from_student_zip(agents_dir() / "student_attitude.zip")
    np.testing.assert_allclose(stats.std, from_zip.std)
    config = MonitorConfig()
    monitor = StudentMonitor(config, stats, DT)
    typical = _attitude_observations("mixed", range(800, 806))
    for obs in typical:
        monitor.reset()
        assert monitor.update(obs) is None
    far = typical[0].copy()
    far[OBS_VEL] = (3.0, -3.0, 2.0)  # m/s, body frame
    far[13:16] = (25.0, -25.0, 10.0)  # rad/s
    monitor.reset()
    assert monitor.update(far) is Reason.OOD


def test_history_student_remembers_the_steps_the_expert_flew(
    attitude_expert: MPCPolicy, attitude_student: StudentPolicy
) -> None:
    """The monitor hands every step to the expert (a z threshold no step passes); the
    student still sees every observation, so once back it acts as a student that flew
    them all."""
    always = MonitorConfig(ood_rms_z=1e-9, progress_window_s=math.inf)
    filtered = SafetyFilter(attitude_student, attitude_expert, monitor=always)
    env = gym.make("CfOvertake-v0", **{**ATT_ENV, "scenario": "overtake"})
    obs, _ = env.reset(seed=3)
    filtered.reset()
    seen = []
    for _ in range(12):
        seen.append(obs)
        obs, *_ = env.step(filtered.act(obs))
        assert filtered.diagnostics.extra["intervention_reason"] == "ood"
    env.close()
    fresh = load_policy("nn", ATT_ENV)
    fresh.reset()
    for o in seen:
        fresh.act(o)
    np.testing.assert_array_equal(filtered.student.act(obs), fresh.act(obs))


def test_attitude_filter_with_a_nan_observation_flies_the_expert() -> None:
    from cf_overtake.policies.mpc_policy import EnvSpec

    stand_in = _NanTolerantExpert(EnvSpec(control="attitude", action_delay_steps=1))
    filtered = SafetyFilter(_MustNotAct(), stand_in, rollout="hold")
    obs = _attitude_observations("seed", range(1))[0]
    obs[12] = np.nan
    action = filtered.act(obs)
    np.testing.assert_array_equal(action, stand_in.act(obs))
    assert filtered.diagnostics.extra["intervention_reason"] == "ood"
