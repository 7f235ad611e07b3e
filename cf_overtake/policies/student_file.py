"""The student file: an SB3 PPO zip that also carries a plain-JSON description, so that
it loads without unpickling anything.

A student zip written by :mod:`cf_overtake.distill` is what ``PPO.save`` writes (so
``PPO.load`` opens it and PPO can fine-tune it) plus one more member,
:data:`DESCRIPTION_MEMBER`, a JSON object that describes the network::

    {
      "format": "cf_overtake_student",
      "format_version": 1,
      "inputs": {"observation_size": 26, "features": "canonical", "history_steps": 0},
      "normalizer": {"type": "mean_inv_std", "size": 30},
      "actor": {"hidden_sizes": [256, 256], "activation": "tanh", "outputs": 4},
      "critic": {"hidden_sizes": [256, 256]},
      "control": "rotor_speeds",
      "env_options": {"action_delay_steps": 1, ...}
    }

:func:`read_student` opens the zip with :mod:`zipfile`, reads that description and the
weights (``policy.pth``, a torch state dict) with ``torch.load(weights_only=True)``, and
builds the NumPy :class:`~cf_overtake.policies.student.StudentNetwork` from the tensors.
It never calls ``PPO.load`` and never unpickles the zip's ``data`` (SB3 stores pickles
there, which run code when loaded). The members, the tensor names, their shapes and
dtypes must all be what the description says; anything else is refused in one line
(:class:`StudentFileError`).

A stable-baselines3 zip without the description (a foreign file, or a student from
before the description existed) loads only with ``trust_pickle=True``
(``--trust-pickled-student``): that runs ``PPO.load``, i.e. code stored in the file.
``python -m cf_overtake.policies.student_file add-description FILE.zip`` adds the
description to such a file once (it too runs ``PPO.load``: only for files you trust).
"""

from __future__ import annotations

import argparse
import io
import json
import os
import sys
import tempfile
import zipfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cf_overtake.envs.observation import OBS_SIZE
from cf_overtake.policies.history import HISTORY_BLOCK, MAX_HISTORY_STEPS, extended_size
from cf_overtake.policies.student import FEATURE_SIZES, STUDENT_META_KEY, StudentNetwork

__all__ = [
    "DESCRIPTION_MEMBER",
    "FORMAT",
    "FORMAT_VERSION",
    "KNOWN_HISTORY_STEPS",
    "StudentFileError",
    "StudentDescription",
    "describe_model",
    "write_description",
    "save_student",
    "read_description",
    "read_student",
    "read_student_weights",
    "add_description",
]

DESCRIPTION_MEMBER = "cf_overtake_student.json"
"""The zip member holding the plain-JSON description of the student."""

FORMAT = "cf_overtake_student"
"""The description's ``format`` field."""

FORMAT_VERSION = 1
"""The description format this code writes and reads (a newer one is refused)."""

WEIGHTS_MEMBER = "policy.pth"
"""SB3's member with the policy's state dict (the only one :func:`read_student` loads)."""

SB3_MEMBERS = frozenset(
    {
        "data",
        "pytorch_variables.pth",
        "policy.pth",
        "policy.optimizer.pth",
        "_stable_baselines3_version",
        "system_info.txt",
    }
)
"""The members ``PPO.save`` writes; a student zip may hold these and the description."""

KNOWN_HISTORY_STEPS = tuple(range(MAX_HISTORY_STEPS + 1))
"""Observation-history lengths (control steps) this code's students can read."""

ACTIVATIONS = ("tanh",)
"""Hidden activations the NumPy forward pass implements."""

ACTION_SIZE = 4
"""The student's outputs: one normalised action."""

MAX_DESCRIPTION_BYTES = 1 << 20
"""Largest description accepted (bytes)."""

MAX_WEIGHTS_BYTES = 256 << 20
"""Largest ``policy.pth`` accepted (bytes, uncompressed)."""

_EXTRACTORS = ("features_extractor", "pi_features_extractor", "vf_features_extractor")
"""The names under which SB3 stores a shared features extractor (the same tensors)."""

_TRUST_HINT = (
    "a stable-baselines3 zip from elsewhere loads with --trust-pickled-student "
    "(trust_pickle=True), which runs code stored in the file: only for files you trust"
)


class StudentFileError(ValueError):
    """A student file that cannot be loaded safely (a one-line message naming why)."""


@dataclass(frozen=True)
class StudentDescription:
    """What a student zip's JSON member says about the network and what it was made for.

    :param features: the network's inputs: ``"canonical"`` (the observation in the
        ego's heading frame, :mod:`cf_overtake.policies.canonical`) or ``"observation"``.
    :param hidden_sizes: widths of the actor's hidden layers, first to last.
    :param critic_hidden_sizes: widths of the critic's hidden layers (stored in the zip
        for PPO; not used to act).
    :param control: the env control mode it acts in (``rotor_speeds`` / ``attitude``).
    :param env_options: the env keyword arguments it was trained with (delays, ...).
    :param history_steps: remembered steps read besides the current observation
        (:mod:`cf_overtake.policies.history`).
    :param activation: hidden activation (``tanh``).
    :param format_version: the description format.
    """

    features: str
    hidden_sizes: tuple[int, ...]
    critic_hidden_sizes: tuple[int, ...]
    control: str = "rotor_speeds"
    env_options: Mapping[str, Any] = field(default_factory=dict)
    history_steps: int = 0
    activation: str = "tanh"
    format_version: int = FORMAT_VERSION

    @property
    def inputs(self) -> dict[str, Any]:
        """The description's ``inputs`` section."""
        return {
            "observation_size": OBS_SIZE,
            "features": self.features,
            "history_steps": self.history_steps,
        }

    @property
    def input_size(self) -> int:
        """Entries of the network's input vector (the normaliser's size)."""
        return FEATURE_SIZES[self.features] + HISTORY_BLOCK * self.history_steps

    @property
    def meta(self) -> dict[str, Any]:
        """What it was trained for, as :class:`~cf_overtake.policies.student.StudentPolicy`
        keeps it (the same keys as the SB3 attribute :data:`STUDENT_META_KEY`)."""
        return {
            "env_options": dict(self.env_options),
            "control": self.control,
            "features": self.features,
            "inputs": self.inputs,
        }

    def to_json(self) -> dict[str, Any]:
        """The JSON object written as :data:`DESCRIPTION_MEMBER`."""
        return {
            "format": FORMAT,
            "format_version": self.format_version,
            "inputs": self.inputs,
            "normalizer": {"type": "mean_inv_std", "size": self.input_size},
            "actor": {
                "hidden_sizes": list(self.hidden_sizes),
                "activation": self.activation,
                "outputs": ACTION_SIZE,
            },
            "critic": {"hidden_sizes": list(self.critic_hidden_sizes)},
            "control": self.control,
            "env_options": dict(self.env_options),
        }

    @classmethod
    def from_json(cls, data: Any, source: str = "the description") -> StudentDescription:
        """The description of a parsed JSON object, checked field by field.

        :raises StudentFileError: a missing, unknown or wrong field, naming it.
        """

        def fail(what: str) -> StudentFileError:
            return StudentFileError(f"{source}: {what}")

        def section(obj: Any, name: str, keys: set[str], required: set[str]) -> dict[str, Any]:
            if not isinstance(obj, dict):
                raise fail(f"{name} must be a JSON object, got {type(obj).__name__}")
            unknown = sorted(set(obj) - keys)
            if unknown:
                raise fail(f"unknown field(s) {unknown} in {name}; known: {sorted(keys)}")
            missing = sorted(required - set(obj))
            if missing:
                raise fail(f"{name} lacks {missing}")
            return obj

        def sizes(value: Any, name: str) -> tuple[int, ...]:
            ok = isinstance(value, list) and all(
                isinstance(n, int) and not isinstance(n, bool) and 0 < n <= 65536 for n in value
            )
            if not ok:
                raise fail(f"{name} must be a list of layer widths (integers 1-65536)")
            return tuple(value)

        top = section(
            data, "the description",
            {"format", "format_version", "inputs", "normalizer", "actor", "critic", "control",
             "env_options"},
            {"format", "format_version", "inputs", "normalizer", "actor", "critic"},
        )  # fmt: skip
        if top["format"] != FORMAT:
            raise fail(f"format is {top['format']!r}, not {FORMAT!r}")
        version = top["format_version"]
        if not isinstance(version, int) or isinstance(version, bool) or version < 1:
            raise fail(f"format_version must be an integer >= 1, got {version!r}")
        if version > FORMAT_VERSION:
            raise fail(
                f"format_version {version} is newer than this cf_overtake reads "
                f"({FORMAT_VERSION}): update cf_overtake"
            )
        inputs = section(
            top["inputs"], "inputs", {"observation_size", "features", "history_steps"},
            {"features"},
        )  # fmt: skip
        obs_size = inputs.get("observation_size", OBS_SIZE)
        if obs_size != OBS_SIZE:
            raise fail(
                f"the student reads observations of {obs_size!r} entries; CfOvertake-v0's "
                f"have {OBS_SIZE}: it was saved for another observation layout"
            )
        features, history = inputs["features"], inputs.get("history_steps", 0)
        if features not in FEATURE_SIZES or history not in KNOWN_HISTORY_STEPS:
            raise fail(
                f"the student asks for inputs features={features!r}, history_steps={history!r}; "
                f"this cf_overtake knows features {sorted(FEATURE_SIZES)} with history_steps "
                f"in {list(KNOWN_HISTORY_STEPS)}: update cf_overtake"
            )
        normalizer = section(top["normalizer"], "normalizer", {"type", "size"}, {"type", "size"})
        if normalizer["type"] != "mean_inv_std":
            raise fail(f"unknown normalizer type {normalizer['type']!r}; known: 'mean_inv_std'")
        n_in = FEATURE_SIZES[features] + HISTORY_BLOCK * history
        if normalizer["size"] != n_in:
            raise fail(
                f"normalizer size {normalizer['size']!r} does not match the {features!r} "
                f"features with history_steps={history} ({n_in})"
            )
        actor = section(
            top["actor"], "actor", {"hidden_sizes", "activation", "outputs"},
            {"hidden_sizes", "activation", "outputs"},
        )  # fmt: skip
        if actor["activation"] not in ACTIVATIONS:
            raise fail(f"unknown activation {actor['activation']!r}; known: {list(ACTIVATIONS)}")
        if actor["outputs"] != ACTION_SIZE:
            raise fail(
                f"actor outputs must be {ACTION_SIZE} (one action), got {actor['outputs']!r}"
            )
        critic = section(top["critic"], "critic", {"hidden_sizes"}, {"hidden_sizes"})
        control = top.get("control", "rotor_speeds")
        from cf_overtake.envs.actions import ControlMode

        if control not in {m.value for m in ControlMode}:
            raise fail(f"unknown control mode {control!r}; known: {[m.value for m in ControlMode]}")
        env_options = top.get("env_options", {})
        if not isinstance(env_options, dict):
            raise fail("env_options must be a JSON object of env keyword arguments")
        return cls(
            features=features,
            hidden_sizes=sizes(actor["hidden_sizes"], "actor.hidden_sizes"),
            critic_hidden_sizes=sizes(critic["hidden_sizes"], "critic.hidden_sizes"),
            control=control,
            env_options=dict(env_options),
            history_steps=int(history),
            activation=actor["activation"],
            format_version=version,
        )

    def expected_tensors(self) -> dict[str, tuple[int, ...]]:
        """Names and shapes of every tensor of the SB3 policy's state dict."""
        n_in = self.input_size
        shapes: dict[str, tuple[int, ...]] = {"log_std": (ACTION_SIZE,)}
        for name in _EXTRACTORS:
            shapes[f"{name}.mean"] = (n_in,)
            shapes[f"{name}.inv_std"] = (n_in,)
        for net, widths in (
            ("policy_net", self.hidden_sizes),
            ("value_net", self.critic_hidden_sizes),
        ):
            prev = n_in
            for i, width in enumerate(widths):
                shapes[f"mlp_extractor.{net}.{2 * i}.weight"] = (width, prev)
                shapes[f"mlp_extractor.{net}.{2 * i}.bias"] = (width,)
                prev = width
        last_pi = self.hidden_sizes[-1] if self.hidden_sizes else n_in
        last_vf = self.critic_hidden_sizes[-1] if self.critic_hidden_sizes else n_in
        shapes["action_net.weight"] = (ACTION_SIZE, last_pi)
        shapes["action_net.bias"] = (ACTION_SIZE,)
        shapes["value_net.weight"] = (1, last_vf)
        shapes["value_net.bias"] = (1,)
        return shapes


def describe_model(model: Any) -> StudentDescription:
    """The description of a PPO model whose policy :mod:`cf_overtake.distill` built
    (:func:`~cf_overtake.policies.student_network.student_policy_kwargs`); what it was
    trained for is read from its :data:`STUDENT_META_KEY` attribute.

    :raises StudentFileError: a policy the description cannot express.
    """
    from torch import nn

    from cf_overtake.policies.student_network import CanonicalNormalizer, ObservationNormalizer

    policy = model.policy
    extractor = policy.pi_features_extractor
    history = int(getattr(extractor, "history_steps", 0))
    layout = tuple(getattr(model.observation_space, "shape", ()) or ())
    if layout != (extended_size(history),):
        raise StudentFileError(
            f"the student reads observations of shape {layout}; CfOvertake-v0's with "
            f"{history} remembered steps are ({extended_size(history)},): it was saved for "
            "another observation layout"
        )
    if isinstance(extractor, CanonicalNormalizer):
        features = "canonical"
    elif isinstance(extractor, ObservationNormalizer):
        features = "observation"
    else:
        raise StudentFileError(
            f"the student's features extractor must be CanonicalNormalizer or "
            f"ObservationNormalizer, got {type(extractor).__name__}: train it with "
            "cf_overtake.distill"
        )
    if not getattr(policy, "share_features_extractor", True):
        raise StudentFileError("the student's actor and critic must share their features extractor")

    def widths(seq: Any, what: str) -> tuple[int, ...]:
        modules = list(seq)
        ok = (
            len(modules) % 2 == 0
            and all(isinstance(m, nn.Linear) for m in modules[0::2])
            and all(isinstance(m, nn.Tanh) for m in modules[1::2])
        )
        if not ok:
            raise StudentFileError(f"the student's {what} must be Linear + Tanh layers")
        return tuple(int(m.out_features) for m in modules[0::2])

    meta = dict(getattr(model, STUDENT_META_KEY, None) or {})
    trained_env = dict(meta.get("env_options", {}))
    control = str(trained_env.get("control", meta.get("control", "rotor_speeds")))
    return StudentDescription(
        features=features,
        hidden_sizes=widths(policy.mlp_extractor.policy_net, "actor"),
        critic_hidden_sizes=widths(policy.mlp_extractor.value_net, "critic"),
        control=getattr(control, "value", control),
        env_options=trained_env,
        history_steps=history,
    )


def _zip_error(path: Path, what: str) -> StudentFileError:
    return StudentFileError(f"{path} is not a saved student: {what}")


def write_description(path: str | Path, description: StudentDescription) -> None:
    """Put ``description`` into the zip at ``path`` (replacing an earlier one); every
    other member is copied byte for byte, and the new zip replaces the old atomically."""
    path = Path(path)
    text = json.dumps(description.to_json(), indent=1, sort_keys=True, allow_nan=False)
    fd, tmp_name = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        with zipfile.ZipFile(path) as src, zipfile.ZipFile(tmp, "w") as dst:
            for info in src.infolist():
                if info.filename != DESCRIPTION_MEMBER:
                    dst.writestr(info, src.read(info), compress_type=info.compress_type)
            dst.writestr(DESCRIPTION_MEMBER, text, compress_type=zipfile.ZIP_DEFLATED)
        os.chmod(tmp, path.stat().st_mode & 0o777)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def save_student(model: Any, path: str | Path) -> None:
    """Save a PPO student: ``model.save(path)`` (what ``PPO.load`` reads) and its
    description (what :func:`read_student` reads). ``path`` should end in ``.zip``."""
    description = describe_model(model)
    model.save(path)
    write_description(path, description)


def _open_checked(path: Path) -> zipfile.ZipFile:
    """The zip at ``path``, its members checked (names, duplicates, sizes)."""
    if not path.is_file():
        raise FileNotFoundError(f"no student at {path}: run `python scripts/distill.py`")
    try:
        archive = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError) as e:
        raise _zip_error(path, f"not a zip file ({e})") from None
    names = [info.filename for info in archive.infolist()]
    duplicates = sorted({n for n in names if names.count(n) > 1})
    unexpected = sorted(set(names) - SB3_MEMBERS - {DESCRIPTION_MEMBER})
    problem = None
    if duplicates:
        problem = f"it holds member(s) {duplicates} more than once"
    elif unexpected:
        problem = (
            f"unexpected member(s) {unexpected} (a student zip holds only "
            f"{sorted(SB3_MEMBERS | {DESCRIPTION_MEMBER})})"
        )
    elif DESCRIPTION_MEMBER not in names:
        problem = (
            f"it has no {DESCRIPTION_MEMBER} (scripts/distill.py writes one); {_TRUST_HINT}, "
            "or add the description once with `python -m cf_overtake.policies.student_file "
            f"add-description {path}`"
        )
    elif WEIGHTS_MEMBER not in names:
        problem = f"it has no {WEIGHTS_MEMBER} (the weights)"
    else:
        limits = {DESCRIPTION_MEMBER: MAX_DESCRIPTION_BYTES, WEIGHTS_MEMBER: MAX_WEIGHTS_BYTES}
        for name, limit in limits.items():
            if archive.getinfo(name).file_size > limit:
                problem = f"{name} is larger than {limit} bytes"
    if problem is not None:
        archive.close()
        raise _zip_error(path, problem)
    return archive


def read_description(path: str | Path) -> StudentDescription:
    """The checked description of the student zip at ``path`` (weights not read).

    :raises StudentFileError: not a student zip, or a bad description (named).
    :raises FileNotFoundError: no file at ``path``.
    """
    path = Path(path)
    with _open_checked(path) as archive:
        return _parse_description(path, archive)


def _parse_description(path: Path, archive: zipfile.ZipFile) -> StudentDescription:
    try:
        data = json.loads(archive.read(DESCRIPTION_MEMBER).decode("utf-8"))
    except (ValueError, UnicodeDecodeError) as e:
        raise _zip_error(path, f"{DESCRIPTION_MEMBER} is not valid JSON ({e})") from None
    return StudentDescription.from_json(data, f"{path}: {DESCRIPTION_MEMBER}")


def _read_weights(path: Path, archive: zipfile.ZipFile) -> dict[str, np.ndarray]:
    """``policy.pth`` as float64 arrays, loaded with ``weights_only=True``."""
    import torch

    try:
        blob = archive.read(WEIGHTS_MEMBER)
        state = torch.load(io.BytesIO(blob), map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises UnpicklingError, RuntimeError, ... for bad files
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise _zip_error(
            path, f"{WEIGHTS_MEMBER} is not a plain tensor state dict ({first})"
        ) from None
    if not isinstance(state, Mapping) or not all(
        isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in state.items()
    ):
        raise _zip_error(path, f"{WEIGHTS_MEMBER} is not a mapping of names to tensors")
    out = {}
    for name, tensor in state.items():
        if tensor.dtype != torch.float32 or tensor.is_sparse or tensor.layout != torch.strided:
            raise _zip_error(
                path, f"tensor {name!r} is {tensor.dtype} {tensor.layout}, not dense float32"
            )
        out[name] = tensor.detach().double().numpy().copy()
    return out


def _check_weights(
    path: Path, description: StudentDescription, weights: Mapping[str, np.ndarray]
) -> None:
    """The tensors are exactly the description's, finite, and the extractor's copies agree."""
    expected = description.expected_tensors()
    missing = sorted(set(expected) - set(weights))
    extra = sorted(set(weights) - set(expected))
    if missing or extra:
        raise _zip_error(
            path,
            f"its weights do not match {DESCRIPTION_MEMBER} (missing {missing[:4]}, "
            f"unexpected {extra[:4]})",
        )
    for name, shape in expected.items():
        if weights[name].shape != shape:
            raise _zip_error(
                path,
                f"tensor {name!r} has shape {weights[name].shape}, {DESCRIPTION_MEMBER} "
                f"implies {shape}",
            )
        if not np.all(np.isfinite(weights[name])):
            raise _zip_error(path, f"tensor {name!r} has non-finite entries")
    for stat in ("mean", "inv_std"):
        first = weights[f"{_EXTRACTORS[0]}.{stat}"]
        if any(not np.array_equal(first, weights[f"{n}.{stat}"]) for n in _EXTRACTORS[1:]):
            raise _zip_error(path, f"the actor's and the critic's normaliser {stat} differ")


def read_student_weights(
    path: str | Path,
) -> tuple[StudentDescription, dict[str, np.ndarray]]:
    """The description and every tensor of the student zip at ``path`` (float64 arrays,
    names as in the SB3 policy's state dict), checked against each other, without
    unpickling anything.

    :raises StudentFileError: as :func:`read_student`.
    """
    path = Path(path)
    with _open_checked(path) as archive:
        description = _parse_description(path, archive)
        weights = _read_weights(path, archive)
    _check_weights(path, description, weights)
    return description, weights


def read_student(path: str | Path) -> tuple[StudentNetwork, StudentDescription]:
    """The NumPy actor and the description of the student zip at ``path``, without
    unpickling anything (see the module docstring).

    :raises StudentFileError: not a student zip, a bad description, weights that do not
        match it, or unexpected content (one line naming the problem).
    :raises FileNotFoundError: no file at ``path``.
    """
    description, weights = read_student_weights(path)
    pi = "pi_features_extractor"
    layers = [f"mlp_extractor.policy_net.{2 * i}" for i in range(len(description.hidden_sizes))]
    layers.append("action_net")
    network = StudentNetwork.from_layers(
        [weights[f"{name}.weight"] for name in layers],
        [weights[f"{name}.bias"] for name in layers],
        weights[f"{pi}.mean"],
        weights[f"{pi}.inv_std"],
        description.features,
        description.history_steps,
    )
    return network, description


def add_description(path: str | Path) -> StudentDescription:
    """Add the description to a student zip that lacks one (from before it existed),
    keeping its weights; the safe loader then checks it gives the same network.

    This runs ``PPO.load`` on the file, i.e. code stored in it: only for files you trust.
    """
    from cf_overtake.policies.student import load_student_sb3

    path = Path(path)
    model = load_student_sb3(path, trust_pickle=True)  # add-description is the opt-in
    description = describe_model(model)
    write_description(path, description)
    network, _ = read_student(path)
    reference = StudentNetwork.from_sb3(model.policy)
    for a, b in zip(network.weights + network.biases, reference.weights + reference.biases,
                    strict=True):  # fmt: skip
        if not np.array_equal(a, b):  # pragma: no cover - a bug of this module
            raise RuntimeError(f"{path}: the described network differs from the SB3 policy")
    return description


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m cf_overtake.policies.student_file add-description FILE.zip ...`` or
    ``show FILE.zip``; returns the exit code (2: a file refused)."""
    parser = argparse.ArgumentParser(
        prog="python -m cf_overtake.policies.student_file", description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )  # fmt: skip
    sub = parser.add_subparsers(dest="command", required=True)
    add = sub.add_parser(
        "add-description",
        help="add the JSON description to SB3 student zips (runs PPO.load: trusted files only)",
    )
    add.add_argument("files", nargs="+", type=Path)
    show = sub.add_parser("show", help="print the description of student zips (safe)")
    show.add_argument("files", nargs="+", type=Path)
    args = parser.parse_args(argv)
    try:
        for file in args.files:
            if args.command == "add-description":
                add_description(file)
                print(f"{file}: description added")
            else:
                network, description = read_student(file)
                print(json.dumps({"file": str(file), **description.to_json(),
                                  "parameters": network.n_parameters}, indent=1))  # fmt: skip
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
