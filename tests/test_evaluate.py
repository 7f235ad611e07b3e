"""scripts/evaluate.py and cf_overtake.evaluate: metrics, JSON keys, figures, video."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cf_overtake.evaluate import EvalConfig, evaluate


@pytest.mark.slow
def test_evaluation_json_has_its_keys_and_sane_values(tmp_path: Path, load_script) -> None:
    out = tmp_path / "eval.json"
    code = load_script("evaluate").main(
        ["--policy", "mpc", "--scenario", "seed", "--episodes", "2", "--workers", "2",
         "--json", str(out), "--quiet"]
    )  # fmt: skip
    assert code == 0
    metrics = json.loads(out.read_text())
    for key in ("episodes", "success_rate", "collision_rate", "min_separation_m", "compute_ms"):
        assert key in metrics
    assert set(metrics["compute_ms"]) >= {"median", "p95", "max"}
    assert metrics["episodes"] == 2
    assert metrics["success_rate"] == 1.0 and metrics["collision_rate"] == 0.0
    assert 0 < metrics["compute_ms"]["median"] < metrics["compute_ms"]["budget_ms"]
    assert metrics["min_separation_m"]["min"] > 0.138


@pytest.mark.slow
def test_figures_and_video_of_a_representative_episode(tmp_path: Path) -> None:
    config = EvalConfig(policy="mpc", scenario="crossing", episodes=1, workers=1)
    metrics = evaluate(config, plots_dir=tmp_path / "plots", video_path=tmp_path / "ep.mp4",
                       progress=False)  # fmt: skip
    assert metrics["representative_seed"] == config.seed
    pngs = sorted(p.name for p in (tmp_path / "plots").glob("*.png"))
    assert pngs == ["mpc_crossing_rotors.png", "mpc_crossing_states.png",
                    "mpc_crossing_trajectory.png"]  # fmt: skip
    assert (tmp_path / "ep.mp4").stat().st_size > 10_000


def test_bad_policy_name_exits_with_a_message(
    capsys: pytest.CaptureFixture[str], load_script
) -> None:
    assert load_script("evaluate").main(["--policy", "nope", "--episodes", "1", "--quiet"]) == 2
    assert "unknown policy 'nope'" in capsys.readouterr().err


def test_zero_episodes_is_rejected() -> None:
    with pytest.raises(ValueError, match="episodes"):
        evaluate(EvalConfig(episodes=0), progress=False)
