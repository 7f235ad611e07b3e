"""Flight telemetry: the per-tick flight log (NPZ and CSV), the live terminal line, figures.

One :class:`TickRecord` per control tick (50 Hz). Columns, with units:

================== ===== ====================================================
column             unit  meaning
================== ===== ====================================================
t_s                s     link clock since the start of the flight loop
phase              -     takeoff / policy / land / blind_land
state_*            SI    estimate used this tick (13: p m, q, v_body m/s, w rad/s)
true_*             SI    simulator only: the true state (nan on the radio)
setpoint_*         -     roll deg, pitch deg, yaw-rate deg/s, thrust cmd as sent
action_*           -     the policy's action in [-1, 1] (nan outside the policy)
obstacle_*         m     the obstacle the policy saw (world): measured with an obstacle
                         drone, planned without
obstacle_vel_*     m/s   ... its velocity (world)
obstacle_planned_* m     where the scenario's path had it
obstacle_true_*    m     simulator only: the obstacle drone's true position (nan otherwise)
obstacle_measured  -     1 if the obstacle was a drone's estimate
obstacle_age_ms    ms    age of the obstacle drone's estimate (0 for a plan)
obstacle_tracking_error_m m  measured - planned obstacle position (0 for a plan)
dist_target_m      m     distance of the estimate to the target
dist_obstacle_m    m     centre distance of the estimate to the obstacle
compute_ms         ms    policy compute time (nan outside the policy)
overrun            -     1 if the previous plan's control was sent instead
estimate_age_ms    ms    age of the last fresh estimate
latency_ms         ms    link round-trip latency (nan if unknown)
packet_loss        -     link packet loss 0..1 (nan if unknown)
safety             -     the supervisor's action this tick
================== ===== ====================================================
"""

from __future__ import annotations

import csv
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import numpy as np

__all__ = ["TickRecord", "FlightLog", "LiveView", "plot_flight"]

_STATE_NAMES = ("x", "y", "z", "qw", "qx", "qy", "qz", "vx", "vy", "vz", "wx", "wy", "wz")
_SETPOINT_NAMES = ("roll_deg", "pitch_deg", "yaw_rate_dps", "thrust_cmd")


@dataclass
class TickRecord:
    """One control tick of the flight (see the module table for units)."""

    t_s: float
    phase: str
    state: np.ndarray
    setpoint: tuple[float, float, float, int] | None
    obstacle_m: np.ndarray
    dist_target_m: float
    dist_obstacle_m: float
    safety: str = "continue"
    action: np.ndarray | None = None
    compute_ms: float = float("nan")
    overrun: bool = False
    estimate_age_ms: float = float("nan")
    latency_ms: float = float("nan")
    packet_loss: float = float("nan")
    true_state: np.ndarray | None = None
    obstacle_view: Any = None
    """The :class:`~cf_overtake.hardware.obstacle_drone.ObstacleView` of the tick."""


@dataclass
class FlightLog:
    """All ticks of one flight, plus what the flight was (metadata)."""

    records: list[TickRecord] = field(default_factory=list)
    metadata: dict[str, str | float | int] = field(default_factory=dict)

    def append(self, record: TickRecord) -> None:
        """Add one tick."""
        self.records.append(record)

    def __len__(self) -> int:
        return len(self.records)

    def arrays(self) -> dict[str, np.ndarray]:
        """Column name -> array over the ticks (see the module table)."""
        n = len(self.records)
        nan4 = np.full(4, np.nan)
        nan13 = np.full(13, np.nan)
        out: dict[str, np.ndarray] = {
            "t_s": np.array([r.t_s for r in self.records], dtype=float),
            "phase": np.array([r.phase for r in self.records], dtype=str),
            "safety": np.array([r.safety for r in self.records], dtype=str),
        }
        states = np.array([r.state for r in self.records]).reshape(n, 13)
        truth = np.array(
            [nan13 if r.true_state is None else r.true_state for r in self.records]
        ).reshape(n, 13)
        setpoints = np.array(
            [nan4 if r.setpoint is None else np.array(r.setpoint, float) for r in self.records]
        ).reshape(n, 4)
        actions = np.array([nan4 if r.action is None else r.action for r in self.records]).reshape(
            n, 4
        )
        obstacles = np.array([r.obstacle_m for r in self.records]).reshape(n, 3)
        for i, name in enumerate(_STATE_NAMES):
            out[f"state_{name}"] = states[:, i]
            out[f"true_{name}"] = truth[:, i]
        for i, name in enumerate(_SETPOINT_NAMES):
            out[f"setpoint_{name}"] = setpoints[:, i]
        for i in range(4):
            out[f"action_{i}"] = actions[:, i]
        for i, axis in enumerate("xyz"):
            out[f"obstacle_{axis}"] = obstacles[:, i]
        out.update(self._obstacle_columns())
        for name in (
            "dist_target_m",
            "dist_obstacle_m",
            "compute_ms",
            "estimate_age_ms",
            "latency_ms",
            "packet_loss",
        ):
            out[name] = np.array([getattr(r, name) for r in self.records], dtype=float)
        out["overrun"] = np.array([r.overrun for r in self.records], dtype=bool)
        return out

    def _obstacle_columns(self) -> dict[str, np.ndarray]:
        n, nan3 = len(self.records), np.full(3, np.nan)
        views = [r.obstacle_view for r in self.records]

        def stack(get: Any) -> np.ndarray:
            rows = [nan3 if v is None or get(v) is None else get(v) for v in views]
            return np.array(rows, dtype=float).reshape(n, 3)

        out: dict[str, np.ndarray] = {}
        for name, get in (
            ("obstacle_vel", lambda v: v.velocity_mps),
            ("obstacle_planned", lambda v: v.planned_m),
            ("obstacle_true", lambda v: v.true_m),
        ):
            columns = stack(get)
            for i, axis in enumerate("xyz"):
                out[f"{name}_{axis}"] = columns[:, i]
        out["obstacle_measured"] = np.array([v is not None and v.measured for v in views])
        out["obstacle_age_ms"] = np.array(
            [np.nan if v is None else 1e3 * v.age_s for v in views], dtype=float
        )
        out["obstacle_tracking_error_m"] = np.array(
            [np.nan if v is None else v.tracking_error_m for v in views], dtype=float
        )
        return out

    def save(self, directory: Path, stem: str = "flight") -> dict[str, Path]:
        """Write ``stem.npz`` and ``stem.csv`` into directory; returns their paths."""
        directory.mkdir(parents=True, exist_ok=True)
        columns = self.arrays()
        npz_path = directory / f"{stem}.npz"
        meta = {f"meta_{k}": np.array(v) for k, v in self.metadata.items()}
        np.savez_compressed(npz_path, **columns, **meta)
        csv_path = directory / f"{stem}.csv"
        with csv_path.open("w", newline="") as handle:
            writer = csv.writer(handle)
            names = list(columns)
            writer.writerow(names)
            for i in range(len(self.records)):
                writer.writerow([_fmt(columns[name][i]) for name in names])
        return {"npz": npz_path, "csv": csv_path}


def _fmt(value: object) -> str:
    if isinstance(value, float | np.floating):
        return "" if math.isnan(value) else f"{float(value):.6g}"
    if isinstance(value, np.bool_ | bool):
        return str(int(value))
    return str(value)


class LiveView:
    """A one-line live terminal view, redrawn at most ``rate_hz`` times a second.

    :param stream: where to draw (stderr by default, so ``--json -`` stays clean).
    :param rate_hz: redraw rate (Hz).
    :param enabled: draw at all.
    """

    def __init__(
        self, stream: TextIO | None = None, rate_hz: float = 5.0, enabled: bool = True
    ) -> None:
        self._stream = stream or sys.stderr
        self._period_s = 1.0 / rate_hz
        self._last_s = -math.inf
        self._enabled = enabled
        self._drawn = False

    def update(self, record: TickRecord) -> None:
        """Redraw the line from this tick if it is time to."""
        if not self._enabled:
            return
        now = time.monotonic()
        if now - self._last_s < self._period_s:
            return
        self._last_s = now
        p = record.state[:3]
        safety = "" if record.safety == "continue" else record.safety
        sp = (
            ""
            if record.setpoint is None
            else "sp=({:+.1f},{:+.1f},{:+.0f},{})".format(*record.setpoint)
        )
        line = (
            f"t={record.t_s:6.2f}s {record.phase:<10} p=({p[0]:+.2f},{p[1]:+.2f},{p[2]:+.2f})m "
            f"target {record.dist_target_m:.2f}m obstacle {record.dist_obstacle_m:.2f}m "
            f"compute {_ms(record.compute_ms)} latency {_ms(record.latency_ms)} "
            f"loss {_pct(record.packet_loss)} {sp} {safety}"
        )
        self._stream.write("\r" + line.ljust(160)[:160])
        self._stream.flush()
        self._drawn = True

    def close(self) -> None:
        """End the live line."""
        if self._drawn:
            self._stream.write("\n")
            self._stream.flush()
            self._drawn = False


def _ms(value: float) -> str:
    return "   -  " if math.isnan(value) else f"{value:5.1f}ms"


def _pct(value: float) -> str:
    return "  - " if math.isnan(value) else f"{100 * value:3.0f}%"


def plot_flight(log: FlightLog, path: Path, title: str = "") -> Path:
    """Figure of a flight: the path (top view and height), distances, compute time, thrust."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    c = log.arrays()
    t = c["t_s"]
    fig, axes = plt.subplots(2, 3, figsize=(15, 8))
    ax = axes[0, 0]
    ax.plot(c["state_x"], c["state_y"], label="estimate")
    if np.any(np.isfinite(c["true_x"])):
        ax.plot(c["true_x"], c["true_y"], "--", label="true (sim)")
    measured = bool(np.any(c["obstacle_measured"]))
    ax.plot(
        c["obstacle_x"],
        c["obstacle_y"],
        "r:",
        label="obstacle (measured)" if measured else "obstacle path",
    )
    if measured:
        ax.plot(
            c["obstacle_planned_x"],
            c["obstacle_planned_y"],
            "m--",
            lw=0.8,
            label="obstacle planned",
        )
    ax.plot(
        c["obstacle_x"][-1:], c["obstacle_y"][-1:], "ro", ms=8, mfc="none", label="obstacle (end)"
    )
    target = log.metadata.get("target_m")
    if isinstance(target, str):
        tx, ty, _ = (float(v) for v in target.split(","))
        ax.plot([tx], [ty], "gx", ms=10, label="target")
    ax.set(xlabel="x (m)", ylabel="y (m)", title="top view", aspect="equal")
    ax.legend(fontsize=8)
    ax = axes[0, 1]
    ax.plot(t, c["state_z"], label="z estimate")
    if np.any(np.isfinite(c["true_z"])):
        ax.plot(t, c["true_z"], "--", label="z true")
    ax.set(xlabel="t (s)", ylabel="height (m)", title="height")
    ax.legend(fontsize=8)
    ax = axes[0, 2]
    ax.plot(t, c["dist_target_m"], label="to target")
    ax.plot(t, c["dist_obstacle_m"], label="to obstacle")
    ax.set(xlabel="t (s)", ylabel="distance (m)", title="distances")
    ax.legend(fontsize=8)
    ax = axes[1, 0]
    ax.plot(t, c["compute_ms"], ".", ms=2)
    ax.set(xlabel="t (s)", ylabel="ms", title="policy compute time")
    ax = axes[1, 1]
    for name in ("roll_deg", "pitch_deg"):
        ax.plot(t, c[f"setpoint_{name}"], label=name)
    ax.set(xlabel="t (s)", ylabel="deg", title="attitude setpoint")
    ax.legend(fontsize=8)
    ax = axes[1, 2]
    ax.plot(t, c["setpoint_thrust_cmd"])
    ax.set(xlabel="t (s)", ylabel="command (0..65535)", title="thrust setpoint")
    fig.suptitle(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
