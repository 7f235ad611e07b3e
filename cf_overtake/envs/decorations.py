"""What the policy knows, drawn in the scene: markers added to a rendered frame only.

Decorations are extra geoms appended to the ``mjvScene`` after ``mjv_updateScene``
(or handed to Gymnasium's window viewer as markers), so the physics never sees them:
the flown trail, the target with a drop line to the floor, the obstacle's keep-out
sphere, and a policy's plan (its N + 1 predicted positions) and the obstacle positions
it predicts over the horizon.

:class:`FlightMarks` remembers what to draw (the trail grows with each rendered frame;
the plan is whatever the caller showed last); :func:`decoration_markers` turns it into
:class:`Marker` s; :func:`add_to_scene` writes them into a scene. Trail and plan are
GL lines, the keep-out is the model's own sphere made more visible.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

__all__ = [
    "Decorations",
    "FlightMarks",
    "Marker",
    "PLAN_RGBA",
    "TRAIL_RGBA",
    "OBSTACLE_PLAN_RGBA",
    "decoration_markers",
    "add_to_scene",
    "restyle_keepout",
    "plan_positions",
]

Rgba = tuple[float, float, float, float]

TRAIL_RGBA: Rgba = (0.15, 0.45, 1.0, 0.9)
"""The flown trail: the ego's blue."""
PLAN_RGBA: Rgba = (1.0, 0.8, 0.0, 1.0)
"""The plan: saturated yellow, a colour nothing else in the scene has (tests count it)."""
OBSTACLE_PLAN_RGBA: Rgba = (1.0, 0.1, 0.55, 0.55)
"""The obstacle positions the policy predicts: magenta, fading along the horizon."""
TARGET_RGBA: Rgba = (0.1, 0.75, 0.2, 0.9)
KEEPOUT_RGBA: Rgba = (0.9, 0.2, 0.1, 0.22)

_SPHERE = mujoco.mjtGeom.mjGEOM_SPHERE
_LINE = mujoco.mjtGeom.mjGEOM_LINE
_CYLINDER = mujoco.mjtGeom.mjGEOM_CYLINDER
_IDENTITY = np.eye(3).ravel()


@dataclass(frozen=True)
class Decorations:
    """Which decorations to draw, and how thick (m).

    :param trail: the ego's flown path.
    :param target: a drop line from the target to the floor and a ring on the floor.
    :param keepout: the obstacle's keep-out sphere, more visible than the model's own.
    :param plan: the plan last shown (:meth:`FlightMarks.show_plan`).
    :param obstacle_plan: the predicted obstacle positions last shown.
    :param text: time, separation and compute time written on rgb frames.
    :param trail_spacing_m: least distance between two stored trail points (m).
    :param line_px: width of the trail and plan lines (pixels; GL lines, ~10x cheaper to
        draw in software than capsules).
    :param point_radius_m: radius of the plan's stage markers (m).
    """

    trail: bool = True
    target: bool = True
    keepout: bool = True
    plan: bool = True
    obstacle_plan: bool = True
    text: bool = True
    trail_spacing_m: float = 0.015
    line_px: float = 4.0
    point_radius_m: float = 0.005

    @classmethod
    def coerce(cls, value: bool | Decorations | None) -> Decorations | None:
        """``True`` → all on, ``False`` / ``None`` → off (None), a ``Decorations`` as is."""
        if value is None or value is False:
            return None
        if value is True:
            return cls()
        if isinstance(value, cls):
            return value
        raise TypeError(f"decorations must be a bool or a Decorations, got {value!r}")


@dataclass(frozen=True)
class Marker:
    """One extra geom: MuJoCo geom type, size (m), centre (m), rotation (9), colour."""

    type: int
    size: tuple[float, float, float]
    pos: np.ndarray
    mat: np.ndarray
    rgba: Rgba
    emission: float = 0.0


@dataclass
class FlightMarks:
    """What an episode has shown so far: trail points, the last plan and compute time.

    :param keepout_radius_m: radius of the keep-out sphere (m).
    """

    keepout_radius_m: float
    trail_m: list[np.ndarray] = field(default_factory=list)
    plan_m: np.ndarray | None = None
    obstacle_plan_m: np.ndarray | None = None
    compute_ms: float = float("nan")
    label: str = ""
    _last_time_s: float = -math.inf

    def reset(self) -> None:
        """Forget the episode (the trail and the plan)."""
        self.trail_m.clear()
        self.plan_m = self.obstacle_plan_m = None
        self.compute_ms = float("nan")
        self._last_time_s = -math.inf

    def observe(self, time_s: float, ego_m: np.ndarray, spacing_m: float) -> None:
        """Record the ego position at simulated time ``time_s`` (s); time running back
        (a reset) starts a new episode."""
        if time_s < self._last_time_s:
            self.reset()
        self._last_time_s = time_s
        p = np.array(ego_m, dtype=float)
        if not self.trail_m or np.linalg.norm(p - self.trail_m[-1]) >= spacing_m:
            self.trail_m.append(p)

    def show_plan(
        self,
        plan_m: np.ndarray | None,
        obstacle_plan_m: np.ndarray | None = None,
        compute_ms: float = float("nan"),
        label: str = "",
    ) -> None:
        """The policy's predicted positions (K, 3) and the obstacle's (K', 3) (m), and
        the compute time of the action (ms); None draws nothing."""
        self.plan_m = _positions_or_none(plan_m, "plan_m")
        self.obstacle_plan_m = _positions_or_none(obstacle_plan_m, "obstacle_plan_m")
        self.compute_ms = float(compute_ms)
        self.label = label


def plan_positions(plan_states: np.ndarray | None) -> np.ndarray | None:
    """Positions (N+1, 3) of a policy's ``diagnostics.plan_states`` (m).

    Both plan layouts start with the world position: the 13-state zeta (p, q, v, w) of
    a rotor-speed plan and the attitude model's (p, v world, roll, pitch, yaw).
    """
    if plan_states is None:
        return None
    states = np.asarray(plan_states, dtype=float)
    if states.ndim != 2 or states.shape[1] < 3:
        raise ValueError(f"plan_states must be (N+1, nx >= 3), got {states.shape}")
    return states[:, :3]


def decoration_markers(
    deco: Decorations, marks: FlightMarks, ego_m: np.ndarray, target_m: np.ndarray
) -> list[Marker]:
    """The markers of one frame (the keep-out is the model's own sphere, restyled by
    :func:`restyle_keepout`)."""
    out: list[Marker] = []
    w, r = deco.line_px, deco.point_radius_m
    if deco.trail and len(marks.trail_m) > 1:
        out += _polyline([*marks.trail_m, np.asarray(ego_m, float)], w, TRAIL_RGBA)
    if deco.target:
        t = np.asarray(target_m, dtype=float)
        floor = np.array([t[0], t[1], 0.001])
        out += _polyline([t, floor], 0.5 * w, TARGET_RGBA)
        out.append(Marker(_CYLINDER, (0.05, 0.05, 0.001), floor, _IDENTITY, TARGET_RGBA))
    if deco.obstacle_plan and marks.obstacle_plan_m is not None:
        n = len(marks.obstacle_plan_m)
        for k, p in enumerate(marks.obstacle_plan_m[1::2], start=1):  # every other stage
            alpha = OBSTACLE_PLAN_RGBA[3] * (1.0 - 0.6 * 2 * k / n)
            rgba = (*OBSTACLE_PLAN_RGBA[:3], alpha)
            out.append(Marker(_SPHERE, (1.6 * r,) * 3, p, _IDENTITY, rgba, emission=0.5))
    if deco.plan and marks.plan_m is not None and len(marks.plan_m) > 1:
        out += _polyline(list(marks.plan_m), w, PLAN_RGBA, emission=0.8)
        for p in marks.plan_m[2::2]:  # every other stage: a sphere costs ~0.1 ms to draw
            out.append(Marker(_SPHERE, (r,) * 3, p, _IDENTITY, PLAN_RGBA, emission=0.8))
    return out


def restyle_keepout(scene: mujoco.MjvScene, keepout_geom: int) -> None:
    """Make the model's keep-out sphere more visible in this frame (scene only)."""
    for i in range(scene.ngeom):
        g = scene.geoms[i]
        if g.objtype == mujoco.mjtObj.mjOBJ_GEOM and g.objid == keepout_geom:
            g.rgba[:] = KEEPOUT_RGBA
            return


def add_to_scene(scene: mujoco.MjvScene, markers: list[Marker]) -> int:
    """Append the markers to ``scene`` (after ``update_scene``); returns how many fit
    (the rest are dropped once ``scene.maxgeom`` is reached)."""
    added = 0
    for m in markers:
        if scene.ngeom >= scene.maxgeom:
            break
        geom = scene.geoms[scene.ngeom]
        mujoco.mjv_initGeom(geom, m.type, np.asarray(m.size), m.pos, m.mat, np.asarray(m.rgba))
        geom.emission = m.emission
        scene.ngeom += 1
        added += 1
    return added


def _polyline(
    points: list[np.ndarray], width_px: float, rgba: Rgba, emission: float = 0.0
) -> list[Marker]:
    """GL line segments through ``points`` (what ``mjv_connector`` makes), as markers."""
    out = []
    scratch = mujoco.MjvGeom()
    for a, b in zip(points[:-1], points[1:], strict=True):
        a, b = np.asarray(a, float), np.asarray(b, float)
        if np.linalg.norm(b - a) < 1e-9:
            continue
        mujoco.mjv_connector(scratch, _LINE, width_px, a, b)
        size = (float(scratch.size[0]), float(scratch.size[1]), float(scratch.size[2]))
        out.append(
            Marker(_LINE, size, scratch.pos.copy(), scratch.mat.ravel().copy(), rgba, emission)
        )
    return out


def _positions_or_none(value: np.ndarray | None, name: str) -> np.ndarray | None:
    if value is None:
        return None
    p = np.asarray(value, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"{name} must be (K, 3) positions in m, got {p.shape}")
    return p
