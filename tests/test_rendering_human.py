"""render_mode="human": a window opens through Gymnasium's MuJoCo window viewer, draws
frames with the decorations, and closes; under a virtual display (Xvfb)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap

import pytest

_SCRIPT = textwrap.dedent(
    """
    import numpy as np
    from cf_overtake.envs import CfOvertakeEnv

    env = CfOvertakeEnv(scenario="overtake", render_mode="human", width=160, height=120,
                        decorations=True)
    env.reset(seed=0)  # draws the first frame
    for _ in range(3):
        env.step(env.hover_action)  # each step draws
    assert env.view.window_open
    env.render(camera="overview")
    view = env.view
    env.close()
    assert not view.window_open
    print("human-ok")
    """
)


@pytest.mark.parametrize("gl", ["glfw", "egl"])
def test_human_mode_opens_draws_and_closes_under_xvfb(gl: str) -> None:
    if shutil.which("xvfb-run") is None:
        pytest.skip("Xvfb is not installed (Debian: apt-get install xvfb); CI installs it")
    env = {**os.environ, "MUJOCO_GL": gl}  # the window does not depend on MUJOCO_GL
    result = subprocess.run(
        ["xvfb-run", "-a", "-s", "-screen 0 640x480x24", sys.executable, "-c", _SCRIPT],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0 and "human-ok" in result.stdout, result.stderr[-2000:]
