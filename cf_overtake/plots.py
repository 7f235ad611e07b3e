"""Figures like the report's Fig. 3-6: the 3-D trajectory with the obstacle's keep-out
sphere, the states over time, the rotor speeds over time. PNG, headless (Agg)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from cf_overtake import quaternion as quat  # noqa: E402
from cf_overtake.dynamics import POS, QUAT, RATE, VEL  # noqa: E402
from cf_overtake.params import DEFAULT_PARAMS, CrazyflieParams  # noqa: E402

__all__ = [
    "plot_trajectory_3d",
    "plot_states",
    "plot_controls",
    "save_flight_figures",
    "set_equal_aspect",
]


def set_equal_aspect(ax: plt.Axes, points_m: np.ndarray, margin_m: float = 0.05) -> None:
    """Limits of a 3-D axes that hold ``points_m`` (K, 3) with one scale on all three
    axes (a sphere looks like a sphere): the box is as long on each axis as its data."""
    lo = points_m.min(axis=0) - margin_m
    hi = points_m.max(axis=0) + margin_m
    span = np.maximum(hi - lo, 0.1)  # a flat path still gets some depth
    centre = 0.5 * (lo + hi)
    lo, hi = centre - span / 2, centre + span / 2
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(tuple(span / span.max()))


def _sphere(ax: plt.Axes, centre: np.ndarray, radius: float, color: str, alpha: float) -> None:
    u, v = np.mgrid[0 : 2 * np.pi : 24j, 0 : np.pi : 12j]
    ax.plot_surface(
        centre[0] + radius * np.cos(u) * np.sin(v),
        centre[1] + radius * np.sin(u) * np.sin(v),
        centre[2] + radius * np.cos(v),
        color=color,
        alpha=alpha,
        linewidth=0,
    )


def plot_trajectory_3d(
    path: str | Path,
    states: np.ndarray,
    target_m: np.ndarray,
    obstacle_m: np.ndarray | None,
    keepout_radius_m: float,
    title: str = "",
) -> Path:
    """3-D path of the drone (states (T, 13)), the target, and the obstacle's path with
    its keep-out sphere drawn where the drone came closest (obstacle_m (T, 3), m)."""
    fig = plt.figure(figsize=(6.4, 5.6))
    ax = fig.add_subplot(projection="3d")
    p = states[:, POS]
    ax.plot(*p.T, color="tab:blue", lw=2, label="Crazyflie")
    ax.scatter(*p[0], color="tab:blue", marker="o", s=30, label="start")
    ax.scatter(*np.asarray(target_m), color="tab:green", marker="*", s=120, label="target")
    if obstacle_m is not None and np.all(np.isfinite(obstacle_m)):
        gap = np.linalg.norm(p - obstacle_m, axis=1)
        k = int(np.argmin(gap))
        moving = np.ptp(obstacle_m, axis=0).max() > 1e-6
        if moving:
            ax.plot(*obstacle_m.T, color="tab:red", lw=1.5, ls="--", label="obstacle path")
            ax.scatter(*p[k], color="k", s=15, label=f"closest: {gap[k]:.3f} m")
        _sphere(ax, obstacle_m[k], keepout_radius_m, "tab:red", 0.35)
        ax.scatter(
            *obstacle_m[k], color="tab:red", s=20, label=f"keep-out {keepout_radius_m:.3f} m"
        )
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    shown = [p, np.atleast_2d(target_m)]
    if obstacle_m is not None and np.all(np.isfinite(obstacle_m)):
        shown += [obstacle_m, obstacle_m[k] + keepout_radius_m * np.vstack([np.eye(3), -np.eye(3)])]
    set_equal_aspect(ax, np.vstack(shown))
    ax.set_title(title)
    ax.legend(loc="upper left", fontsize=7)
    return _save(fig, path)


def plot_states(
    path: str | Path,
    time_s: np.ndarray,
    states: np.ndarray,
    params: CrazyflieParams = DEFAULT_PARAMS,
    title: str = "",
) -> Path:
    """Position, body velocity (with its bound), roll/pitch/yaw and body rates over time."""
    fig, axes = plt.subplots(4, 1, figsize=(7, 8), sharex=True)
    euler = np.array([quat.to_euler(q) for q in states[:, QUAT]])
    blocks = [
        (states[:, POS], ("x", "y", "z"), "position (m)", None),
        (states[:, VEL], ("v_x", "v_y", "v_z"), "body velocity (m/s)", params.velocity_bound_mps),
        (np.degrees(euler), ("roll", "pitch", "yaw"), "attitude (deg)", None),
        (states[:, RATE], ("w_x", "w_y", "w_z"), "body rates (rad/s)", params.rate_bound_radps),
    ]
    for ax, (data, names, label, bound) in zip(axes, blocks, strict=True):
        for i, name in enumerate(names):
            ax.plot(time_s, data[:, i], label=name)
        if bound is not None:
            for b in (bound, -bound):
                ax.axhline(b, color="gray", ls=":", lw=1)
        ax.set_ylabel(label)
        ax.legend(loc="right", fontsize=7)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time (s)")
    axes[0].set_title(title)
    return _save(fig, path)


def plot_controls(
    path: str | Path,
    time_s: np.ndarray,
    controls_rpm: np.ndarray,
    params: CrazyflieParams = DEFAULT_PARAMS,
    title: str = "",
) -> Path:
    """Rotor speeds Omega_1..4 over time (RPM) with hover speed and U_max."""
    fig, ax = plt.subplots(figsize=(7, 3.2))
    for i in range(controls_rpm.shape[1]):
        ax.step(time_s, controls_rpm[:, i], where="post", label=f"M{i + 1}", lw=1)
    ax.axhline(params.hover_rpm, color="gray", ls="--", lw=1, label="hover")
    ax.axhline(params.rpm_max, color="k", ls=":", lw=1, label="U_max")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("rotor speed (RPM)")
    ax.set_title(title)
    ax.legend(loc="right", fontsize=7, ncol=2)
    ax.grid(alpha=0.3)
    return _save(fig, path)


def save_flight_figures(
    folder: str | Path,
    stem: str,
    time_s: np.ndarray,
    states: np.ndarray,
    controls_rpm: np.ndarray,
    target_m: np.ndarray,
    obstacle_m: np.ndarray | None,
    keepout_radius_m: float,
    params: CrazyflieParams = DEFAULT_PARAMS,
    title: str = "",
) -> list[Path]:
    """The three figures of one flight as ``<stem>_trajectory/states/rotors.png``."""
    folder = Path(folder)
    return [
        plot_trajectory_3d(
            folder / f"{stem}_trajectory.png", states, target_m, obstacle_m, keepout_radius_m, title
        ),
        plot_states(folder / f"{stem}_states.png", time_s, states, params, title),
        plot_controls(
            folder / f"{stem}_rotors.png", time_s[: len(controls_rpm)], controls_rpm, params, title
        ),  # fmt: skip
    ]


def _save(fig: plt.Figure, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
