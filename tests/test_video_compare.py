"""The side-by-side video of two policies on the same seed (evaluate.py --compare)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.slow  # renders two episodes' frames


def test_compare_video_shows_both_policies_side_by_side_in_lockstep(tmp_path: Path) -> None:
    import imageio

    from cf_overtake.evaluate import EvalConfig
    from cf_overtake.video import compare_video

    config = EvalConfig(policy="mpc", scenario="overtake", episodes=1, seed=3, workers=1,
                        env_options={"action_delay_steps": 1}, max_steps=30)  # fmt: skip
    out = compare_video(config, ("mpc", "nn"), tmp_path / "cmp.mp4")
    assert Path(out["path"]).is_file()
    assert out["mpc"]["steps"] == 30 and out["nn"]["steps"] == 30
    reader = imageio.get_reader(tmp_path / "cmp.mp4")
    first = reader.get_data(0)
    count = reader.count_frames()
    reader.close()
    assert count == 31  # the reset frame and one per step
    height, width = first.shape[:2]
    assert width >= 2 * height  # two 4:3 panels next to each other
    left, right = first[:, : width // 2], first[:, width // 2 :]
    assert np.std(left) > 5 and np.std(right) > 5  # both panels rendered a scene


def test_compare_needs_two_policies(tmp_path: Path) -> None:
    from cf_overtake.evaluate import EvalConfig
    from cf_overtake.video import compare_video

    with pytest.raises(ValueError, match="two policies"):
        compare_video(EvalConfig(), ("mpc",), tmp_path / "x.mp4")
