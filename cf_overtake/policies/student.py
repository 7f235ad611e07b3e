"""The distilled student as a :class:`~cf_overtake.policies.base.Policy`, with a NumPy
forward pass for batch-1 inference.

A torch forward of the SB3 policy costs ~50-100 us per call at batch 1 (dispatch
overhead, measured here); the same network in a few preallocated NumPy calls costs
~10 us. :class:`StudentNetwork` holds the actor's weights (the observation
normalisation folded into the first layer) and gives the actions of the SB3 policy's
``predict(obs, deterministic=True)`` (a test pins the equality).

``load_student_policy`` is what ``load_policy("nn")`` and ``load_policy("x.zip")`` call;
it reads the zip without unpickling anything (:mod:`cf_overtake.policies.student_file`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cf_overtake.envs.actions import ControlMode, action_to_rpm
from cf_overtake.envs.observation import OBS_SIZE
from cf_overtake.params import DEFAULT_PARAMS, CrazyflieParams
from cf_overtake.policies.base import Policy, PolicyDiagnostics
from cf_overtake.policies.canonical import (
    CANONICAL_SIZE,
    canonical_feature_list,
    canonical_features,
    canonical_features_batch,
)
from cf_overtake.policies.history import (
    HISTORY_BLOCK,
    ObservationHistory,
    block_of,
    check_history_steps,
    extended_size,
    pad_history,
)

__all__ = [
    "StudentNetwork",
    "StudentPolicy",
    "load_student_policy",
    "load_student_network",
    "STUDENT_META_KEY",
]

STUDENT_META_KEY = "cf_overtake_student"
"""Attribute of the saved PPO model holding the env the student was trained for (SB3
saves the model's plain attributes in the zip, and ``PPO.load`` restores them; the
safe loader reads the same facts from the zip's JSON description)."""

_POLICY_OPTIONS = ("safety_filter", "filter_options", "plan_steps")
_EXPERT_OPTIONS = ("obstacle_prediction", "compensate_delay", "disturbance_gain")


FEATURE_SIZES = {"observation": OBS_SIZE, "canonical": CANONICAL_SIZE}
"""Input sizes of the student's features: the raw observation, or its canonical frame."""


@dataclass(frozen=True)
class StudentNetwork:
    """The actor: features, tanh MLP, linear head, clip to [-1, 1]; float32 NumPy.

    :param weights: (out, in) matrices, first to last; the first one already includes
        the feature normalisation (``W / std``).
    :param biases: matching biases; the first one includes ``- W mean / std``.
    :param features: ``"canonical"``: the network reads the canonical features of the
        observation (:mod:`cf_overtake.policies.canonical`); ``"observation"``: the
        observation itself.
    :param history_steps: remembered steps H: the input is the extended observation
        (26 + 10 H, :mod:`cf_overtake.policies.history`), the canonical features (or
        the observation) followed by the H blocks of the past as they are.
    """

    weights: tuple[np.ndarray, ...]
    biases: tuple[np.ndarray, ...]
    features: str = "observation"
    history_steps: int = 0

    def __post_init__(self) -> None:
        if len(self.weights) != len(self.biases) or len(self.weights) < 1:
            raise ValueError("need one bias per weight matrix, and at least one layer")
        if self.features not in FEATURE_SIZES:
            raise ValueError(
                f"unknown student features {self.features!r}; choose from {list(FEATURE_SIZES)}"
            )
        object.__setattr__(self, "history_steps", check_history_steps(self.history_steps))
        ws = tuple(np.ascontiguousarray(w, dtype=np.float32) for w in self.weights)
        bs = tuple(np.ascontiguousarray(b, dtype=np.float32).ravel() for b in self.biases)
        n_in = self.input_size
        for i, (w, b) in enumerate(zip(ws, bs, strict=True)):
            if w.ndim != 2 or w.shape[1] != n_in or b.shape != (w.shape[0],):
                raise ValueError(
                    f"layer {i}: weight {w.shape} / bias {b.shape} do not chain from {n_in} inputs"
                )
            n_in = w.shape[0]
        if n_in != 4:
            raise ValueError(f"the last layer must give 4 actions, gives {n_in}")
        object.__setattr__(self, "weights", ws)
        object.__setattr__(self, "biases", bs)
        # Preallocated outputs of every layer: the batch-1 path allocates only its result.
        object.__setattr__(self, "_buffers", tuple(np.empty(w.shape[0], np.float32) for w in ws))
        object.__setattr__(self, "_input", np.empty(self.input_size, np.float32))
        object.__setattr__(self, "_n_features", FEATURE_SIZES[self.features])

    @property
    def input_size(self) -> int:
        """Entries of the first layer's input: the features and the history blocks."""
        return FEATURE_SIZES[self.features] + HISTORY_BLOCK * self.history_steps

    @property
    def observation_size(self) -> int:
        """Entries of the (extended) observation it acts on: 26 + 10 H."""
        return extended_size(self.history_steps)

    def _features(self, obs: np.ndarray) -> np.ndarray:
        """The first layer's input of one (extended) observation; a bare observation
        (26,) of a student with history is padded with its own block (steady flight)."""
        h = self.history_steps
        if h and obs.shape[0] == OBS_SIZE:
            obs = pad_history(obs, h)
        if self.features != "canonical":
            return obs
        if not h:
            return canonical_features(obs)
        return np.concatenate((canonical_features(obs[:OBS_SIZE]), obs[OBS_SIZE:]))

    def _features_batch(self, obs: np.ndarray) -> np.ndarray:
        x = np.asarray(obs, dtype=np.float32)
        h = self.history_steps
        if h and x.shape[-1] == OBS_SIZE:
            x = np.stack([pad_history(row, h) for row in x]) if len(x) else x
        if self.features != "canonical":
            return x
        if not h:
            return canonical_features_batch(x)
        return np.concatenate((canonical_features_batch(x[:, :OBS_SIZE]), x[:, OBS_SIZE:]), 1)

    @classmethod
    def from_sb3(cls, policy: Any) -> StudentNetwork:
        """The actor of an SB3 ``ActorCriticPolicy`` whose features extractor is
        :class:`~cf_overtake.policies.student_network.CanonicalNormalizer` or
        :class:`~cf_overtake.policies.student_network.ObservationNormalizer` and whose
        hidden activations are tanh (what :mod:`cf_overtake.distill` builds)."""
        import torch
        from torch import nn

        from cf_overtake.policies.student_network import (
            CanonicalNormalizer,
            ObservationNormalizer,
        )

        extractor = policy.pi_features_extractor
        if isinstance(extractor, CanonicalNormalizer):
            features = "canonical"
        elif isinstance(extractor, ObservationNormalizer):
            features = "observation"
        else:
            raise ValueError(
                f"the student's features extractor must be CanonicalNormalizer or "
                f"ObservationNormalizer, got {type(extractor).__name__}: train it with "
                "cf_overtake.distill"
            )
        linears = [m for m in policy.mlp_extractor.policy_net if isinstance(m, nn.Linear)]
        others = [m for m in policy.mlp_extractor.policy_net if not isinstance(m, nn.Linear)]
        if not all(isinstance(m, nn.Tanh) for m in others):
            raise ValueError("the student's hidden activations must be tanh")
        linears.append(policy.action_net)
        with torch.no_grad():
            return cls.from_layers(
                [m.weight.double().numpy() for m in linears],
                [m.bias.double().numpy() for m in linears],
                extractor.mean.double().numpy(),
                extractor.inv_std.double().numpy(),
                features,
                int(getattr(extractor, "history_steps", 0)),
            )

    @classmethod
    def from_layers(
        cls,
        weights: list[np.ndarray],
        biases: list[np.ndarray],
        mean: np.ndarray,
        inv_std: np.ndarray,
        features: str,
        history_steps: int = 0,
    ) -> StudentNetwork:
        """The actor of its layers, first to last, and the features normalisation
        ``(x - mean) * inv_std`` (folded into the first layer here, in float64:
        ``W' = W * inv_std``, ``b' = b - W' mean``), reading ``history_steps`` blocks."""
        ws = [np.array(w, dtype=np.float64) for w in weights]
        bs = [np.array(b, dtype=np.float64) for b in biases]
        mean = np.asarray(mean, dtype=np.float64).ravel()
        inv_std = np.asarray(inv_std, dtype=np.float64).ravel()
        if not ws or ws[0].ndim != 2 or not mean.shape == inv_std.shape == (ws[0].shape[1],):
            raise ValueError("the normalisation must have one mean and inv_std per input")
        ws[0] = ws[0] * inv_std[None, :]
        bs[0] = bs[0] - ws[0] @ mean
        network = cls(tuple(ws), tuple(bs), features, history_steps)
        # the raw normaliser too (the student monitor's training statistics)
        object.__setattr__(network, "feature_mean", mean.astype(np.float64))
        object.__setattr__(network, "feature_inv_std", inv_std.astype(np.float64))
        return network

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """Actions (float32, 4) of one (extended) observation (float32, 26 + 10 H); a
        new array every call."""
        if self.features == "canonical" or self.history_steps:
            obs = self._features(obs)
        return self._layers(obs)

    def step(self, observation: list[float], history: ObservationHistory) -> np.ndarray:
        """Actions (float32, 4) of one bare observation (26 floats) of a flight whose
        past ``history`` holds (and is advanced): the same actions as
        ``self(history.push(obs))``, with the features and the past written straight
        into the first layer's preallocated input (the policy's batch-1 path).
        """
        x, n = self._input, self._n_features  # type: ignore[attr-defined]
        if self.features == "canonical":
            x[:n] = canonical_feature_list(observation)
        else:
            x[:n] = observation
        if self.history_steps:
            history.push_into(x[n:], block_of(observation))
        return self._layers(x)

    def _layers(self, x: np.ndarray) -> np.ndarray:
        """The MLP on one input (float32, input_size), clipped to [-1, 1].

        Every step writes into a preallocated buffer (``out=``): at these sizes each
        NumPy call costs ~0.5-2 us of overhead, so the count of calls is the cost
        (``np.clip`` alone costs ~3 us; ``minimum`` + ``maximum`` ~1.4 us; ``np.dot``
        is ~1 us faster than ``np.matmul`` on a 256 x 256 matrix).
        """
        buffers = self._buffers  # type: ignore[attr-defined]
        if len(buffers) == 3:  # two hidden layers, unrolled (the default student)
            (w0, w1, w2), (b0, b1, b2), (h0, h1, out) = self.weights, self.biases, buffers
            np.dot(w0, x, out=h0)
            np.add(h0, b0, out=h0)
            np.tanh(h0, out=h0)
            np.dot(w1, h0, out=h1)
            np.add(h1, b1, out=h1)
            np.tanh(h1, out=h1)
            np.dot(w2, h1, out=out)
            np.add(out, b2, out=out)
        else:
            last = len(buffers) - 1
            for i, (w, b, out) in enumerate(zip(self.weights, self.biases, buffers, strict=True)):
                np.dot(w, x, out=out)
                np.add(out, b, out=out)
                if i < last:
                    np.tanh(out, out=out)
                x = out
        action = np.minimum(out, 1.0)
        return np.maximum(action, -1.0, out=action)

    def batch(self, obs: np.ndarray) -> np.ndarray:
        """Actions (n, 4) of (extended) observations (n, 26 + 10 H) (float32)."""
        x = self._features_batch(obs)
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            x = x @ w.T + b
            if i < last:
                x = np.tanh(x)
        return np.clip(x, -1.0, 1.0)

    def save_npz(self, path: str | Path) -> None:
        """Write the weights to an ``.npz`` file."""
        arrays = {f"w{i}": w for i, w in enumerate(self.weights)}
        arrays.update({f"b{i}": b for i, b in enumerate(self.biases)})
        np.savez(
            path,
            features=np.array(self.features),
            history_steps=np.array(self.history_steps),
            **arrays,
        )

    @classmethod
    def load_npz(cls, path: str | Path) -> StudentNetwork:
        """The network written by :meth:`save_npz`."""
        with np.load(path) as z:
            n = sum(1 for k in z.files if k.startswith("w"))
            features = str(z["features"]) if "features" in z.files else "observation"
            history = int(z["history_steps"]) if "history_steps" in z.files else 0
            return cls(
                tuple(z[f"w{i}"] for i in range(n)),
                tuple(z[f"b{i}"] for i in range(n)),
                features,
                history,
            )

    @property
    def n_parameters(self) -> int:
        """Number of weights and biases."""
        return int(sum(w.size + b.size for w, b in zip(self.weights, self.biases, strict=True)))


class _LazyPlanDiagnostics(PolicyDiagnostics):
    """:class:`PolicyDiagnostics` whose plan is computed when first read.

    The evaluator never reads a plan, the flight runner does: the student's fast path
    pays only for this object (~1 us), a flight for the rollout (~0.1 ms per step).
    """

    def __init__(self, compute_ms: float, planner: Callable[[], tuple[np.ndarray, np.ndarray]]):
        self._planner: Callable[[], tuple[np.ndarray, np.ndarray]] | None = planner
        self._plan: tuple[np.ndarray, np.ndarray] | None = None
        super().__init__(compute_ms=compute_ms)

    def _get(self) -> tuple[np.ndarray, np.ndarray]:
        if self._plan is None and self._planner is not None:
            self._plan, self._planner = self._planner(), None
        return self._plan  # type: ignore[return-value]

    @property  # type: ignore[override]
    def plan_states(self) -> np.ndarray:
        """The student rolled out on the model: states (plan_steps+1, 13)."""
        return self._get()[0]

    @plan_states.setter
    def plan_states(self, value: np.ndarray | None) -> None:
        if value is not None:
            raise AttributeError("a student's plan is computed, not set")

    @property  # type: ignore[override]
    def plan_controls(self) -> np.ndarray:
        """The rotor speeds of that rollout (plan_steps, 4) (RPM)."""
        return self._get()[1]

    @plan_controls.setter
    def plan_controls(self, value: np.ndarray | None) -> None:
        if value is not None:
            raise AttributeError("a student's plan is computed, not set")


class StudentPolicy:
    """The student behind the :class:`Policy` interface: stateless, microseconds per action.

    :param network: the actor.
    :param control: the control mode it was trained for (``policy.control`` tells
        ``fly.py`` which mode to fly in).
    :param meta: what it was trained for (env options, ...), for the record.
    :param plan_steps: > 0: ``diagnostics.plan_states`` / ``plan_controls`` are the
        student rolled out on the model (nominal drone) for this many steps, the way the
        MPC reports its plan, computed only when read (~0.1 ms per step). ``fly.py``'s
        runner turns a rotor-speed plan into attitude setpoints a few (4) stages ahead;
        from a bare rotor-speed action (one-step prediction) the student's simulated
        flight tipped past 45 deg, with the plan it reaches the target. 0: no plan.
    :param action_delay_steps: the env's action delay (the plan starts after it).
    :param params: the model of the plan.
    """

    def __init__(
        self,
        network: StudentNetwork,
        control: ControlMode | str = ControlMode.ROTOR_SPEEDS,
        meta: dict[str, Any] | None = None,
        *,
        plan_steps: int = 6,
        action_delay_steps: int = 1,
        params: CrazyflieParams = DEFAULT_PARAMS,
        control_dt_s: float = 0.02,
    ) -> None:
        self.network = network
        self.control = ControlMode(control)
        self.meta = dict(meta or {})
        if plan_steps < 0 or action_delay_steps < 0:
            raise ValueError("plan_steps and action_delay_steps must be >= 0")
        if plan_steps and self.control is not ControlMode.ROTOR_SPEEDS:
            raise ValueError("a student plan needs control='rotor_speeds'")
        self.plan_steps = int(plan_steps)
        self.action_delay_steps = int(action_delay_steps)
        self.params = params
        self.control_dt_s = float(control_dt_s)
        self._step: Any = None
        if self.plan_steps:
            from cf_overtake.dynamics import rk4_step

            self._step = rk4_step(params, control_dt_s)
        self._diag = PolicyDiagnostics(compute_ms=0.0)
        self._history = ObservationHistory(network.history_steps)

    def reset(self) -> None:
        """A new episode: forget the remembered steps (a student with history)."""
        self._history.reset()

    @property
    def diagnostics(self) -> PolicyDiagnostics:
        """Compute time of the last action (no plan)."""
        return self._diag

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The action (float32, 4) in [-1, 1] for one observation (26,).

        :raises ValueError: wrong shape or non-finite entries.
        """
        t0 = time.perf_counter()
        x = (
            obs
            if type(obs) is np.ndarray and obs.dtype == np.float32
            else np.asarray(obs, dtype=np.float32)
        )
        o = x.tolist() if x.shape == (OBS_SIZE,) else None
        if o is None or not math.isfinite(sum(o)):  # a NaN or an inf makes the sum one
            raise ValueError(
                f"observation must be {OBS_SIZE} finite numbers (CfOvertake-v0 layout), "
                f"got shape {x.shape}" + ("" if o is None else " with a NaN or an inf")
            )
        action = self.network.step(o, self._history)
        if self.plan_steps:
            obs_copy, action_copy, memory = x.copy(), action.copy(), self._history.copy()
            self._diag = _LazyPlanDiagnostics(
                1e3 * (time.perf_counter() - t0),
                lambda: self._plan(obs_copy, action_copy, memory),
            )
        else:
            self._diag = PolicyDiagnostics(compute_ms=1e3 * (time.perf_counter() - t0))
        return action

    def _plan(
        self, obs: np.ndarray, action: np.ndarray, memory: ObservationHistory
    ) -> tuple[np.ndarray, np.ndarray]:
        """Roll the network out on the model: states (plan_steps+1, 13) from the one at
        which ``action`` takes effect, and the rotor speeds (plan_steps, 4) (RPM).

        The actions in flight are taken as the observation's previous action (exact for
        a delay of one step, the default; a longer delay would need their history)."""
        from cf_overtake import quaternion as quat
        from cf_overtake.envs.observation import build_observation, split_observation

        parts = split_observation(obs)
        x = parts["ego_state"]
        x[3:7] = quat.normalize(x[3:7])
        target, o_pos, o_vel = parts["target"], parts["obstacle_pos"], parts["obstacle_vel"]
        dt = self.control_dt_s
        queue = [parts["prev_action"]] * self.action_delay_steps + [action]
        states, controls, pending, k = [], [], self.action_delay_steps, 0
        while len(controls) < self.plan_steps:
            a = queue.pop(0)
            u = action_to_rpm(a, self.params)
            if pending:
                pending -= 1
            else:
                states.append(x)
                controls.append(u)
            x = np.asarray(self._step(x, u)).ravel()
            x[3:7] = quat.normalize(x[3:7])
            k += 1
            last_sent = queue[-1] if queue else a
            o = build_observation(x, target, o_pos + o_vel * (k * dt), o_vel, last_sent)
            queue.append(self.network(memory.push(o)))
        states.append(x)
        return np.asarray(states), np.asarray(controls)


def load_student_sb3(path: str | Path, *, trust_pickle: bool = False) -> Any:
    """The saved student as an SB3 PPO model (on the CPU).

    ``PPO.load`` unpickles entries of the zip, i.e. runs code stored in the file, so it
    only runs when the caller passes ``trust_pickle=True`` (files you trust: the
    ``--trust-pickled-student`` and ``add-description`` opt-ins).

    :raises PermissionError: ``trust_pickle`` not True (nothing is read).
    """
    if trust_pickle is not True:
        raise PermissionError(
            "opening a student with PPO.load runs code stored in the file: pass "
            "trust_pickle=True only for files you trust, or load it with read_student"
        )
    from stable_baselines3 import PPO

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no student at {path}: run `python scripts/distill.py`")
    return PPO.load(path, device="cpu")


def _has_description(path: Path) -> bool:
    """The file is a zip with the student's JSON description (False for anything else)."""
    import zipfile

    from cf_overtake.policies.student_file import DESCRIPTION_MEMBER

    try:
        with zipfile.ZipFile(path) as archive:
            return DESCRIPTION_MEMBER in archive.namelist()
    except (zipfile.BadZipFile, OSError):
        return False


def load_student_network(
    path: str | Path, *, trust_pickle: bool = False
) -> tuple[StudentNetwork, dict[str, Any]]:
    """The actor of the student zip at ``path`` and what it was trained for
    (``env_options``, ``control``, ``features``).

    By default the zip is read without unpickling anything
    (:func:`cf_overtake.policies.student_file.read_student`: its JSON description and
    its weights with ``torch.load(weights_only=True)``), and a zip without the
    description or with anything unexpected in it is refused.

    :param trust_pickle: a zip without the description (a foreign stable-baselines3
        zip) is opened with ``PPO.load``, which runs code stored in the file: only for
        files you trust. A zip with a description is read the safe way either way.
    :raises ValueError: a file refused (the message names why).
    :raises FileNotFoundError: no file at ``path``.
    """
    from cf_overtake.policies.student_file import StudentFileError, read_student

    if not isinstance(trust_pickle, bool):
        raise TypeError(f"trust_pickle must be True or False, got {trust_pickle!r}")
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no student at {path}: run `python scripts/distill.py`")
    if not (trust_pickle and not _has_description(path)):
        network, description = read_student(path)
        return network, description.meta
    model = load_student_sb3(path, trust_pickle=True)  # the caller's opt-in, checked above
    layout = tuple(getattr(model.observation_space, "shape", ()) or ())
    if layout != (OBS_SIZE,):
        raise StudentFileError(
            f"the student at {path} reads observations of shape {layout}; CfOvertake-v0's "
            f"are ({OBS_SIZE},): it was saved for another observation layout"
        )
    meta = dict(getattr(model, STUDENT_META_KEY, None) or {})
    trained_env = dict(meta.get("env_options", {}))
    meta["control"] = str(trained_env.get("control", meta.get("control", "rotor_speeds")))
    return StudentNetwork.from_sb3(model.policy), meta


def load_student_policy(
    path: str | Path,
    env_config: dict[str, Any] | None = None,
    *,
    trust_pickle: bool = False,
    **overrides: Any,
) -> Policy:
    """The student saved at ``path`` (a zip from :mod:`cf_overtake.distill`), read
    without unpickling anything (see :func:`load_student_network`).

    Nothing process-wide is changed: the student acts with NumPy (torch only reads the
    weights, and its thread count is left as the caller set it).

    :param env_config: keyword arguments of the env it will act in; its control mode
        and control period must match the student's.
    :param trust_pickle: also open stable-baselines3 zips without the student's JSON
        description, with ``PPO.load``, which runs code stored in the file (only for
        files you trust).
    :param overrides: ``plan_steps=N`` (default 6 for a rotor-speed student, 0 for an
        attitude student, whose setpoints are flown as they are): the length of the model
        rollout the student reports as its plan (see :class:`StudentPolicy`);
        ``safety_filter=True`` wraps it in the MPC safety filter
        (:mod:`cf_overtake.policies.safety_filter`), whose expert takes the MPC options
        (``obstacle_prediction``, ...) and ``filter_options`` (a dict of
        :class:`~cf_overtake.policies.safety_filter.SafetyFilter` arguments).
    :raises ValueError: unknown option or env config key, a file refused, or an env the
        student was not trained for.
    """
    unknown = set(overrides) - set(_POLICY_OPTIONS) - set(_EXPERT_OPTIONS)
    if unknown:
        raise ValueError(
            f"unknown student option(s) {sorted(unknown)}; choose from "
            f"{sorted(_POLICY_OPTIONS + _EXPERT_OPTIONS)}"
        )
    filtered = bool(overrides.get("safety_filter", False))
    expert_options = {k: overrides[k] for k in _EXPERT_OPTIONS if k in overrides}
    if expert_options and not filtered:
        raise ValueError(
            f"{sorted(expert_options)} configure the MPC; the student alone has no use for "
            "them (add safety_filter=True / --filter to give them to its safety filter)"
        )
    from cf_overtake.policies.env_config import check_env_config

    check_env_config(env_config, "student env config")
    network, meta = load_student_network(path, trust_pickle=trust_pickle)
    trained_env = dict(meta.get("env_options", {}))
    control = ControlMode(meta.get("control", ControlMode.ROTOR_SPEEDS))
    cfg = dict(env_config or {})
    if ControlMode(cfg.get("control", control)) is not control:
        raise ValueError(
            f"the student at {path} acts in control mode {control.value!r}; the env uses "
            f"{cfg['control']!r}: evaluate it with --control {control.value} (or distil a "
            "student for that mode)"
        )
    trained_dt = float(trained_env.get("control_dt_s", 0.02))
    if not math.isclose(float(cfg.get("control_dt_s", trained_dt)), trained_dt):
        raise ValueError(
            f"the student at {path} was trained at a control period of {trained_dt} s, the env "
            f"steps {cfg['control_dt_s']} s"
        )
    student = StudentPolicy(
        network, control, meta,
        plan_steps=int(overrides.get("plan_steps",
                                     6 if control is ControlMode.ROTOR_SPEEDS else 0)),
        action_delay_steps=int(cfg.get("action_delay_steps",
                                       trained_env.get("action_delay_steps", 0))),
        params=cfg.get("params", DEFAULT_PARAMS), control_dt_s=trained_dt,
    )  # fmt: skip
    if not filtered:
        return student
    from cf_overtake.policies.agents import EXPERT_SETTINGS_FILE, agents_dir
    from cf_overtake.policies.mpc_policy import load_mpc_policy
    from cf_overtake.policies.safety_filter import SafetyFilter

    expert_env = {**cfg, "control": control.value}
    expert = load_mpc_policy(agents_dir() / EXPERT_SETTINGS_FILE, expert_env, **expert_options)
    return SafetyFilter(student, expert, **dict(overrides.get("filter_options") or {}))
