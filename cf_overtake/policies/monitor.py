"""Knows when it does not know: the student monitor of the safety filter.

The MPC safety filter (:mod:`cf_overtake.policies.safety_filter`) hands a step to the
expert when the student's action is predicted unsafe: it guards safety, not progress. A
student that hovers half a metre from the target beside the other drone until the time
limit is never helped. The monitor adds two more reasons to hand a step to the expert,
checked every step before the safety prediction:

``ood`` (out of the training distribution)
    the student's input features, standardised with the mean and std of its training
    features (its normaliser), have a root-mean-square z-score above
    :attr:`MonitorConfig.ood_rms_z`, or one feature has |z| above
    :attr:`MonitorConfig.ood_max_z`; the expert then flies for
    :attr:`MonitorConfig.ood_hold_s` after the last such step. A non-finite feature or
    distance to the target is out of distribution too (fail safe: the expert flies).
``no_progress``
    farther than :attr:`MonitorConfig.progress_radius_m` from the target, the distance
    to it has not come down by :attr:`MonitorConfig.progress_min_m` within the last
    :attr:`MonitorConfig.progress_window_s`, or it has stayed within that radius for
    :attr:`MonitorConfig.settle_window_s` without the episode ending in success (a
    drone that oscillates about the target and never settles); the expert then flies
    for :attr:`MonitorConfig.progress_hold_s` (hysteresis), longer by
    :attr:`MonitorConfig.progress_hold_growth` at each further such hand-over of the
    episode, and the windows restart when the student gets the drone back.

The expert runs every step anyway (the filter keeps it warm), so a hand-over is seamless.
Each handed step is an intervention; the filter counts them by reason (:class:`Reason`).

The monitor reads only the observation and the distance to the target, so it is the
same for both control modes. For a student with history (``history_steps`` > 0, e.g.
the shipped attitude student's 6 steps) it scores the features of the observation now:
each remembered block is the body velocity, body rates and previous action of an
earlier observation, each scored as that observation's own when it was current, so
scoring the blocks again would add no new feature (and the filter keeps the student's
memory whole: the student sees every observation, also those the expert flies).

The features' statistics (:class:`FeatureStats`) are the student's normaliser: read
from the student itself when it exposes them, else from the student zip (its
``policy.pth`` tensors, ``torch.load(weights_only=True)``, nothing unpickled) whose
normalised first layer is the student's network (:func:`feature_stats_for`).
"""

from __future__ import annotations

import math
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass, fields
from enum import StrEnum
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from cf_overtake.envs.observation import OBS_SIZE, OBS_TARGET_REL
from cf_overtake.policies.canonical import CANONICAL_SIZE, canonical_features
from cf_overtake.policies.history import HISTORY_BLOCK
from cf_overtake.policies.student import StudentNetwork

__all__ = [
    "Reason",
    "REASONS",
    "MonitorConfig",
    "FeatureStats",
    "StudentMonitor",
    "feature_stats_for",
    "monitor_config",
]


class Reason(StrEnum):
    """Why a step was handed to the expert."""

    SAFETY = "safety"
    """The student's action was predicted unsafe (the safety filter's own check)."""
    OOD = "ood"
    """The student's features are outside its training distribution (or not finite)."""
    NO_PROGRESS = "no_progress"
    """The student made no approach to the target for a while."""


REASONS: tuple[str, ...] = tuple(r.value for r in Reason)
"""The reasons, in the order the JSON lists them."""


@dataclass(frozen=True)
class MonitorConfig:
    """The monitor's settings (the defaults are on with ``--filter``).

    A threshold or window of ``inf`` switches its trigger off; NaN or a negative value
    is refused (``ValueError`` naming the field).

    The defaults were chosen on the shipped rotor-speed student (``agents/student.zip``)
    flown alone on 300 ``mixed`` validation episodes (seeds 900000-900299, off the
    held-out 5000+; 69 808 steps, 294 successes): the RMS z-score's 99.9th percentile
    there is 3.93 (median 0.97, 99th 2.51), the largest single |z| 39 (99.9th
    percentile 12.6); the no-progress window fires in 1 of the 294 successful flights
    (after 2.2 s), the settle window in none (their longest stay within 8 cm before
    success is 98 steps, 2 s). They hold for the shipped attitude student (6 remembered
    steps) inside the filter, on 100 ``mixed`` and 100 ``full`` validation episodes
    (seeds 800-899, off the held-out 5000+): RMS z-score median 0.81-0.86, 99.9th
    percentile 3.3; out of distribution on at most 0.04 % of the steps, no progress on
    0.18-0.21 %, every episode a success.

    :param ood_rms_z: root mean square of the features' z-scores above which a step is
        out of distribution (-): 4, about the 99.9th percentile of the validation steps.
    :param ood_max_z: |z| of any one feature above which a step is out of distribution
        (-): 40, beyond every validation step.
    :param ood_hold_s: the expert keeps flying this long after the last out-of-distribution
        step (s); 0: only on those steps.
    :param progress_window_s: the no-progress window W (s).
    :param progress_min_m: the approach to the target that counts as progress within W (m).
    :param progress_radius_m: no-progress is judged only farther than this from the target
        (m): the env's success radius (5 cm) and a little more, where the last approach
        is slow by design; inside it, the settle window applies.
    :param settle_window_s: within ``progress_radius_m`` of the target this long in a row
        without the episode ending (the env's success hold is 0.2 s) counts as no
        progress too (s).
    :param progress_hold_s: how long the expert flies after a no-progress trigger (s).
    :param progress_hold_growth: each further no-progress hand-over of the same episode
        holds this many times longer (-), >= 1.
    """

    ood_rms_z: float = 4.0
    ood_max_z: float = 40.0
    ood_hold_s: float = 0.2
    progress_window_s: float = 1.5
    progress_min_m: float = 0.05
    progress_radius_m: float = 0.08
    settle_window_s: float = 2.5
    progress_hold_s: float = 1.0
    progress_hold_growth: float = 2.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"MonitorConfig.{f.name} must be a number, got {value!r}")
            value = float(value)
            if math.isnan(value) or value < 0:
                raise ValueError(f"MonitorConfig.{f.name} must be >= 0 (not NaN), got {value!r}")
            object.__setattr__(self, f.name, value)
        for name in ("ood_rms_z", "ood_max_z", "progress_window_s", "progress_min_m",
                     "settle_window_s"):  # fmt: skip
            if getattr(self, name) == 0:
                raise ValueError(f"MonitorConfig.{name} must be > 0 (inf: off), got 0")
        for name in ("ood_hold_s", "progress_radius_m", "progress_hold_s"):
            if math.isinf(getattr(self, name)):
                raise ValueError(f"MonitorConfig.{name} must be finite, got inf")
        if not 1.0 <= self.progress_hold_growth < math.inf:
            raise ValueError(
                f"MonitorConfig.progress_hold_growth must be finite and >= 1, "
                f"got {self.progress_hold_growth!r}"
            )

    @property
    def ood_enabled(self) -> bool:
        """Whether a finite feature can be out of distribution (NaN always is)."""
        return math.isfinite(self.ood_rms_z) or math.isfinite(self.ood_max_z)

    @property
    def progress_enabled(self) -> bool:
        """Whether the no-progress window is on (``settle_window_s`` apart)."""
        return math.isfinite(self.progress_window_s)


def monitor_config(value: MonitorConfig | Mapping[str, Any] | None | bool) -> MonitorConfig | None:
    """A :class:`MonitorConfig` from itself, a dict of its fields (JSON / TOML configs),
    ``True`` (the defaults), or ``None`` / ``False`` (no monitor)."""
    if value is None or value is False:
        return None
    if value is True:
        return MonitorConfig()
    if isinstance(value, MonitorConfig):
        return value
    if isinstance(value, Mapping):
        known = {f.name for f in fields(MonitorConfig)}
        unknown = sorted(set(value) - known)
        if unknown:
            raise ValueError(f"unknown monitor setting(s) {unknown}; choose from {sorted(known)}")
        return MonitorConfig(**dict(value))
    raise ValueError(
        f"monitor must be a MonitorConfig, a dict of its fields or None, got {value!r}"
    )


# ---------------------------------------------------------------- feature statistics
@dataclass(frozen=True)
class FeatureStats:
    """Mean and std of a student's training features (its normaliser).

    :param mean: per-feature mean (30 canonical features, or the 26 observation entries).
    :param std: per-feature standard deviation (as floored by the normaliser, > 0).
    :param features: ``"canonical"`` or ``"observation"`` (what the student reads).
    """

    mean: np.ndarray
    std: np.ndarray
    features: str = "canonical"

    def __post_init__(self) -> None:
        sizes = {"canonical": CANONICAL_SIZE, "observation": OBS_SIZE}
        if self.features not in sizes:
            raise ValueError(f"unknown features {self.features!r}; choose from {list(sizes)}")
        mean = np.asarray(self.mean, dtype=np.float64).ravel()
        std = np.asarray(self.std, dtype=np.float64).ravel()
        n = sizes[self.features]
        extra = mean.size - n
        if extra > 0 and extra % HISTORY_BLOCK == 0 and std.shape == mean.shape:
            # a student with history: the remembered blocks follow the features of the
            # observation now; the monitor checks those (it sees one observation)
            mean, std = mean[:n], std[:n]
        if mean.shape != (n,) or std.shape != (n,):
            raise ValueError(
                f"mean and std of {self.features} features must have {n} entries, "
                f"got {mean.shape} and {std.shape}"
            )
        if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(std)) and np.all(std > 0)):
            raise ValueError("feature mean must be finite and std finite and > 0")
        object.__setattr__(self, "mean", mean)
        object.__setattr__(self, "std", std)
        object.__setattr__(self, "_inv_std", 1.0 / std)

    def features_of(self, obs: np.ndarray) -> np.ndarray:
        """The student's input features of one observation (26,)."""
        if self.features == "canonical":
            return canonical_features(np.asarray(obs, dtype=np.float32)).astype(np.float64)
        return np.asarray(obs, dtype=np.float64).ravel()

    def z_scores(self, obs: np.ndarray) -> np.ndarray:
        """Per-feature z-scores (float64) of one observation."""
        return (self.features_of(obs) - self.mean) * self._inv_std  # type: ignore[attr-defined]

    def scores(self, obs: np.ndarray) -> tuple[float, float, int]:
        """(RMS z, max |z|, index of the max) of one observation; NaN if not finite."""
        z = self.z_scores(obs)
        if not np.all(np.isfinite(z)):
            return math.nan, math.nan, -1
        a = np.abs(z)
        i = int(np.argmax(a))
        return float(math.sqrt(float(z @ z) / z.size)), float(a[i]), i

    @classmethod
    def from_student_zip(cls, path: str | Path) -> FeatureStats:
        """The normaliser of a student zip written by :mod:`cf_overtake.distill`: the
        ``pi_features_extractor`` mean and inv_std tensors of its ``policy.pth``, read with
        ``torch.load(weights_only=True)`` (nothing unpickled)."""
        stats, _ = _read_zip(Path(path))
        return stats


def _read_zip(path: Path) -> tuple[FeatureStats, np.ndarray]:
    """The zip's normaliser and its folded first layer ``W * inv_std`` (float64), read by
    the student file's own checked loader (nothing unpickled)."""
    from cf_overtake.policies.student_file import read_student

    network, _ = read_student(path)
    stats = FeatureStats(
        network.feature_mean,
        1.0 / network.feature_inv_std,
        network.features,  # type: ignore[attr-defined]
    )
    return stats, np.asarray(network.weights[0], dtype=np.float64)


@runtime_checkable
class HasFeatureStats(Protocol):
    """A student that says what its training features were."""

    feature_stats: FeatureStats


@runtime_checkable
class HasRawNormalizer(Protocol):
    """A student network that keeps its normaliser besides the folded first layer."""

    features: str
    feature_mean: np.ndarray
    feature_inv_std: np.ndarray


@runtime_checkable
class HasFoldedNetwork(Protocol):
    """A student whose network's first layer has the normaliser folded in."""

    network: Any
    """Its actor (a :class:`~cf_overtake.policies.student.StudentNetwork`)."""


def feature_stats_for(student: Any, search: list[Path] | None = None) -> FeatureStats | None:
    """The training-feature statistics of ``student``, or None if they cannot be found.

    In order: ``student.feature_stats`` (:class:`HasFeatureStats`); the network's raw
    normaliser (:class:`HasRawNormalizer`); the student zip among ``search`` (default:
    the shipped students in ``agents/``) whose first layer, normalised, is the network's
    first layer (a :class:`~cf_overtake.policies.student.StudentNetwork` folds the
    normaliser into it: ``W / std``).
    """
    if isinstance(student, HasFeatureStats):
        return student.feature_stats
    if not isinstance(student, HasFoldedNetwork):
        return None
    network = student.network
    if isinstance(network, HasRawNormalizer):
        inv_std = np.asarray(network.feature_inv_std, dtype=np.float64)
        return FeatureStats(network.feature_mean, 1.0 / inv_std, network.features)
    if not isinstance(network, StudentNetwork):
        return None
    w0 = np.asarray(network.weights[0], dtype=np.float64)
    features = network.features
    if search is None:
        from cf_overtake.policies.agents import agents_dir

        try:
            search = sorted(agents_dir().glob("*.zip"))
        except FileNotFoundError:
            search = []
    for path in search:
        try:
            stats, folded = _read_zip(Path(path))
        except (OSError, KeyError, ValueError, RuntimeError, zipfile.BadZipFile):
            continue
        if (
            stats.features == features
            and folded.shape == w0.shape
            and np.allclose(folded, w0, rtol=1e-4, atol=1e-5)
        ):
            return stats
    return None


# ---------------------------------------------------------------- the monitor
class StudentMonitor:
    """Per-episode state of the two triggers (see the module docstring).

    :param config: the settings.
    :param stats: the student's feature statistics (None: only non-finite features count
        as out of distribution).
    :param control_dt_s: the control period (s): the windows and holds become steps.
    """

    def __init__(
        self, config: MonitorConfig, stats: FeatureStats | None, control_dt_s: float
    ) -> None:
        if not (math.isfinite(control_dt_s) and control_dt_s > 0):
            raise ValueError(f"control_dt_s must be > 0 seconds, got {control_dt_s!r}")
        self.config, self.stats = config, stats

        def steps(seconds: float) -> int:
            return int(math.ceil(seconds / control_dt_s - 1e-9)) if math.isfinite(seconds) else 0

        self._ood_hold = steps(config.ood_hold_s)
        self._window = steps(config.progress_window_s)
        self._settle = steps(config.settle_window_s)
        self._progress_hold = steps(config.progress_hold_s)
        self.reset()

    def reset(self) -> None:
        """A new episode."""
        self.step = 0
        self._ood_until = 0  # the expert flies while step < this (out of distribution)
        self._progress_until = 0  # ... (no progress)
        self._anchor_step, self._anchor_m = 0, math.inf
        self._inside_since: int | None = None  # first step of this stay within the radius
        self.no_progress_triggers = 0
        self.scores: dict[str, float] = {}

    @property
    def handing_over(self) -> bool:
        """Whether the monitor holds the expert in control (before the next update)."""
        return self.step < max(self._ood_until, self._progress_until)

    def update(self, obs: np.ndarray) -> Reason | None:
        """The reason this step goes to the expert, or None (the student may fly, if safe).

        Call once per control step with the observation the policies act on.
        """
        cfg, k = self.config, self.step
        obs = np.asarray(obs)
        distance = (
            float(np.linalg.norm(obs[OBS_TARGET_REL])) if obs.shape == (OBS_SIZE,) else math.nan
        )
        if self.stats is not None and obs.shape == (OBS_SIZE,):
            rms, top, index = self.stats.scores(obs)
        else:
            finite = obs.shape == (OBS_SIZE,) and bool(np.all(np.isfinite(obs)))
            rms, top, index = (0.0, 0.0, -1) if finite else (math.nan, math.nan, -1)
        self.scores = {"ood_rms_z": rms, "ood_max_z": top, "ood_feature": index,
                       "distance_to_target_m": distance}  # fmt: skip
        if not (math.isfinite(rms) and math.isfinite(top) and math.isfinite(distance)):
            ood = True  # fail safe
        else:
            ood = rms > cfg.ood_rms_z or top > cfg.ood_max_z
        if ood:
            self._ood_until = max(self._ood_until, k + max(self._ood_hold, 1))
        if math.isfinite(distance):
            self._progress(k, distance)
        self.step = k + 1
        if k < self._ood_until:
            return Reason.OOD
        if k < self._progress_until:
            return Reason.NO_PROGRESS
        return None

    def _progress(self, k: int, distance: float) -> None:
        """The no-progress bookkeeping of step ``k`` (distance to the target, m)."""
        cfg = self.config
        inside = distance <= cfg.progress_radius_m
        if k < max(self._ood_until, self._progress_until):
            # the expert flies: the windows restart on the student's first step back
            self._anchor_step, self._anchor_m, self._inside_since = k + 1, distance, None
            return
        if inside:
            self._inside_since = k if self._inside_since is None else self._inside_since
        else:
            self._inside_since = None
        stalled = False
        if inside or distance <= self._anchor_m - cfg.progress_min_m:
            self._anchor_step, self._anchor_m = k, distance  # progress: the window restarts
        elif cfg.progress_enabled and k - self._anchor_step >= self._window:
            stalled = True
        unsettled = (
            inside
            and math.isfinite(cfg.settle_window_s)
            and self._inside_since is not None
            and k - self._inside_since >= self._settle
        )
        if stalled or unsettled:
            growth = cfg.progress_hold_growth**self.no_progress_triggers
            self._progress_until = k + max(1, int(round(self._progress_hold * growth)))
            self.no_progress_triggers += 1
            self._anchor_step, self._anchor_m, self._inside_since = k, distance, None
