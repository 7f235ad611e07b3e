"""Figures: the 3-D trajectory has one scale on all axes (the keep-out is a sphere)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from cf_overtake.plots import plot_trajectory_3d, set_equal_aspect  # noqa: E402


def _scales(ax) -> np.ndarray:
    """Data length per unit of box length, per axis (equal for an equal aspect)."""
    spans = np.array([np.ptp(ax.get_xlim()), np.ptp(ax.get_ylim()), np.ptp(ax.get_zlim())])
    return spans / np.asarray(ax.get_box_aspect())


def test_equal_aspect_gives_one_scale_on_all_axes() -> None:
    fig = plt.figure()
    ax = fig.add_subplot(projection="3d")
    points = np.array([[0.0, 0.0, 0.5], [1.0, 1.0, 1.0], [0.5, 0.2, 0.6]])  # z spans 0.5 m
    set_equal_aspect(ax, points)
    scales = _scales(ax)
    plt.close(fig)
    np.testing.assert_allclose(scales, scales[0], rtol=1e-9)
    assert np.ptp(ax.get_zlim()) == pytest.approx(np.ptp(points[:, 2]) + 0.1)  # fits the data


def test_trajectory_figure_is_written_with_equal_aspect(tmp_path, monkeypatch) -> None:
    seen = {}
    original = set_equal_aspect

    def spy(ax, points_m, margin_m=0.05):
        original(ax, points_m, margin_m)
        seen["scales"] = _scales(ax)

    monkeypatch.setattr("cf_overtake.plots.set_equal_aspect", spy)
    t = np.linspace(0, 1, 30)
    states = np.zeros((30, 13))
    states[:, 0:3] = np.c_[t, t, 0.5 + 0.5 * t]
    states[:, 3] = 1.0
    obstacle = np.tile([0.5, 0.5, 0.5], (30, 1))
    path = plot_trajectory_3d(tmp_path / "t.png", states, np.ones(3), obstacle, 0.138)
    assert path.stat().st_size > 10_000
    np.testing.assert_allclose(seen["scales"], seen["scales"][0], rtol=1e-9)
