"""The DAgger run: iterations of rollouts + training, selection, evaluation, card.

Iteration i rolls out the mixture policy pi_i = beta_i expert + (1 - beta_i) student
(per step: the expert's action with probability beta_i, else the student's), labels
*every* visited state with the expert's action, aggregates the labels, and retrains
the student on all of them (Ross et al., 2011). Iteration 0 has beta = 1 (behaviour
cloning); the later ones visit the states the student itself drives into, which is
what cures the covariate shift of behaviour cloning.

After every iteration the student is flown alone on validation seeds (cheap: no MPC in
the loop), which gives the learning curve (success against labelled episodes) and the
candidates of the model selection.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np

from cf_overtake.distill.card import (
    base_card,
    dataset_summary,
    holdout_errors,
    inference,
    output_names,
)
from cf_overtake.distill.config import DATA_FIELDS, DistillConfig
from cf_overtake.distill.dataset import Dataset, Manifest, save_iteration
from cf_overtake.distill.evaluation import (
    best_entry,
    evaluate_policy_file,
    mean_success,
    validation_score,
)
from cf_overtake.distill.rollouts import RolloutPool, collect
from cf_overtake.distill.training import finetune, make_student_model, train_student
from cf_overtake.jsonio import write_json
from cf_overtake.policies.student import StudentNetwork

__all__ = ["distill", "check_resume", "check_env_options", "load_student_model"]


def load_student_model(path: Path, config: DistillConfig, data: Dataset) -> Any:
    """A saved student as a PPO model bound to a training env (to train it further).

    The model is rebuilt from the run's configuration and its weights are read by the
    student file's checked loader (``torch.load(weights_only=True)``): resuming a run
    folder someone else made never unpickles anything from it (``PPO.load`` would)."""
    import torch

    from cf_overtake.distill.training import make_student_model
    from cf_overtake.policies.student_file import read_student_weights

    model = make_student_model(config, data)
    _, weights = read_student_weights(path)
    state = {k: torch.as_tensor(v, dtype=torch.float32) for k, v in weights.items()}
    model.policy.load_state_dict(state)
    return model


def check_env_options(config: DistillConfig) -> None:
    """Build (and close) one env with the run's options, so that an unknown or bad env
    option is refused before a run folder is created or an episode runs.

    :raises ValueError: naming ``env_options`` / ``rollout_env_overrides`` and the
        env's own complaint.
    """
    import inspect

    import gymnasium as gym

    import cf_overtake  # noqa: F401  (registers the env)
    from cf_overtake.envs.cf_overtake_env import CfOvertakeEnv
    from cf_overtake.params import CrazyflieParams, FirmwareParams

    known = set(inspect.signature(CfOvertakeEnv).parameters) - {"scenario"}
    for label, options in (("env_options", config.env_options),
                           ("rollout_env_overrides", config.rollout_env_overrides)):  # fmt: skip
        unknown = sorted(set(options) - known)
        if unknown:
            raise ValueError(
                f"{label} has unknown env option(s) {unknown}; the env takes {sorted(known)}"
            )
        for name, kind in (("params", CrazyflieParams), ("firmware", FirmwareParams)):
            if name in options and not isinstance(options[name], kind):
                raise ValueError(
                    f"{label} {name} must be a {kind.__name__} (the env's default when "
                    f"left out), got {options[name]!r}"
                )
    kwargs = {**config.env_kwargs(config.scenarios[0]), **config.rollout_env_overrides}
    try:
        gym.make("CfOvertake-v0", **kwargs).close()
    except (TypeError, ValueError, AttributeError) as e:  # the env's check of a value
        message = str(e).split(" was raised from the environment creator")[0]
        raise ValueError(f"env_options {config.env_options}: {message}") from None


def check_resume(folder: Path, config: DistillConfig) -> Manifest:
    """The manifest of a run to resume with ``config``, or a ``ValueError`` saying why not.

    The data-shaping fields must be unchanged, and the run can only be extended: asking
    for fewer iterations than are done would throw finished work away.
    """
    manifest = Manifest.load(folder)
    saved = manifest.config
    changed = [f for f in DATA_FIELDS if getattr(saved, f) != getattr(config, f)]
    if changed:
        raise ValueError(
            f"cannot resume {folder} with different {changed}: they made its dataset and "
            "network; start a new run folder instead"
        )
    done = manifest.iterations_done
    zip_name, card_name = output_names(config.control)
    if config.iterations < done:
        raise ValueError(
            f"{folder} has {done} DAgger iterations done; --iterations {config.iterations} "
            f"would throw some away: pass --iterations {done} or more"
        )
    if config.iterations == done and (folder / card_name).is_file():
        raise ValueError(
            f"{folder} is finished ({done} iterations, {card_name}); pass --iterations "
            f"{done + 1} or more to extend it"
        )
    return manifest


def distill(
    config: DistillConfig,
    run_dir: str | Path,
    *,
    resume: bool = False,
    progress: bool = True,
) -> dict[str, Any]:
    """Run (or resume and extend) DAgger; save the student and its card in ``run_dir``;
    return the card.

    :param resume: continue from ``run_dir``'s manifest up to ``config.iterations`` (its
        data-shaping fields must be unchanged; see :func:`check_resume`).
    :raises FileExistsError: ``run_dir`` holds a run and ``resume`` is False.
    """
    import torch

    torch.set_num_threads(1)  # 2 threads spin-wait on 2-core machines (~20x slower)
    folder = Path(run_dir)
    t_start = time.perf_counter()
    check_env_options(config)  # before the folder is made
    if resume:
        manifest = check_resume(folder, config)
        manifest.config = config  # its data-shaping fields equal the saved ones
        data, _ = Dataset.load(folder)
        model = load_student_model(folder / manifest.iterations[-1]["student"], config, data)
    else:
        if (folder / "manifest.json").exists():
            raise FileExistsError(
                f"{folder} holds a run already: resume it (--resume {folder}) or choose a "
                "new folder"
            )
        manifest, data, model = Manifest(config), Dataset(), None
    folder.mkdir(parents=True, exist_ok=True)
    untrained_path = folder / "untrained_student.npz"
    todo = range(manifest.iterations_done, config.iterations)
    with RolloutPool(config) if len(todo) else contextlib.nullcontext() as pool:
        for it in todo:
            student = None if model is None else StudentNetwork.from_sb3(model.policy)
            t0 = time.perf_counter()
            records = collect(pool, config, it, student, progress)
            data.add(records)
            rollout_s = time.perf_counter() - t0
            if model is None:
                model = make_student_model(config, data)
                # The same network before any gradient step: the baseline of the card.
                StudentNetwork.from_sb3(model.policy).save_npz(untrained_path)
            last = it == config.iterations - 1
            epochs = config.final_epochs if last else config.epochs_per_iteration
            hist = train_student(model.policy, data, config, epochs, progress=progress,
                                 desc=f"DAgger {it} training")  # fmt: skip
            log = {
                "iteration": it, "beta": records[0].beta, "episodes": len(records),
                "samples": int(sum(r.steps for r in records)), "dataset_samples": len(data),
                "dataset_episodes": len(data.episodes),
                "rollout_success_rate": float(np.mean([r.success for r in records])),
                "rollout_collision_rate": float(np.mean([r.collision for r in records])),
                "student_fraction": float(np.mean([1 - np.mean(r.expert_applied)
                                                   for r in records])),
                "label_failures": int(sum(np.sum(~r.label_ok) for r in records)),
                "rollout_s": rollout_s, "train_s": hist["wall_time_s"],
                "train_mse": hist["train_mse"][-1] if hist["train_mse"] else None,
                "holdout_mse": hist["holdout_mse"][-1] if hist["holdout_mse"] else None,
            }  # fmt: skip
            save_iteration(folder, data, it, model, manifest, log)
            log.update(_validate(folder, manifest, config, progress))
            manifest.iterations[-1]["log"] = log
            manifest.save(folder)
    if model is None:
        raise RuntimeError("no student was trained: config.iterations must be >= 1")
    return _finish(folder, manifest, data, config, t_start, progress)


def _validate(
    folder: Path, manifest: Manifest, config: DistillConfig, progress: bool
) -> dict[str, Any]:
    """Fly the latest student alone on the validation seeds: one point of the learning
    curve, and the score of the model selection."""
    if config.validation_episodes == 0:
        return {}
    return {"validation": validation_score(folder / manifest.iterations[-1]["student"],
                                           config, progress)}  # fmt: skip


def _finish(
    folder: Path, manifest: Manifest, data: Dataset, config: DistillConfig, t_start: float,
    progress: bool,
) -> dict[str, Any]:  # fmt: skip
    """Select the student, evaluate it, write the card."""
    from cf_overtake.policies.student_file import read_student

    zip_name, card_name = output_names(config.control)
    best = best_entry(manifest.iterations[-config.select_from_last :])
    path = folder / zip_name
    tmp = folder / (zip_name + ".tmp")
    shutil.copy2(folder / best["student"], tmp)
    os.replace(tmp, path)
    network, _ = read_student(path)
    untrained = folder / "untrained_student.npz"
    card = base_card(config, network, zip_name)
    card["dataset"] = dataset_summary(data, config)
    card["training"] = {
        "iterations": [e["log"] for e in manifest.iterations],
        "learning_curve": [
            {"iteration": e["iteration"], "labelled_episodes": e["log"]["dataset_episodes"],
             "labelled_samples": e["log"]["dataset_samples"],
             **{f"validation_{k}": v for k, v in e["log"]["validation"].items()}}
            for e in manifest.iterations if "validation" in e["log"]
        ],
        **(holdout_errors(network, StudentNetwork.load_npz(untrained), data, config)
           if untrained.is_file() else {}),
    }  # fmt: skip
    card["selection"] = {
        "chosen": best["student"], "iteration": best["iteration"],
        "from_last": config.select_from_last, "scenarios": list(config.validation_scenarios),
        "episodes": config.validation_episodes, "seed": config.validation_seed,
    }  # fmt: skip
    card["evaluation"] = _evaluate_all(str(path), config, progress)
    if config.finetune_steps > 0:
        card["finetune"] = _finetune_and_compare(folder, path, config, data, card, progress)
    _, held = data.split(config.holdout_every)
    card["inference"] = inference(path, data.observations[held][:2000])
    card["student"]["size_bytes"] = path.stat().st_size
    card["wall_time_s"] = time.perf_counter() - t_start
    card["wall_time_note"] = "this invocation only (a resumed run adds to the earlier ones)"
    write_json(folder / card_name, card)
    return card


def _evaluate_all(path: str, config: DistillConfig, progress: bool) -> dict[str, Any]:
    t0 = time.perf_counter()
    out: dict[str, Any] = {"seed": config.eval_seed, "env_options": dict(config.env_options)}
    out["student"] = evaluate_policy_file(path, config, progress=progress)
    if config.eval_expert:
        out["expert"] = evaluate_policy_file(config.expert, config, progress=progress)
    if config.eval_filter_episodes:  # either control mode: the filter predicts with its model
        plan = {n: config.eval_filter_episodes for n in config.eval_scenarios[:1]}
        out["student_filtered"] = evaluate_policy_file(
            path, config, plan, {"safety_filter": True}, progress
        )
    if "expert" in out:
        out["success_gap_pp"] = {
            name: 100.0
            * (out["expert"][name]["success_rate"] - out["student"][name]["success_rate"])
            for name in out["student"]
        }
    out["wall_time_s"] = time.perf_counter() - t0
    return out


def _finetune_and_compare(
    folder: Path, path: Path, config: DistillConfig, data: Dataset, card: dict[str, Any],
    progress: bool,
) -> dict[str, Any]:  # fmt: skip
    """Fine-tune with PPO, evaluate on the same seeds, keep whichever student is better."""
    distilled = folder / "student_distilled.zip"
    shutil.copy2(path, distilled)
    model = load_student_model(path, config, data)
    info = finetune(model, config, config.finetune_steps, progress)
    tuned = folder / "student_finetuned.zip"
    from cf_overtake.policies.student_file import save_student

    save_student(model, tuned)
    before = card["evaluation"]["student"]
    after = evaluate_policy_file(str(tuned), config, progress=progress)
    helps = mean_success(after) > mean_success(before)
    if helps:
        shutil.copy2(tuned, path)
    return {**info, "evaluation_after": after, "mean_success_before": mean_success(before),
            "mean_success_after": mean_success(after), "helps": helps,
            "kept": "finetuned" if helps else "distilled"}  # fmt: skip
