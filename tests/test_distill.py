"""scripts/distill.py --quick end to end: DAgger data on disk, a student that beats its
untrained self, a zip PPO.load opens, a card with its fields, resume and install."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from cf_overtake.distill import (
    Dataset,
    DistillConfig,
    beta_schedule,
    distill,
    install,
    quick_config,
)

torch.set_num_threads(1)  # FACTS.md §4
REPO = Path(__file__).resolve().parents[1]


def _script(name: str):  # noqa: ANN202
    spec = importlib.util.spec_from_file_location(name, REPO / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("distill") / "run"
    code = _script("distill").main(["--quick", "--quiet", "--run-dir", str(folder)])
    assert code == 0
    return folder


def test_quick_run_improves_clearly_over_the_untrained_student(run: Path) -> None:
    """Action error on held-out episodes of the expert's own states, and on all of them."""
    card = json.loads((run / "student_card.json").read_text())
    t = card["training"]
    trained, untrained = (
        t["holdout_action_mse_expert_states"],
        t["untrained_holdout_action_mse_expert_states"],
    )
    assert trained < 0.2 * untrained
    assert t["holdout_action_mse"] < 0.5 * t["untrained_holdout_action_mse"]


def test_card_has_its_fields(run: Path) -> None:
    card = json.loads((run / "student_card.json").read_text())
    for key in ("training_config", "dataset", "training", "evaluation", "inference", "student"):
        assert key in card
    assert card["dataset"]["samples"] > 0 and card["dataset"]["iterations"] == 2
    assert card["training_config"]["iterations"] == 2
    assert set(card["evaluation"]["student"]) == {"seed"}
    assert 0.0 <= card["evaluation"]["student"]["seed"]["success_rate"] <= 1.0
    assert card["inference"]["student_us"]["median"] > 0
    assert card["student"]["size_bytes"] == (run / "student.zip").stat().st_size


def test_saved_zip_opens_with_ppo_load_and_matches_the_fast_path(run: Path) -> None:
    from stable_baselines3 import PPO

    from cf_overtake.policies import load_policy

    model = PPO.load(run / "student.zip", device="cpu")
    data, _ = Dataset.load(run)
    obs = data.observations[:50]
    expected, _ = model.predict(obs, deterministic=True)
    policy = load_policy(run / "student.zip", {"action_delay_steps": 1})
    np.testing.assert_allclose(np.array([policy.act(o) for o in obs]), expected, atol=2e-5)


def test_dataset_on_disk_carries_its_config_and_every_iteration(run: Path) -> None:
    data, config = Dataset.load(run)
    assert config == quick_config()
    assert set(np.unique(data.iteration)) == {0, 1}
    assert len(data.episodes) == 2 * config.episodes_per_iteration
    assert data.observations.shape == (len(data), 26) and data.actions.shape == (len(data), 4)
    assert np.all(np.abs(data.actions) <= 1.0)
    betas = {e["iteration"]: e["beta"] for e in data.episodes}
    assert betas == {0: 1.0, 1: beta_schedule(config, 1)}


def test_resume_extends_a_run_and_refuses_changed_data_settings(run: Path, tmp_path: Path) -> None:
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(run, copy)
    before, _ = Dataset.load(copy)
    with pytest.raises(ValueError, match="scenarios"):
        distill(quick_config(iterations=3, scenarios=("crossing",)), copy, resume=True,
                progress=False)  # fmt: skip
    card = distill(quick_config(iterations=3, episodes_per_iteration=2, final_epochs=5,
                                eval_episodes=1), copy, resume=True, progress=False)  # fmt: skip
    after, _ = Dataset.load(copy)
    assert card["dataset"]["iterations"] == 3
    assert len(after) > len(before)
    np.testing.assert_array_equal(after.observations[: len(before)], before.observations)
    with pytest.raises(FileExistsError):
        distill(quick_config(), copy, progress=False)


def test_ppo_fine_tuning_runs_from_the_distilled_student(run: Path) -> None:
    from cf_overtake.distill import _load_latest, finetune
    from cf_overtake.policies.student import StudentNetwork

    config = quick_config()
    model = _load_latest(run, config)
    before = StudentNetwork.from_sb3(model.policy).weights[0].copy()
    info = finetune(model, config, 600, progress=False)
    assert info["steps"] == 600 and info["value_warmup_steps"] == 180
    assert model.num_timesteps >= 600
    after = StudentNetwork.from_sb3(model.policy).weights[0]
    assert not np.array_equal(before, after)  # the actor moved after the critic warm-up


def test_install_copies_zip_and_card(run: Path, tmp_path: Path) -> None:
    zip_path, card_path = install(run, tmp_path / "agents")
    assert zip_path.read_bytes() == (run / "student.zip").read_bytes()
    assert json.loads(card_path.read_text())["format"].startswith("cf-overtake student card")


def test_config_rejects_eval_seeds_inside_the_training_seeds() -> None:
    with pytest.raises(ValueError, match="overlap"):
        DistillConfig(eval_seed=1_000_000)
