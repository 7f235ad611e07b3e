"""The compiled env step (cf_overtake/envs/native/cf_env.c) against the env core it
compiles: on random states of both control modes (out of bounds, near the floor and the
other drone, at the target, quaternions with qw < 0) the kernel's ego states, events,
reward terms, rewards, ends and observations equal those of core.ego_state,
EventDetector.detect, reward_terms and build_observation (measured: equal to the bit);
and a world whose state stops being finite ends cleanly."""

from __future__ import annotations

import numpy as np
import pytest

from cf_overtake.envs.actions import ControlMode
from cf_overtake.envs.attitude_native import USERDATA_LAYOUT
from cf_overtake.envs.core import ego_state
from cf_overtake.envs.events import EventDetector
from cf_overtake.envs.native.env_step import Phase
from cf_overtake.envs.native.step_layout import FLAG_ROWS, INFO_COLUMNS
from cf_overtake.envs.observation import build_observation
from cf_overtake.envs.rewards import REWARD_KEYS, RewardConfig, reward_terms
from cf_overtake.envs.vector_env import CfOvertakeVectorEnv

N = 256
MAX_STEPS = 500


def _random_states(env: CfOvertakeVectorEnv, rng: np.random.Generator) -> None:
    """Random poses and motions in every world's state rows and episode arrays."""
    qpos, qvel, k = env.batch.bind("qpos"), env.batch.bind("qvel"), env._kernel
    n = env.num_envs
    q = rng.standard_normal((n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)  # some with qw < 0
    q[: n // 8] = (1.0, 0.0, 0.0, 0.0)
    qpos[:, 3:7] = q
    qpos[:, 0:3] = rng.uniform(-1.7, 1.7, (n, 3))  # some out of the 1.5 m bounds
    qvel[:] = rng.normal(0.0, 1.0, (n, 6))
    # a quarter near the floor: the cylinder's lowest point within +-2 mm of z = 0
    floor = slice(n // 4, n // 2)
    az = 1.0 - 2.0 * (q[floor, 1] ** 2 + q[floor, 2] ** 2)
    lowest = 0.005 * np.abs(az) + 0.0685 * np.sqrt(np.maximum(0.0, 1.0 - az * az))
    qpos[floor, 2] = lowest + rng.uniform(-2e-3, 2e-3, lowest.shape)
    qpos[n // 4 : n // 4 + 8, 2] = lowest[:8]  # touching: MuJoCo's check decides
    k.steps[:] = rng.integers(0, MAX_STEPS, n)
    k.hold[:] = rng.integers(0, 12, n)
    # an eighth next to the other drone (where it is after the step), an eighth at the
    # target nearly stopped
    near = range(n // 2, 5 * n // 8)
    for i in near:
        other, _ = env.scenarios[i].obstacle_state(float(k.steps[i] + 1) * env.control_dt_s)
        qpos[i, 0:3] = other + rng.uniform(-0.1, 0.1, 3)
    at = slice(5 * n // 8, 3 * n // 4)
    qpos[at, 0:3] = k.target[at] + rng.uniform(-0.03, 0.03, (n // 8, 3))
    qvel[at] *= 0.01


@pytest.mark.parametrize("control", list(ControlMode))
def test_the_kernel_equals_the_numpy_core_on_random_states(control: ControlMode) -> None:
    env = CfOvertakeVectorEnv(N, physics="native", control=control, scenario="mixed",
                              max_episode_steps=MAX_STEPS)  # fmt: skip
    env.reset(seed=0)
    rng = np.random.default_rng(1)
    _random_states(env, rng)
    k = env._kernel
    hold_before, steps_before = k.hold.copy(), k.steps.copy()
    actions = rng.uniform(-1.0, 1.0, (N, 4))
    k.actions[:] = actions
    k.step(0, Phase.BEFORE)  # the action map; no physics: the states stay as drawn
    if control is ControlMode.ATTITUDE:  # the onboard loop's rotor speeds over a step
        rpm_sum = USERDATA_LAYOUT["RPM_SUM"][0]
        env.batch.bind("userdata")[:, rpm_sum : rpm_sum + 4] = rng.uniform(0, 2e5, (N, 4))
    k.step(0, Phase.AFTER)
    flagged = [int(np.count_nonzero(k.near & bit)) for bit in (1, 2)]
    env._check_contacts()  # MuJoCo's shape checks of the worlds flagged near

    # the reference: the NumPy env core over the same worlds
    qpos, qvel = env.batch.bind("qpos"), env.batch.bind("qvel")
    state = ego_state(qpos[:, 0:7], qvel[:, 0:6])
    time_s = (steps_before + 1) * env.control_dt_s
    obstacle = [s.obstacle_state(float(t)) for s, t in zip(env.scenarios, time_s, strict=True)]
    obstacle_pos = np.array([p for p, _ in obstacle])
    obstacle_vel = np.array([v for _, v in obstacle])
    mocap = env.batch.bind("mocap_pos")
    data = env._scratch

    def load_world(i: int) -> None:
        data.qpos[:] = qpos[i]
        data.mocap_pos[:] = mocap[i]

    model = env._template.model
    t = env._template
    detector = EventDetector(model, data, env._ids, t.params, t.config["success_radius_m"],
                             t.config["success_speed_mps"], 10, num_worlds=N,
                             load_world=load_world)  # fmt: skip
    detector._hold = hold_before  # the counts the kernel started from
    ev = detector.detect(state, obstacle_pos, k.target)
    if control is ControlMode.ROTOR_SPEEDS:
        rpm = (actions + 1.0) * 0.5 * t.params.rpm_max
    else:
        rpm = env.batch.bind("userdata")[:, rpm_sum : rpm_sum + 4] / env.n_substeps
    crash = ev.out_of_bounds | ev.floor_contact
    terms = reward_terms(state, k.target, rpm, t.params.hover_rpm, success=ev.success_completed,
                         collision=ev.collision, crash=crash, config=RewardConfig())  # fmt: skip
    obs = build_observation(state, k.target, obstacle_pos, obstacle_vel, actions)

    def info(key: str) -> np.ndarray:
        start, width = INFO_COLUMNS[key]
        return k.info[start] if width == 1 else k.info[start : start + width].T

    np.testing.assert_array_equal(info("ego_state"), state)
    np.testing.assert_array_equal(info("obstacle_pos"), obstacle_pos)
    np.testing.assert_array_equal(info("obstacle_vel"), obstacle_vel)
    np.testing.assert_array_equal(mocap[:, env._ids.obstacle_mocap], obstacle_pos)
    np.testing.assert_array_equal(info("rotor_rpm"), rpm)
    np.testing.assert_array_equal(info("time_s"), time_s)
    np.testing.assert_array_equal(info("separation_m"), ev.separation_m)
    np.testing.assert_array_equal(info("distance_to_target_m"), ev.distance_to_target_m)
    for key, ours in (("is_success", ev.is_success), ("success_completed", ev.success_completed),
                      ("collision", ev.collision), ("out_of_bounds", ev.out_of_bounds),
                      ("floor_contact", ev.floor_contact)):  # fmt: skip
        np.testing.assert_array_equal(k.flags[FLAG_ROWS[key]], ours, err_msg=key)
    for key in REWARD_KEYS:
        np.testing.assert_array_equal(info(key), terms[key], err_msg=key)
    np.testing.assert_array_equal(info("reward"), sum(terms.values()))
    terminated = ev.collision | crash | ev.is_success
    truncated = (steps_before + 1 >= MAX_STEPS) & ~terminated
    np.testing.assert_array_equal(k.flags[FLAG_ROWS["terminated"]], terminated)
    np.testing.assert_array_equal(k.flags[FLAG_ROWS["truncated"]], truncated)
    np.testing.assert_array_equal(k.obs, obs)
    # the draw covered what it was meant to: MuJoCo's floor checks (its obstacle check
    # never runs in this scene: the keep-out 3d = 0.138 m covers the bounding spheres'
    # 0.137 m), every event, both sides of the floor
    assert flagged[1] > 0, flagged
    for flag in (ev.collision, ev.out_of_bounds, ev.floor_contact, ev.is_success):
        assert 0 < flag.sum() < N
    assert 0 < (~ev.floor_contact[N // 4 : N // 2]).sum() < N // 4  # both sides of the floor


def test_a_world_whose_state_is_not_finite_ends_at_once_and_restarts() -> None:
    env = CfOvertakeVectorEnv(3, physics="native")
    env.reset(seed=0)
    hover = np.tile(env.hover_action, (3, 1))
    env.batch.bind("qvel")[1, 3] = np.nan  # a diverged world (say, a user's bad state)
    obs, reward, terminated, truncated, info = env.step(hover)
    assert terminated.tolist() == [False, True, False] and not truncated.any()
    assert info["out_of_bounds"].tolist() == [False, True, False]
    assert np.isfinite(obs).all() and np.isfinite(reward).all()
    assert reward[1] == info["reward_crash"][1] == -100.0
    obs, reward, terminated, _, info = env.step(hover)  # NextStep: world 1 starts afresh
    assert info["time_s"][1] == 0.0 and reward[1] == 0.0 and not terminated.any()
    assert np.isfinite(info["ego_state"]).all()
