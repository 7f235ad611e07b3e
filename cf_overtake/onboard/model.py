"""What the on-board C is generated from: the student's layers, its normaliser, its
inputs, and the constants of the map to ``send_setpoint`` (read from the package).

:func:`load_onboard_model` reads a student zip through the safe loader
(:func:`cf_overtake.policies.student_file.read_student_weights`: JSON description,
``torch.load(weights_only=True)``) and refuses what the C cannot fly: a rotor-speed
student (the on-board path sends attitude setpoints) or a file whose inputs or network
are not the ones this code knows.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cf_overtake.envs.actions import ControlMode
from cf_overtake.params import DEFAULT_FIRMWARE, DEFAULT_PARAMS, CrazyflieParams, FirmwareParams
from cf_overtake.policies.student import FEATURE_SIZES
from cf_overtake.policies.student_file import StudentFileError, read_student_weights

__all__ = ["OnboardExportError", "OnboardModel", "load_onboard_model"]


class OnboardExportError(ValueError):
    """A student the on-board export cannot turn into C (one line naming why and what to do)."""


@dataclass(frozen=True)
class OnboardModel:
    """The actor to export, as the torch student computes it.

    :param weights: (out, in) float32 matrices, first layer to the action head.
    :param biases: matching float32 biases.
    :param mean: the normaliser's mean of the inputs (float32, input size).
    :param inv_std: its inverse standard deviation (float32, input size).
    :param features: ``"canonical"`` or ``"observation"`` (the first inputs).
    :param history_steps: remembered steps H (10 inputs each after the features).
    :param params: the drone model (its maximum collective thrust, N).
    :param firmware: the firmware's thrust-command scale and clip.
    :param source: where it came from (for the generated files' header).
    """

    weights: tuple[np.ndarray, ...]
    biases: tuple[np.ndarray, ...]
    mean: np.ndarray
    inv_std: np.ndarray
    features: str
    history_steps: int = 0
    params: CrazyflieParams = DEFAULT_PARAMS
    firmware: FirmwareParams = DEFAULT_FIRMWARE
    source: str = ""

    def __post_init__(self) -> None:
        if self.features not in FEATURE_SIZES:
            raise OnboardExportError(
                f"unknown student features {self.features!r}; the export knows "
                f"{sorted(FEATURE_SIZES)}"
            )
        from cf_overtake.policies.history import HISTORY_BLOCK, check_history_steps

        h = check_history_steps(self.history_steps)
        if h > 255:  # pragma: no cover - check_history_steps caps it far below
            raise OnboardExportError("the ring buffer index is a uint8: at most 255 steps")
        ws = tuple(np.ascontiguousarray(w, dtype=np.float32) for w in self.weights)
        bs = tuple(np.ascontiguousarray(b, dtype=np.float32).ravel() for b in self.biases)
        n_in = FEATURE_SIZES[self.features] + HISTORY_BLOCK * h
        mean = np.ascontiguousarray(self.mean, dtype=np.float32).ravel()
        inv_std = np.ascontiguousarray(self.inv_std, dtype=np.float32).ravel()
        if mean.shape != (n_in,) or inv_std.shape != (n_in,):
            raise OnboardExportError(
                f"the normaliser has {mean.size} / {inv_std.size} entries, the inputs "
                f"{n_in} ({self.features} features, {h} remembered steps)"
            )
        if not ws or len(ws) != len(bs):
            raise OnboardExportError("need one bias per weight matrix and at least one layer")
        width = n_in
        for i, (w, b) in enumerate(zip(ws, bs, strict=True)):
            if w.ndim != 2 or w.shape[1] != width or b.shape != (w.shape[0],):
                raise OnboardExportError(
                    f"layer {i}: weight {w.shape} / bias {b.shape} do not chain from {width}"
                )
            if w.shape[0] > 65535:
                raise OnboardExportError(f"layer {i} is {w.shape[0]} wide; at most 65535")
            width = w.shape[0]
        if width != 4:
            raise OnboardExportError(f"the last layer must give 4 actions, gives {width}")
        arrays = (*ws, *bs, mean, inv_std)
        if not all(np.all(np.isfinite(a)) for a in arrays):
            raise OnboardExportError("the student has non-finite weights: retrain it")
        object.__setattr__(self, "weights", ws)
        object.__setattr__(self, "biases", bs)
        object.__setattr__(self, "mean", mean)
        object.__setattr__(self, "inv_std", inv_std)
        object.__setattr__(self, "history_steps", h)

    @property
    def input_size(self) -> int:
        """Entries of the network's input: the features and the history blocks."""
        return int(self.mean.size)

    @property
    def hidden_sizes(self) -> tuple[int, ...]:
        """Widths of the hidden (tanh) layers."""
        return tuple(int(w.shape[0]) for w in self.weights[:-1])

    @property
    def n_parameters(self) -> int:
        """Weights and biases of the layers (the normaliser apart)."""
        return int(sum(w.size + b.size for w, b in zip(self.weights, self.biases, strict=True)))

    @property
    def multiply_adds(self) -> int:
        """Multiply-adds of one forward pass (the layers' weights)."""
        return int(sum(w.size for w in self.weights))


def load_onboard_model(
    path: str | Path,
    *,
    params: CrazyflieParams = DEFAULT_PARAMS,
    firmware: FirmwareParams = DEFAULT_FIRMWARE,
) -> OnboardModel:
    """The on-board model of the student zip at ``path``, read without unpickling.

    :param params: the drone model whose maximum thrust scales the thrust action.
    :param firmware: the firmware whose thrust command the setpoint uses.
    :raises OnboardExportError: a rotor-speed student, or a file the safe loader refuses
        (unexpected inputs, members or tensors), in one line.
    :raises FileNotFoundError: no file at ``path``.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no student at {path}: give a student zip (agents/*.zip)")
    try:
        description, tensors = read_student_weights(path)
    except StudentFileError as e:
        raise OnboardExportError(f"cannot export {path}: {e}") from None
    if description.control != ControlMode.ATTITUDE.value:
        raise OnboardExportError(
            f"{path} is a {description.control!r} student; the on-board policy sends "
            f"send_setpoint's attitude commands: export an {ControlMode.ATTITUDE.value!r} "
            "student (e.g. agents/student_attitude.zip)"
        )
    layers = [f"mlp_extractor.policy_net.{2 * i}" for i in range(len(description.hidden_sizes))]
    layers.append("action_net")
    return OnboardModel(
        weights=tuple(tensors[f"{name}.weight"] for name in layers),
        biases=tuple(tensors[f"{name}.bias"] for name in layers),
        mean=tensors["pi_features_extractor.mean"],
        inv_std=tensors["pi_features_extractor.inv_std"],
        features=description.features,
        history_steps=description.history_steps,
        params=params,
        firmware=firmware,
        source=path.name,
    )
