"""Cameras and decorations: they show the flight and leave the physics alone."""

from __future__ import annotations

import numpy as np
import pytest

from cf_overtake.envs import CfOvertakeEnv
from cf_overtake.envs.decorations import PLAN_RGBA, Decorations, FlightMarks, plan_positions
from cf_overtake.envs.model import EGO_BODY
from cf_overtake.envs.rendering import CameraName, ChaseCamera, caption, wide_camera

SMALL = {"width": 160, "height": 120}


def _plan_pixels(frame: np.ndarray) -> int:
    """Pixels of the plan's saturated yellow (PLAN_RGBA), tolerant to shading."""
    r, g, b = (frame[..., i].astype(int) for i in range(3))
    assert PLAN_RGBA[:3] == (1.0, 0.8, 0.0)
    return int(np.sum((r > 190) & (g > 140) & (b < 90) & (r - b > 130)))


def test_unknown_camera_names_the_cameras() -> None:
    with pytest.raises(ValueError, match="chase.*wide.*overview"):
        CfOvertakeEnv(camera="fpv")
    env = CfOvertakeEnv(render_mode="rgb_array", **SMALL)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="chase"):
        env.render(camera="fpv")
    env.close()


def test_every_camera_renders_a_frame_of_the_env_size() -> None:
    env = CfOvertakeEnv(scenario="overtake", render_mode="rgb_array", decorations=True, **SMALL)
    env.reset(seed=0)
    frames = {c.value: env.render(camera=c.value) for c in CameraName}
    env.close()
    for name, frame in frames.items():
        assert frame.shape == (120, 160, 3) and frame.dtype == np.uint8, name
        assert frame.std() > 5, name
    assert not np.array_equal(frames["chase"], frames["wide"])


def test_decorations_and_rendering_leave_the_physics_unchanged() -> None:
    plain = CfOvertakeEnv(scenario="crossing")
    drawn = CfOvertakeEnv(scenario="crossing", render_mode="rgb_array", decorations=True, **SMALL)
    plain.reset(seed=3)
    drawn.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(15):
        action = np.clip(plain.hover_action + rng.normal(0, 0.02, 4), -1, 1)
        a, *_ = plain.step(action)
        p = drawn.data.body(EGO_BODY).xpos
        drawn.view.show_plan(np.linspace(p, p + 0.2, 6), np.linspace(p, p - 0.2, 6), 1.0, "x")
        b, *_ = drawn.step(action)
        drawn.render()
        np.testing.assert_array_equal(a, b)
    drawn.close()


def test_plan_positions_read_both_plan_layouts() -> None:
    rotor = np.arange(3 * 13, dtype=float).reshape(3, 13)  # zeta: p, q, v, w
    attitude = np.arange(3 * 9, dtype=float).reshape(3, 9)  # p, v world, roll, pitch, yaw
    np.testing.assert_array_equal(plan_positions(rotor), rotor[:, :3])
    np.testing.assert_array_equal(plan_positions(attitude), attitude[:, :3])
    assert plan_positions(None) is None
    with pytest.raises(ValueError, match="N\\+1"):
        plan_positions(np.zeros(13))


def test_chase_camera_sits_behind_the_motion_and_turns_with_it() -> None:
    cam = ChaseCamera(side_deg=0.0, time_constant_s=1e-6)
    target = np.array([5.0, 5.0, 1.0])
    first = cam.camera(0.0, np.zeros(3), target)  # hovering: faces the target
    assert first.azimuth == pytest.approx(45.0)
    cam.camera(0.1, np.array([0.03, 0.0, 0.0]), target)  # flying +x
    along_x = cam.camera(0.2, np.array([0.06, 0.0, 0.0]), target)
    assert along_x.azimuth == pytest.approx(0.0, abs=1e-6)
    assert along_x.elevation < 0  # above, looking down
    assert along_x.lookat[0] > 0.06  # looks ahead of the drone
    restarted = cam.camera(0.0, np.zeros(3), target)  # time ran back: a new episode
    assert restarted.azimuth == pytest.approx(45.0)


def test_wide_camera_frames_all_points() -> None:
    points = np.array([[0, 0, 0.5], [1, 1, 1], [0.3, 0.3, 0.5], [0.6, 0.6, 0.6]])
    cam = wide_camera(points)
    np.testing.assert_allclose(cam.lookat, [0.5, 0.5, 0.75])
    assert cam.distance > np.linalg.norm(points - cam.lookat, axis=1).max()


def test_trail_restarts_when_time_runs_back() -> None:
    marks = FlightMarks(0.138)
    for k in range(5):
        marks.observe(0.02 * k, np.array([0.05 * k, 0, 0]), spacing_m=0.01)
    assert len(marks.trail_m) == 5
    marks.observe(0.02 * 5, np.array([0.2001, 0, 0]), spacing_m=0.01)  # moved < spacing
    assert len(marks.trail_m) == 5
    marks.observe(0.0, np.zeros(3), spacing_m=0.01)
    assert len(marks.trail_m) == 1


def test_caption_writes_text_on_a_dark_band_only() -> None:
    frame = np.full((120, 160, 3), 200, np.uint8)
    out = caption(frame, ["t = 1.00 s"])
    assert out.shape == frame.shape and np.array_equal(frame, np.full_like(frame, 200))
    band = out[:20, :60]
    assert band.min() < 100 and band.max() > 230  # dark band, white letters
    np.testing.assert_array_equal(out[60:], frame[60:])


def test_plan_is_drawn_only_when_shown() -> None:
    env = CfOvertakeEnv(render_mode="rgb_array", decorations=Decorations(text=False), **SMALL)
    env.reset(seed=0)
    ego = env.data.body(EGO_BODY).xpos.copy()
    without = env.render()
    env.view.show_plan(ego + np.linspace([0, 0, 0], [0.3, 0.3, 0.15], 26))
    with_plan = env.render()
    env.close()
    assert _plan_pixels(without) == 0
    assert _plan_pixels(with_plan) > 30


class _MidFlightProbe:
    """A frame sink for run_episode that, at frame ``k``, renders the same instant again
    without the ego drone and without the plan (counterfactual frames)."""

    def __init__(self, env, k: int) -> None:
        self.env, self.k, self.count = env.unwrapped, k, 0
        self.frames: dict[str, np.ndarray] = {}

    def append(self, frame: np.ndarray) -> None:
        if self.count == self.k:
            env, model = self.env, self.env.model
            self.frames["video"] = frame
            ego = model.geom_bodyid == model.body(EGO_BODY).id
            groups = model.geom_group.copy()
            model.geom_group[ego] = 5  # a group the renderer hides
            self.frames["no_drone"] = env.render()
            model.geom_group[:] = groups
            marks = env.view.marks
            plan, marks.plan_m = marks.plan_m, None
            self.frames["no_plan"] = env.render()
            marks.plan_m = plan
        self.count += 1


@pytest.mark.slow
def test_mid_flight_demo_frame_shows_the_drone_and_the_plan(tmp_path) -> None:
    """The demo's video settings (evaluate's representative episode of the MPC on the
    overtake): at t = 2 s the ego covers >= 200 pixels and the plan is visible."""
    import gymnasium as gym
    from PIL import Image

    from cf_overtake.evaluate import EvalConfig, run_episode
    from cf_overtake.policies import load_policy
    from cf_overtake.video import ShowPlan

    config = EvalConfig(policy="mpc", scenario="overtake", episodes=1)
    env = gym.make("CfOvertake-v0", max_episode_steps=config.max_steps, **config.env_kwargs(),
                   render_mode="rgb_array", decorations=True)  # fmt: skip
    policy = load_policy("mpc", config.env_kwargs())
    probe = _MidFlightProbe(env, k=100)
    run_episode(env, ShowPlan(policy, env.unwrapped.view, "mpc"), config.seed, frames=probe)
    env.close()
    video, no_drone, no_plan = (
        probe.frames["video"],
        probe.frames["no_drone"],
        probe.frames["no_plan"],
    )
    Image.fromarray(video).save(tmp_path / "mid_flight.png")
    assert video.shape == (480, 640, 3)
    drone_pixels = int(np.sum(np.any(video != no_drone, axis=2)))
    print(f"mid-flight frame: drone {drone_pixels} px, plan {_plan_pixels(video)} px")
    assert drone_pixels >= 200, drone_pixels
    assert _plan_pixels(video) >= 100, _plan_pixels(video)
    assert _plan_pixels(no_plan) < 0.1 * _plan_pixels(video)  # the yellow is the plan
