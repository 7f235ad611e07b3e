"""scripts/evaluate.py and cf_overtake.evaluate: metrics, JSON keys, figures, video."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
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
    compute = metrics["compute_ms"]
    assert 0 < compute["median"] <= compute["p95"] <= compute["max"]
    assert compute["budget_ms"] == pytest.approx(20.0)  # the env's control period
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


# ---------------------------------------------------------------- fast doubles
class _Hover:
    """Hovers; ``status`` is "filtered" on the steps where ``filtered(k)`` holds."""

    def __init__(self, filtered=None) -> None:  # noqa: ANN001
        from cf_overtake.envs.actions import rpm_to_action
        from cf_overtake.params import DEFAULT_PARAMS
        from cf_overtake.policies import PolicyDiagnostics

        self._action = rpm_to_action(np.full(4, DEFAULT_PARAMS.hover_rpm), DEFAULT_PARAMS)
        self._filtered = filtered
        self._k = 0
        self.interventions = 0
        self._diag = PolicyDiagnostics(compute_ms=0.01)
        if filtered is None:
            del self.interventions  # not a filter

    def reset(self) -> None:
        self._k = 0

    def act(self, obs):  # noqa: ANN001, ANN201
        from cf_overtake.policies import PolicyDiagnostics

        status = "filtered" if self._filtered and self._filtered(self._k) else "ok"
        self._k += 1
        self._diag = PolicyDiagnostics(compute_ms=0.01, status=status)
        return self._action.astype(np.float32)

    @property
    def diagnostics(self):  # noqa: ANN201
        return self._diag


def _strict(text: str) -> dict:
    """Parse as a strict parser would (NaN / Infinity are not JSON)."""

    def refuse(constant: str) -> None:
        raise ValueError(f"non-standard JSON constant {constant}")

    return json.loads(text, parse_constant=refuse)


@pytest.fixture
def fast(monkeypatch: pytest.MonkeyPatch):  # noqa: ANN201
    """evaluate() with a hovering policy (the policy argument is still validated)."""
    import cf_overtake.evaluate as ev

    made: dict = {"policy": _Hover()}
    monkeypatch.setattr(ev, "_make_policy", lambda config, env=None: made["policy"])
    return made


def test_bad_output_paths_are_refused_before_any_episode(
    tmp_path: Path, load_script, monkeypatch: pytest.MonkeyPatch, capsys
) -> None:
    import cf_overtake.evaluate as ev

    def no_episode(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
        raise AssertionError("an episode ran before the output paths were checked")

    monkeypatch.setattr(ev, "run_episode", no_episode)
    (tmp_path / "file").write_text("x")
    cases = {
        ("--json", "/proc/x.json"): "cannot write",
        ("--json", str(tmp_path)): "is a folder",
        ("--video", "/proc/v.mp4"): "cannot write",
        ("--video", str(tmp_path / "v.gif")): ".mp4",
        ("--plots", str(tmp_path / "file")): "not a folder",
        ("--json", str(tmp_path / "file" / "x.json")): "not a folder",
    }
    for argv, message in cases.items():
        assert load_script("evaluate").main([*argv, "--episodes", "1", "--quiet"]) == 2
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1, err


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--policy", "mpc", "--filter"], "student"),
        (["--mass-rand", "-0.5"], "--mass-rand"),
        (["--workers", "0"], "--workers"),
        (["--episodes", "0"], "--episodes"),
        (["--policy", "missing.zip"], "not found"),
        (["--scenario", "nope"], "seed"),
    ],
)
def test_bad_arguments_are_one_line_and_exit_2(
    argv: list[str], message: str, load_script, capsys, tmp_path: Path
) -> None:
    with pytest.raises(SystemExit) as exited:
        code = load_script("evaluate").main([*argv, "--quiet", "--json", str(tmp_path / "m.json")])
        raise SystemExit(code)
    assert exited.value.code == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "m.json").exists() or "complete" in (tmp_path / "m.json").read_text()


def test_results_are_written_per_episode_and_kept_on_ctrl_c(
    tmp_path: Path, fast: dict, monkeypatch: pytest.MonkeyPatch, load_script, capsys
) -> None:
    import cf_overtake.evaluate as ev

    out = tmp_path / "m.json"
    seen: list[dict] = []
    real = ev.run_episode

    def episode(env, policy, seed, **kwargs):  # noqa: ANN001, ANN003, ANN202
        if out.exists():
            seen.append(_strict(out.read_text()))
        if seed == 1002:
            raise KeyboardInterrupt
        return real(env, policy, seed, **kwargs)

    monkeypatch.setattr(ev, "run_episode", episode)
    argv = ["--episodes", "4", "--seed", "1000", "--workers", "1", "--json", str(out), "--quiet"]
    assert load_script("evaluate").main(argv) == 130
    err = capsys.readouterr().err
    assert "2 finished episode(s)" in err and "Traceback" not in err
    assert [s["episodes"] for s in seen] == [0, 1, 2]  # written after each episode
    partial = _strict(out.read_text())
    assert partial["complete"] is False and partial["interrupted"] is True
    assert [e["seed"] for e in partial["per_episode"]] == [1000, 1001]
    assert partial["episodes_planned"] == 4


def test_metrics_are_standard_json_with_null_for_missing_values(tmp_path: Path, fast: dict) -> None:
    out = tmp_path / "m.json"
    config = EvalConfig(episodes=2, workers=1, max_steps=5)  # too short to succeed
    evaluate(config, json_path=out, progress=False)
    metrics = _strict(out.read_text())
    assert metrics["complete"] is True and metrics["success_rate"] == 0.0
    assert metrics["time_to_target_s"] == {"median": None, "max": None}
    assert metrics["per_episode"][0]["time_to_target_s"] is None
    assert metrics["intervention_rate"] is None  # not a filter


def test_intervention_rate_per_scenario_and_an_expert_that_flies_most_steps(
    tmp_path: Path, fast: dict
) -> None:
    config = EvalConfig(episodes=2, workers=1, max_steps=10)
    fast["policy"] = _Hover(filtered=lambda k: k % 5 == 0)  # 2 of 10 steps
    metrics = evaluate(config, json_path=tmp_path / "a.json", progress=False)
    assert metrics["intervention_rate"] == pytest.approx(0.2)
    assert metrics["by_scenario"]["seed"]["intervention_rate"] == pytest.approx(0.2)
    assert metrics["expert_flew_most_steps"] is False and "note" not in metrics
    assert metrics["per_episode"][0]["interventions"] == 2

    fast["policy"] = _Hover(filtered=lambda k: k % 5 != 0)  # 8 of 10 steps
    metrics = evaluate(config, json_path=tmp_path / "b.json", progress=False)
    assert metrics["intervention_rate"] == pytest.approx(0.8)
    assert metrics["expert_flew_most_steps"] is True
    assert "expert flew most" in metrics["note"]
    assert _strict((tmp_path / "b.json").read_text())["expert_flew_most_steps"] is True


def test_episode_limit_and_cli_defaults_come_from_their_single_source(load_script) -> None:
    import gymnasium as gym

    from cf_overtake.evaluate import DEFAULT_ENV_OPTIONS

    assert EvalConfig().episode_limit() == gym.spec("CfOvertake-v0").max_episode_steps
    assert EvalConfig(max_steps=7).episode_limit() == 7
    args = load_script("evaluate").build_parser().parse_args([])
    config = EvalConfig()
    assert (args.policy, args.scenario, args.episodes, args.seed, args.workers) == (
        config.policy,
        config.scenario,
        config.episodes,
        config.seed,
        config.workers,
    )
    assert args.action_delay == DEFAULT_ENV_OPTIONS["action_delay_steps"]
    assert args.jitter == DEFAULT_ENV_OPTIONS["start_jitter_m"]
    assert args.mass_rand == DEFAULT_ENV_OPTIONS["randomize"]["mass"]
    assert (args.observation_delay, args.motor_lag, args.inertia_rand) == (0, 0.0, 0.0)


class _Zigzag:
    """Attitude mode: roll setpoint alternating +-2 deg about level from the first step,
    pitch 0, thrust near hover (known setpoint steps)."""

    def __init__(self) -> None:
        from cf_overtake.envs.actions import MAX_TILT_RAD
        from cf_overtake.policies import PolicyDiagnostics

        self._roll = np.radians(2.0) / MAX_TILT_RAD
        self._k = 0
        self._diag = PolicyDiagnostics(compute_ms=0.01)

    def reset(self) -> None:
        self._k = 0

    def act(self, obs):  # noqa: ANN001, ANN201
        self._k += 1
        sign = 1.0 if self._k % 2 else -1.0
        return np.array([sign * self._roll, 0.0, 0.0, -0.3], np.float32)

    @property
    def diagnostics(self):  # noqa: ANN201
        return self._diag


def test_setpoint_steps_are_measured_from_the_hover_in_attitude_mode(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import cf_overtake.evaluate as ev
    from cf_overtake.envs.actions import setpoint_steps_deg

    monkeypatch.setattr(ev, "_make_policy", lambda config, env=None: _Zigzag())
    config = EvalConfig(episodes=1, workers=1, max_steps=10, env_options={"control": "attitude"})
    metrics = evaluate(config, progress=False)
    steps = metrics["setpoint_steps_deg"]
    # from level to +2 deg (2 deg on roll, 0 on pitch), then 4 deg steps on roll
    expected = np.sqrt((2.0**2 + 9 * 4.0**2) / 20)
    assert steps["rms"] == pytest.approx(expected, rel=1e-5)
    assert steps["max"] == pytest.approx(4.0, rel=1e-5)
    assert metrics["per_episode"][0]["setpoint_step_max_deg"] == pytest.approx(4.0, rel=1e-5)
    # rotor speeds: no setpoints, no figure
    assert (
        evaluate(EvalConfig(episodes=1, workers=1, max_steps=3), progress=False)[
            "setpoint_steps_deg"
        ]
        is None
    )
    # non-finite setpoints are left out, not averaged in
    rms, largest = setpoint_steps_deg(np.array([[0.0, 0.0], [1.0, 0.0], [np.nan, 0.0], [3.0, 0.0]]))
    assert rms == pytest.approx(np.sqrt(1 / 2)) and largest == 1.0
    assert all(np.isnan(setpoint_steps_deg(np.zeros((1, 2)))))
