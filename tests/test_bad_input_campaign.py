"""Bad input, interrupts and outputs on the same path, as a new user meets them (issue
20): each is one line on stderr (exit 2) or a true message, before anything is created,
and nothing finished is lost or overwritten."""

from __future__ import annotations

import json
import re
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
from conftest import REPO, load_script


@pytest.fixture(scope="module")
def distill_script() -> ModuleType:
    return load_script("distill")


# ---------------------------------------------------------------- distill.py
@pytest.mark.parametrize(
    "argv, message",
    [
        (["--env-options", '{"action_delay_step": 1}'], "unknown env option(s)"),
        (["--env-options", '{"action_delay_steps": -3}'], "--env-options"),
        (["--env-options", '{"params": "x"}'], "params must be a CrazyflieParams"),
        (["--env-options", '{"firmware": null}'], "firmware must be a FirmwareParams"),
        (["--features", "nope"], "--features must be 'canonical' or 'observation'"),
        (["--seed", "-1"], "--seed must be an integer"),
        (["--eval-seed", "-5"], "--eval-seed must be an integer"),
        (["--control", "attitude", "--env-options", '{"control": "rotor_speeds"}'],
         "--control attitude contradicts"),
    ],
)  # fmt: skip
def test_distill_refuses_bad_settings_in_one_line_before_the_run_folder_exists(
    distill_script: ModuleType,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    argv: list[str],
    message: str,
) -> None:
    run_dir = tmp_path / "run"
    assert distill_script.main(["--quick", "--quiet", "--run-dir", str(run_dir), *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1
    assert not run_dir.exists()


def test_distill_argument_errors_are_one_line_pointing_at_help(
    distill_script: ModuleType, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as stop:
        distill_script.main(["--iterations", "x"])
    assert stop.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--iterations" in err[0] and "see --help" in err[0]


def test_distill_install_from_a_corrupt_card_is_one_line_naming_it(
    distill_script: ModuleType, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "student_card.json").write_text("{")
    assert distill_script.main(["--install-from", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "student_card.json" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


def test_distill_resume_from_a_corrupt_manifest_names_the_file(
    distill_script: ModuleType, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "manifest.json").write_text("{not json")
    assert distill_script.main(["--quiet", "--resume", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert str(tmp_path / "manifest.json") in err and "Traceback" not in err


def test_distill_interrupted_in_iteration_0_does_not_promise_a_resume(
    distill_script: ModuleType,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import cf_overtake.distill as distill_pkg

    def interrupted(config: object, run_dir: Path, **_: object) -> dict:
        Path(run_dir).mkdir(parents=True, exist_ok=True)  # what distill() does first
        raise KeyboardInterrupt

    monkeypatch.setattr(distill_pkg, "distill", interrupted)
    run_dir = tmp_path / "run"
    assert distill_script.main(["--quick", "--quiet", "--run-dir", str(run_dir)]) == 130
    err = capsys.readouterr().err
    assert "nothing was saved" in err and "--resume" not in err


def test_distill_interrupted_after_finished_iterations_says_how_many_and_resume(
    distill_script: ModuleType,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import cf_overtake.distill as distill_pkg
    from cf_overtake.distill import Manifest

    def interrupted(config: object, run_dir: Path, **_: object) -> dict:
        folder = Path(run_dir)
        for rel in ("data/iter_0.npz", "students/iter_0.zip"):
            (folder / rel).parent.mkdir(parents=True, exist_ok=True)
            (folder / rel).write_bytes(b"")
        entry = {"iteration": 0, "data": "data/iter_0.npz", "student": "students/iter_0.zip"}
        Manifest(config, [entry]).save(folder)  # type: ignore[arg-type]
        raise KeyboardInterrupt

    monkeypatch.setattr(distill_pkg, "distill", interrupted)
    run_dir = tmp_path / "run"
    assert distill_script.main(["--quick", "--quiet", "--run-dir", str(run_dir)]) == 130
    err = capsys.readouterr().err
    assert "1 finished DAgger iteration(s) are saved" in err and f"--resume {run_dir}" in err


def test_check_env_options_names_the_bad_key_without_building_a_run() -> None:
    from cf_overtake.distill import quick_config
    from cf_overtake.distill.run import check_env_options

    check_env_options(quick_config())  # the defaults are fine
    with pytest.raises(ValueError, match="rollout_env_overrides has unknown"):
        check_env_options(quick_config(rollout_env_overrides={"terminate_on_succes": False}))


def _json(path: Path) -> dict:
    return json.loads(path.read_text())


# ---------------------------------------------------------------- MPC settings
@pytest.mark.parametrize(
    "key, value, message",
    [
        ("safety_margin_m", -0.13, "safety_margin_m must lie in [0.0, 1.0] m"),
        ("safety_margin_m", float("nan"), "safety_margin_m"),
        ("control_scale_rpm", 0.0, "control_scale_rpm must lie in (0.0"),
        ("max_tilt_rad", float("inf"), "max_tilt_rad"),
        ("max_yaw_rate_radps", -1.0, "max_yaw_rate_radps"),
        ("terminal_weight", float("nan"), "terminal_weight must be finite"),
        ("attitude_q_diag", [float("nan")] * 9, "attitude_q_diag"),
    ],
)
def test_mpc_settings_out_of_their_physical_range_are_refused(
    key: str, value: object, message: str
) -> None:
    from cf_overtake.mpc.config import MPCConfig, SettingsError

    with pytest.raises(SettingsError, match=re.escape(message)):
        MPCConfig.from_dict({key: value}, "test")


def _expert_file(tmp_path: Path, line: str, replacing: str) -> Path:
    text = (REPO / "agents" / "mpc_expert.toml").read_text()
    assert replacing in text
    path = tmp_path / "expert.toml"
    path.write_text(text.replace(replacing, line))
    return path


@pytest.mark.parametrize(
    "line, replacing",
    [
        ("safety_margin_m = -0.13", "safety_margin_m = 0.01"),
        ("safety_margin_m = nan", "safety_margin_m = 0.01"),
        ("control_scale_rpm = 0.0", "control_scale_rpm = 1000.0"),
    ],
)
def test_evaluate_and_fly_refuse_an_unsafe_expert_file_before_building_a_solver(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    line: str,
    replacing: str,
) -> None:
    from cf_overtake.hardware import app
    from cf_overtake.hardware.app import FlyArgs

    monkeypatch.setenv("CF_OVERTAKE_CACHE", str(tmp_path / "cache"))
    path = str(_expert_file(tmp_path, line, replacing))
    evaluate = load_script("evaluate")
    assert evaluate.main(["--policy", path, "--episodes", "1", "--workers", "1", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert line.split()[0] in err and len(err.strip().splitlines()) == 1
    assert app.main(FlyArgs(sim=True, fast=True, live=False, policy=path)) == 2
    err = capsys.readouterr().err
    assert line.split()[0] in err and "Traceback" not in err
    assert not (tmp_path / "cache").exists()  # nothing half-built


# ---------------------------------------------------------------- evaluate.py
class _Hover:
    """Hovers at the model's hover speed (no solver, no network)."""

    def __init__(self) -> None:
        from cf_overtake.envs.actions import rpm_to_action
        from cf_overtake.params import DEFAULT_PARAMS
        from cf_overtake.policies import PolicyDiagnostics

        self._action = rpm_to_action(np.full(4, DEFAULT_PARAMS.hover_rpm), DEFAULT_PARAMS)
        self.diagnostics = PolicyDiagnostics(compute_ms=0.01)

    def reset(self) -> None:
        pass

    def act(self, obs: np.ndarray) -> np.ndarray:
        return self._action.astype(np.float32)


@pytest.fixture
def no_episode(monkeypatch: pytest.MonkeyPatch) -> None:
    import cf_overtake.evaluate as ev

    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError("an episode (or its env) was made before the refusal")

    monkeypatch.setattr(ev, "run_episode", refuse)
    monkeypatch.setattr(ev, "_make_env", refuse)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--json", "{d}/x.mp4", "--video", "{d}/x.mp4"], "--json and --video are the same path"),
        (["--json", "{d}/out", "--plots", "{d}/out"], "--json and --plots are the same path"),
        (["--video", "{d}/out.mp4", "--plots", "{d}/out.mp4"], "--video and --plots"),
        (["--camera", "wide"], "--camera picks the video's camera"),
        (["--compare", "mpc", "nn", "--video", "{d}/c.mp4", "--json", "{d}/c.json"],
         "--compare writes only"),
        (["--compare", "mpc", "nn", "--video", "{d}/c.mp4", "--plots", "{d}/p"],
         "--compare writes only"),
    ],
)  # fmt: skip
def test_evaluate_refuses_outputs_that_collide_and_flags_that_do_nothing(
    tmp_path: Path,
    no_episode: None,
    capsys: pytest.CaptureFixture[str],
    argv: list[str],
    message: str,
) -> None:
    argv = [a.format(d=tmp_path) for a in argv]
    assert load_script("evaluate").main([*argv, "--episodes", "1", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1, err
    assert not list(tmp_path.glob("*.json")) and not list(tmp_path.glob("*.mp4"))


def test_ctrl_c_while_the_video_renders_keeps_the_episodes_and_leaves_no_mp4(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import cf_overtake.evaluate as ev
    from cf_overtake.video import VideoSink

    monkeypatch.setattr(ev, "_make_policy", lambda config, env=None: _Hover())
    real_append = VideoSink.append

    def interrupted(self: VideoSink, frame: np.ndarray) -> None:
        real_append(self, frame)
        if self.count == 5:
            raise KeyboardInterrupt

    monkeypatch.setattr(VideoSink, "append", interrupted)
    out, video = tmp_path / "m.json", tmp_path / "v.mp4"
    argv = ["--episodes", "2", "--workers", "1", "--json", str(out), "--video", str(video)]
    assert load_script("evaluate").main([*argv, "--quiet"]) == 130
    err = capsys.readouterr().err
    assert "before the first episode" not in err and "Traceback" not in err
    assert "after all 2 episode(s) had finished" in err and str(out) in err
    metrics = _json(out)
    assert metrics["interrupted"] is True and metrics["interrupted_during"] == "video"
    assert metrics["episodes"] == 2
    assert not video.exists() and not list(tmp_path.glob("*.mp4"))
    assert [p.name for p in tmp_path.iterdir()] == ["m.json"]


def test_a_finished_video_is_renamed_into_place(tmp_path: Path) -> None:
    from cf_overtake.video import VideoSink

    path = tmp_path / "v.mp4"
    with VideoSink(path, 50) as sink:
        for _ in range(3):
            sink.append(np.zeros((64, 64, 3), np.uint8))
        assert not path.exists()  # written under a temporary name until finished
    assert path.stat().st_size > 0 and [p.name for p in tmp_path.iterdir()] == ["v.mp4"]


def test_an_output_file_flag_is_checked_by_the_parser_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from cf_overtake.cli import OneLineParser, output_file

    parser = OneLineParser(prog="tool")
    parser.add_argument("--json", type=output_file(".json"))
    assert parser.parse_args(["--json", str(tmp_path / "new" / "a.json")]).json.endswith("a.json")
    assert (tmp_path / "new").is_dir()  # its folder made, as check_output_file does
    for bad, why in ((tmp_path, "is a folder"), (tmp_path / "a.csv", "written as .json")):
        with pytest.raises(SystemExit) as stop:
            parser.parse_args(["--json", str(bad)])
        assert stop.value.code == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "argument --json" in err and why in err
