"""The student card (what a shipped student was trained on and how well it flies) and
``install`` into ``agents/``."""

from __future__ import annotations

import math
import os
import platform
import shutil
import subprocess
import time
from pathlib import Path
from typing import Any

import numpy as np

from cf_overtake.distill.config import DistillConfig
from cf_overtake.distill.dataset import Dataset
from cf_overtake.distill.training import action_mse
from cf_overtake.envs.actions import ControlMode, rpm_per_action_unit
from cf_overtake.params import DEFAULT_PARAMS
from cf_overtake.policies.student import StudentNetwork

__all__ = ["CARD_FORMAT", "output_names", "base_card", "holdout_errors", "inference", "install"]

CARD_FORMAT = "cf-overtake student card v2"


def output_names(control: ControlMode | str) -> tuple[str, str]:
    """File names of a student and its card, by control mode (as in ``agents/``)."""
    if ControlMode(control) is ControlMode.ATTITUDE:
        return "student_attitude.zip", "student_attitude_card.json"
    return "student.zip", "student_card.json"


def git_commit() -> str | None:
    """The repository's commit, if this is a checkout."""
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], capture_output=True, text=True,
            cwd=Path(__file__).resolve().parent, timeout=5, check=False,
        )  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


def holdout_errors(
    network: StudentNetwork, untrained: StudentNetwork, data: Dataset, config: DistillConfig
) -> dict[str, float]:
    """Action MSE of the student and of its untrained initialisation on the held-out
    episodes: all of them, and those of iteration 0 (the expert's own states)."""
    _, held = data.split(config.holdout_every)
    expert_states = held & (data.iteration == 0)
    out: dict[str, float] = {}
    for key, mask in (("", held), ("_expert_states", expert_states)):
        x, y = data.inputs(config.history_steps)[mask], data.actions[mask]
        for who, net in (("", network), ("untrained_", untrained)):
            out[f"{who}holdout_action_mse{key}"] = action_mse(net, x, y)
    if config.control is ControlMode.ROTOR_SPEEDS and math.isfinite(out["holdout_action_mse"]):
        out["holdout_action_rms_rpm"] = rpm_per_action_unit(DEFAULT_PARAMS) * math.sqrt(
            out["holdout_action_mse"]
        )
    return out


def dataset_summary(data: Dataset, config: DistillConfig) -> dict[str, Any]:
    """Size, label failures and scenario families of the dataset."""
    train, held = data.split(config.holdout_every)
    families: dict[str, int] = {}
    for e in data.episodes:
        families[e.get("family", e["scenario"])] = (
            families.get(e.get("family", e["scenario"]), 0) + 1
        )
    return {
        "samples": len(data), "train_samples": int(train.sum()),
        "held_out_samples": int(held.sum()),
        "episodes": len(data.episodes), "iterations": data.iterations_done,
        "label_failures": int(np.sum(~data.label_ok)),
        "label_failure_rate": float(np.mean(~data.label_ok)) if len(data) else 0.0,
        "episodes_by_family": dict(sorted(families.items())),
    }  # fmt: skip


def base_card(config: DistillConfig, network: StudentNetwork, student_file: str) -> dict[str, Any]:
    """The card's fixed part: provenance, configuration, network, teacher."""
    return {
        "format": CARD_FORMAT,
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "git_commit": git_commit(),
        "machine": {"processor": platform.processor() or platform.machine(),
                    "cpus": os.cpu_count(), "python": platform.python_version()},
        "training_config": config.to_json(),
        "student": {
            "file": student_file, "sb3_policy": "ActorCriticPolicy (PPO)",
            "features": config.features, "net_arch": list(config.net_arch), "activation": "tanh",
            "actor_parameters": network.n_parameters,
            "observation_normalisation": "canonical frame + fixed mean/std (CanonicalNormalizer "
                                         "features extractor, stored in policy_kwargs)"
            if config.features == "canonical" else "fixed mean/std (ObservationNormalizer)",
            "control": config.control.value,
        },
        "teacher": {
            "expert": config.expert, "rti_iterations_per_step": config.label_iterations,
            "safety_margin_m": config.label_safety_margin_m, "slack_l1": config.label_slack_l1,
            "velocity_bound_mps": config.label_velocity_bound_mps,
            "rate_weight": config.label_rate_weight,
            "attitude_change_weight": config.label_attitude_change_weight,
            "note": "the expert's OCP with these changes labels the states (None: the "
                    "expert's value); see DistillConfig and cf_overtake.policies.iterated_mpc",
        },
    }  # fmt: skip


def inference(path: Path, observations: np.ndarray) -> dict[str, Any]:
    """Batch-1 inference time of the saved student through ``StudentPolicy.act``."""
    from cf_overtake.benchmark_policy import time_policy
    from cf_overtake.policies.student import StudentPolicy, load_student_policy

    policy = load_student_policy(path)
    if not isinstance(policy, StudentPolicy) or len(observations) == 0:
        return {}
    stats = time_policy(policy, observations, calls=20_000)
    return {"student_us": stats, "note": "batch 1 through StudentPolicy.act, this run's "
            "machine (the CPU may have been shared); scripts/benchmark.py policy is the "
            "reference measurement"}  # fmt: skip


def install(run_dir: str | Path, agents: str | Path | None = None) -> tuple[Path, Path]:
    """Copy a finished run's student and card into ``agents/`` (names by control mode).

    :raises FileNotFoundError: the run did not finish (no card, or no student).
    :raises ValueError: the card is not valid JSON, or names no control mode.
    """
    import json

    from cf_overtake.policies.registry import agents_dir

    folder = Path(run_dir)
    target = Path(agents) if agents is not None else agents_dir()
    cards = [p for p in (folder / "student_card.json", folder / "student_attitude_card.json")
             if p.is_file()]  # fmt: skip
    if not cards:
        raise FileNotFoundError(
            f"{folder} holds no student card: the run did not finish (resume it with "
            f"`python scripts/distill.py --resume {folder}`)"
        )
    try:
        card = json.loads(cards[0].read_text())
        zip_name, card_name = output_names(card["student"]["control"])
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as e:
        raise ValueError(
            f"{cards[0]} is not a readable student card ({type(e).__name__}: {e}); delete "
            f"it and write it again with `python scripts/distill.py --resume {folder}`"
        ) from None
    src_zip = folder / zip_name
    if not src_zip.is_file():
        raise FileNotFoundError(f"{src_zip} is missing: the run in {folder} did not finish")
    target.mkdir(parents=True, exist_ok=True)
    dst_zip, dst_card = target / zip_name, target / card_name
    shutil.copy2(src_zip, dst_zip)
    shutil.copy2(cards[0], dst_card)
    return dst_zip, dst_card
