"""The safety filter steps in when the student's action would hit the other drone."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import cf_overtake  # noqa: F401  (registers the env)
from cf_overtake.envs.actions import AttitudeCommand, attitude_to_action
from cf_overtake.envs.observation import OBS_SIZE, split_observation
from cf_overtake.evaluate import DEFAULT_ENV_OPTIONS, run_episode
from cf_overtake.policies import PolicyDiagnostics, load_policy
from cf_overtake.policies.mpc_policy import MPCPolicy
from cf_overtake.policies.prediction import AttitudePredictor
from cf_overtake.policies.safety_filter import SafetyFilter, Violation, record_applied_action
from cf_overtake.policies.student import StudentNetwork, StudentPolicy

ENV = {"scenario": "seed", "action_delay_steps": 1}
# The other drone hovers 0.3 m above the start: full throttle flies straight into it.
ABOVE = {"obstacle_start_m": (0.0, 0.0, 0.8), "target_m": (1.0, 1.0, 1.0)}


def _constant_student(action: float) -> StudentPolicy:
    """A 'student' that always sends the same normalised rotor speeds."""
    weights = (np.zeros((4, OBS_SIZE), np.float32),)
    return StudentPolicy(StudentNetwork(weights, (np.full(4, action, np.float32),)))


@pytest.fixture(scope="module")
def expert() -> MPCPolicy:
    policy = load_policy("mpc", ENV)
    assert isinstance(policy, MPCPolicy)
    return policy


def _fly(policy: object, steps: int) -> tuple[float, bool, list[str]]:
    env = gym.make("CfOvertake-v0", **ENV)
    obs, info = env.reset(seed=0, options=ABOVE)
    policy.reset()
    min_sep, statuses, collided = info["separation_m"], [], False
    for _ in range(steps):
        obs, _, terminated, _, info = env.step(policy.act(obs))
        statuses.append(policy.diagnostics.status)
        min_sep = min(min_sep, info["separation_m"])
        collided = collided or info["collision"]
        if terminated:
            break
    env.close()
    return min_sep, collided, statuses


def test_full_throttle_student_alone_collides() -> None:
    _, collided, _ = _fly(_constant_student(1.0), 40)
    assert collided


def test_filter_intervenes_on_a_forced_unsafe_action_and_keeps_the_margin(
    expert: MPCPolicy,
) -> None:
    filtered = SafetyFilter(_constant_student(1.0), expert)
    min_sep, collided, statuses = _fly(filtered, 40)
    assert not collided
    assert min_sep >= expert.env.params.safety_radius_m
    assert filtered.interventions > 0 and "filtered" in statuses
    extra = filtered.diagnostics.extra
    assert extra["interventions"] == filtered.interventions and extra["steps"] == len(statuses)
    assert 0.0 < filtered.intervention_rate <= 1.0


def test_filter_lets_a_safe_action_through(expert: MPCPolicy) -> None:
    hover = float(2.0 * expert.env.params.hover_rpm / expert.env.params.rpm_max - 1.0)
    filtered = SafetyFilter(_constant_student(hover), expert)
    env = gym.make("CfOvertake-v0", **ENV)
    obs, _ = env.reset(seed=0)  # the seed scenario: the other drone is 0.87 m away
    filtered.reset()
    for _ in range(5):
        obs, *_ = env.step(filtered.act(obs))
    assert filtered.interventions == 0
    assert filtered.diagnostics.status == "ok"
    assert filtered.diagnostics.extra["predicted_min_separation_m"] > 0.5


def test_expert_is_told_which_rotor_speeds_were_sent(expert: MPCPolicy) -> None:
    """The rotor speeds recorded as applied are the ones the delay compensation predicts
    with: full throttle recorded -> the plan starts climbing, zero -> falling."""
    env = gym.make("CfOvertake-v0", **ENV)
    obs0, _ = env.reset(seed=0)
    starts = {}
    for applied in (1.0, -1.0):
        expert.reset()
        expert.act(obs0)
        record_applied_action(expert, np.full(4, applied, np.float32))
        expert.act(obs0)
        starts[applied] = expert.diagnostics.plan_states[0]
    dv = 0.02 * expert.env.params.gravity_mps2
    assert starts[1.0][9] > dv  # body z velocity after one step at full thrust (m/s)
    assert starts[-1.0][9] == pytest.approx(-dv, rel=0.05)  # free fall for one step


def test_filter_refuses_an_expert_that_cannot_be_told_what_was_applied() -> None:
    with pytest.raises(TypeError, match="record_applied"):
        SafetyFilter(_constant_student(0.0), _constant_student(0.0), rollout="hold")


def test_load_policy_with_safety_filter_wraps_the_student(tmp_path) -> None:  # noqa: ANN001
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    from cf_overtake.policies.student_network import student_policy_kwargs

    torch.set_num_threads(1)
    env = DummyVecEnv([lambda: gym.make("CfOvertake-v0")])
    kwargs = student_policy_kwargs([0.0] * OBS_SIZE, [1.0] * OBS_SIZE, (8,), features="observation")
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=32, device="cpu", policy_kwargs=kwargs,
                seed=0)  # fmt: skip
    from cf_overtake.policies.student_file import save_student

    save_student(model, tmp_path / "s.zip")
    policy = load_policy(tmp_path / "s.zip", ENV, safety_filter=True)
    assert isinstance(policy, SafetyFilter)
    assert isinstance(policy.student, StudentPolicy)
    # The untrained student's actions are judged and replaced: the drone stays clear.
    min_sep, collided, statuses = _fly(policy, 40)
    assert not collided and min_sep >= policy.env.params.safety_radius_m
    assert policy.interventions > 0 and "filtered" in statuses
    assert policy.diagnostics.extra["steps"] == len(statuses)


def test_labelling_expert_recovers_from_a_run_of_failed_solves() -> None:
    """States inside the keep-out sphere make the QPs fail; the next episode solves again
    (without the solver memory reset, acados kept failing here: status 4, hover)."""
    from cf_overtake.evaluate import DEFAULT_ENV_OPTIONS
    from cf_overtake.policies.iterated_mpc import iterated_expert

    env = gym.make("CfOvertake-v0", scenario="overtake", **DEFAULT_ENV_OPTIONS)
    labeller = iterated_expert(load_policy("mpc", env), 3)  # a DAgger teacher's solver
    rng = np.random.default_rng(1)
    for trial in range(3):
        obs, _ = env.reset(seed=trial)
        labeller.reset()
        labeller.act(obs)
        bad = obs.copy()
        direction = rng.normal(size=3)
        bad[16:19] = direction / np.linalg.norm(direction) * rng.uniform(0.0, 0.2)
        bad[19:22], bad[10:13] = rng.normal(0, 0.3, 3), rng.normal(0, 0.3, 3)
        bad[13:16] = rng.normal(0, 1, 3)
        for _ in range(8):
            labeller.act(bad)
        obs, _ = env.reset(seed=100 + trial)
        labeller.reset()
        labeller.act(obs)
        assert labeller.diagnostics.status == "ok", f"stuck after trial {trial}"


# ---------------------------------------------------------------- attitude mode
ATT_ENV = {**ENV, "control": "attitude"}
PREDICTION_TOLERANCE_M = {"p95": 0.010, "max": 0.025}
"""Position error of the attitude prediction after its 11 steps (0.22 s) against the env:
measured 5.3 mm (95th percentile) and 14.4 mm (largest) on mixed seeds 800-805, about
what the 1 cm separation margin absorbs."""


def _attitude_student(action: np.ndarray) -> StudentPolicy:
    """A 'student' that always sends the same normalised attitude setpoints."""
    weights = (np.zeros((4, OBS_SIZE), np.float32),)
    network = StudentNetwork(weights, (np.asarray(action, np.float32),))
    return StudentPolicy(network, "attitude", plan_steps=0)


def _attitude_hover(params) -> np.ndarray:  # noqa: ANN001
    return attitude_to_action(AttitudeCommand(0.0, 0.0, 0.0, params.mass_kg * params.gravity_mps2),
                              params)  # fmt: skip


@pytest.fixture(scope="module")
def attitude_expert() -> MPCPolicy:
    policy = load_policy("mpc", ATT_ENV)
    assert isinstance(policy, MPCPolicy) and policy.env.control == "attitude"
    return policy


def _fly_attitude(policy: object, steps: int) -> tuple[float, bool, list[str], list]:
    env = gym.make("CfOvertake-v0", **ATT_ENV)
    obs, info = env.reset(seed=0, options=ABOVE)
    policy.reset()
    min_sep, statuses, collided, extras = info["separation_m"], [], False, []
    for _ in range(steps):
        obs, _, terminated, _, info = env.step(policy.act(obs))
        statuses.append(policy.diagnostics.status)
        extras.append(dict(policy.diagnostics.extra))
        min_sep = min(min_sep, info["separation_m"])
        collided = collided or info["collision"]
        if terminated:
            break
    env.close()
    return min_sep, collided, statuses, extras


def test_attitude_full_thrust_student_alone_collides() -> None:
    _, collided, _, _ = _fly_attitude(_attitude_student(np.array([0, 0, 0, 1.0])), 60)
    assert collided


def test_attitude_candidate_into_the_obstacle_is_replaced_by_the_experts_action(
    attitude_expert: MPCPolicy,
) -> None:
    full_thrust = _attitude_student(np.array([0, 0, 0, 1.0]))
    # a wide speed envelope, so that the keep-out is what this candidate breaks (with
    # the default one it leaves the speed envelope first, 0.375 m/s after 30 ms)
    wide = SafetyFilter(full_thrust, attitude_expert, envelope_factor=20.0)
    assert isinstance(wide.predictor, AttitudePredictor)
    env = gym.make("CfOvertake-v0", **ATT_ENV)
    obs, _ = env.reset(seed=0, options=ABOVE)
    env.close()
    wide.reset()
    action = wide.act(obs)
    extra = wide.diagnostics.extra
    assert wide.diagnostics.status == "filtered" and extra["intervention_reason"] == "safety"
    assert extra["predicted_violation"] == "keep_out"
    # the expert's own action on the same observation, from the same (reset) state
    attitude_expert.reset()
    np.testing.assert_array_equal(action, attitude_expert.act(obs))
    filtered = SafetyFilter(full_thrust, attitude_expert)
    min_sep, collided, statuses, _ = _fly_attitude(filtered, 60)
    assert not collided and min_sep >= attitude_expert.env.params.safety_radius_m
    assert "filtered" in statuses and filtered.interventions_by_reason["safety"] > 0


def test_attitude_hover_candidate_is_kept(attitude_expert: MPCPolicy) -> None:
    hover = _attitude_hover(attitude_expert.env.params)
    filtered = SafetyFilter(_attitude_student(hover), attitude_expert)
    env = gym.make("CfOvertake-v0", **ATT_ENV)
    obs, _ = env.reset(seed=0)  # the seed scenario: the other drone is 0.87 m away
    filtered.reset()
    for _ in range(10):
        action = filtered.act(obs)
        np.testing.assert_array_equal(action, hover)
        obs, *_ = env.step(action)
    env.close()
    assert filtered.interventions == 0 and filtered.diagnostics.status == "ok"
    assert filtered.diagnostics.extra["predicted_min_separation_m"] > 0.5


class _NanNetworkStudent:
    """A student whose network answers NaN (a broken file, a diverged export); its own
    action is ``action`` (default: the network's, NaN)."""

    def __init__(self, action: np.ndarray | None = None) -> None:
        self.network = lambda obs: np.full(4, np.nan, np.float32)
        self._action = action

    def reset(self) -> None:
        pass

    def act(self, obs: np.ndarray) -> np.ndarray:
        return self.network(obs) if self._action is None else self._action

    @property
    def diagnostics(self) -> PolicyDiagnostics:
        return PolicyDiagnostics()


def _hover_action(control: str, params) -> np.ndarray:  # noqa: ANN001
    if control == "attitude":
        return _attitude_hover(params)
    return np.full(4, 2.0 * params.hover_rpm / params.rpm_max - 1.0, np.float32)


@pytest.mark.parametrize("control", ["attitude", "rotor_speeds"])
def test_a_nan_anywhere_in_the_prediction_fails_closed(control: str) -> None:
    env_config = {**ENV, "control": control}
    expert = load_policy("mpc", env_config)
    env = gym.make("CfOvertake-v0", **env_config)
    obs, _ = env.reset(seed=0)  # the seed scenario: hover is safe here
    env.close()
    hover = _hover_action(control, expert.env.params)
    # a NaN candidate: the expert's action is applied
    filtered = SafetyFilter(_NanNetworkStudent(), expert)
    action = filtered.act(obs)
    assert np.all(np.isfinite(action)) and filtered.diagnostics.status == "filtered"
    assert filtered.diagnostics.extra["predicted_violation"] == "not_finite"
    # a safe candidate (hover, kept with the candidate held) whose closed-loop rollout
    # turns NaN
    assert SafetyFilter(_NanNetworkStudent(hover), expert, rollout="hold").check(obs, hover)[1]
    rolled = SafetyFilter(_NanNetworkStudent(hover), expert)
    assert rolled.check(obs, hover)[1] is False
    assert rolled.last_violation is Violation.NOT_FINITE
    # a NaN disturbance estimate
    held = SafetyFilter(_NanNetworkStudent(hover), expert, rollout="hold")
    expert.disturbance_mps2 = np.array([0.0, np.nan, 0.0])
    assert held.check(obs, hover)[1] is False
    assert held.last_violation is Violation.NOT_FINITE
    expert.reset()


def test_attitude_prediction_matches_the_env_within_tolerance(
    attitude_expert: MPCPolicy,
) -> None:
    """The shipped attitude student flies, the expert runs in the shadow (its disturbance
    estimate); from each step the prediction's positions over the actions really applied
    are compared with the env's."""
    env_config = {**DEFAULT_ENV_OPTIONS, "control": "attitude", "scenario": "mixed"}
    env = gym.make("CfOvertake-v0", **env_config)
    student = load_policy("nn", env)
    expert = load_policy("mpc", env)
    predictor = AttitudePredictor(expert.env.params, expert.env.control_dt_s)
    horizon = 11
    errors = []
    for seed in (800, 801):
        obs, _ = env.reset(seed=seed)
        student.reset()
        expert.reset()
        observations, actions, estimates = [obs], [], []
        for _ in range(250):
            action = student.act(obs)
            expert.act(obs)
            expert.record_applied(action)
            estimates.append(expert.disturbance_mps2.copy())
            actions.append(action)
            obs, _, terminated, truncated, _ = env.step(action)
            observations.append(obs)
            if terminated or truncated:
                break
        for k in range(1, len(actions) - horizon):
            x = predictor.start(split_observation(observations[k])["ego_state"])
            for a in [actions[k - 1], *actions[k : k + horizon - 1]]:  # one step of delay
                x = predictor.step(x, a, estimates[k])
            truth = observations[k + horizon][0:3]
            errors.append(float(np.linalg.norm(predictor.position(x) - truth)))
    env.close()
    assert len(errors) > 300
    assert np.percentile(errors, 95) <= PREDICTION_TOLERANCE_M["p95"]
    assert max(errors) <= PREDICTION_TOLERANCE_M["max"]


def test_attitude_predicted_observation_is_the_state_it_came_from() -> None:
    """ego_state of a predicted state: position, the attitude's quaternion, the world
    velocity in the body frame; at a setpoint equal to the attitude, no roll/pitch rate."""
    from cf_overtake import quaternion as quat
    from cf_overtake.params import DEFAULT_PARAMS

    predictor = AttitudePredictor(DEFAULT_PARAMS, 0.02)
    z = np.array([0.1, -0.2, 1.0, 0.2, 0.0, -0.1, 0.1, -0.05, 0.7])
    action = attitude_to_action(AttitudeCommand(0.1, -0.05, 0.0, 0.3), DEFAULT_PARAMS)
    state = predictor.ego_state(z, action)
    np.testing.assert_allclose(state[0:3], z[0:3])
    np.testing.assert_allclose(quat.to_euler(state[3:7]), z[6:9], atol=1e-12)
    np.testing.assert_allclose(quat.rotate(state[3:7], state[7:10]), z[3:6], atol=1e-12)
    np.testing.assert_allclose(state[10:13], 0.0, atol=1e-6)
    np.testing.assert_allclose(predictor.start(state), z, atol=1e-12)


def test_attitude_filtered_episode_runs_end_to_end() -> None:
    """load_policy('nn', attitude env, safety_filter=True) through the evaluator."""
    env = gym.make("CfOvertake-v0", max_episode_steps=150, **{**ATT_ENV, "scenario": "overtake"})
    policy = load_policy("nn", env, safety_filter=True)
    assert isinstance(policy, SafetyFilter) and isinstance(policy.predictor, AttitudePredictor)
    result = run_episode(env, policy, seed=5)
    env.close()
    assert result.steps > 0 and not result.collision and not result.crashed
    assert result.interventions is not None and result.interventions == policy.interventions
    assert policy.diagnostics.extra["steps"] == result.steps


def test_filter_refuses_an_expert_of_another_control_mode(attitude_expert: MPCPolicy) -> None:
    from cf_overtake.policies.mpc_policy import EnvSpec

    with pytest.raises(ValueError, match="control mode 'attitude'"):
        SafetyFilter(_constant_student(0.0), attitude_expert, EnvSpec(), rollout="hold")


def test_filter_keeps_out_of_the_experts_ellipsoid() -> None:
    """With keep_out_radii_m the prediction must stay out of the expert's ellipsoid,
    widened by the separation margin, not only out of the sphere."""
    expert = load_policy("mpc", ATT_ENV, keep_out_radii_m=[0.138, 0.138, 0.3])
    hover = _attitude_hover(expert.env.params)
    filtered = SafetyFilter(_attitude_student(hover), expert, rollout="hold")
    np.testing.assert_allclose(filtered.keep_out_radii_m, [0.148, 0.148, 0.31])
    env = gym.make("CfOvertake-v0", **ATT_ENV)
    obs, _ = env.reset(seed=0, options={"obstacle_start_m": (0.0, 0.0, 0.75),
                                        "target_m": (1.0, 1.0, 1.0)})  # fmt: skip
    env.close()
    # 0.25 m above the start: outside the 0.138 m sphere, inside the 0.31 m tall ellipsoid
    assert filtered.check(obs, hover)[1] is False
    assert filtered.last_violation is Violation.KEEP_OUT
    sphere = SafetyFilter(_attitude_student(hover), load_policy("mpc", ATT_ENV), rollout="hold")
    assert sphere.check(obs, hover)[1] is True


def test_distillation_final_evaluation_flies_the_filtered_attitude_student() -> None:
    """_evaluate_all (the card's evaluation) runs the filter in attitude mode too."""
    from cf_overtake.distill.config import DistillConfig
    from cf_overtake.distill.run import _evaluate_all
    from cf_overtake.policies.agents import agents_dir

    config = DistillConfig(
        env_options={**DEFAULT_ENV_OPTIONS, "control": "attitude"}, eval_scenarios=("seed",),
        eval_episodes=(1,), eval_filter_episodes=1, eval_expert=False, workers=1,
    )  # fmt: skip
    out = _evaluate_all(str(agents_dir() / "student_attitude.zip"), config, progress=False)
    filtered = out["student_filtered"]["seed"]
    assert "skipped" not in out["student_filtered"]
    assert filtered["episodes"] == 1 and filtered["collision_rate"] == 0.0
    assert filtered["intervention_rate"] is not None
