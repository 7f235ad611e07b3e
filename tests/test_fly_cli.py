"""scripts/fly.py: no radio, arguments, a simulated flight end to end, the fault campaign."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path
from unittest.mock import patch

import numpy as np
import pytest
from doubles import GoToPolicy

from cf_overtake.hardware import app
from cf_overtake.hardware.app import FlyArgs, parse_faults, parse_seeds

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "fly.py"


def _fly_script(*argv: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    """``scripts/fly.py argv`` in a child process (only ever with --sim outside the
    hardware tests: the suite's radio guard does not reach into a child)."""
    return subprocess.run([sys.executable, str(SCRIPT), *argv], capture_output=True,
                          text=True, timeout=300, env=env, cwd=ROOT)  # fmt: skip


def _no_usb_radio(address: int | None = None) -> list:
    """cflib's scan on a machine without a Crazyradio: prints, finds nothing."""
    print("Cannot find a Crazyradio Dongle")
    return []


def test_without_a_radio_it_says_so_and_how_to_fly_in_sim_in_one_line(capsys) -> None:
    # The USB scan is patched: nothing in the suite opens a real radio.
    with patch("cflib.crtp.scan_interfaces", side_effect=_no_usb_radio) as scan:
        assert app.main(FlyArgs(policy="mpc", live=False)) == 2
    scan.assert_called_once()
    err = capsys.readouterr().err
    assert "No Crazyradio found" in err and "--sim" in err
    assert "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


@pytest.mark.hardware
def test_without_a_radio_the_real_script_says_so_quickly_and_without_traceback() -> None:
    env = {k: v for k, v in os.environ.items() if k != "CFLIB_URI"}
    start = time.monotonic()
    done = _fly_script("--policy", "mpc", "--dry-run", env=env)
    assert time.monotonic() - start < 30
    assert done.returncode == 2
    assert "No Crazyradio found" in done.stderr
    assert "Traceback" not in done.stderr + done.stdout


def test_uri_default_comes_from_cflib_uri() -> None:
    from cf_overtake.hardware.cflib_link import DEFAULT_URI, default_uri

    with patch.dict(os.environ, {"CFLIB_URI": "radio://0/42/2M/E7E7E7E701"}):
        assert default_uri() == "radio://0/42/2M/E7E7E7E701"
    with patch.dict(os.environ, {}, clear=True):
        assert default_uri() == DEFAULT_URI == "radio://0/80/2M/E7E7E7E7E7"


def test_arguments_parse_into_fly_args(load_script) -> None:
    args = load_script("fly").parse_args(
        ["--sim", "--fast", "--policy", "nn", "--faults", "all", "--seeds", "0-2", "--json", "-"]
    )
    assert args.sim and args.fast and args.policy == "nn" and args.json_path == "-"
    assert args.seeds == (0, 1, 2) and "frozen_estimator" in args.faults
    assert parse_seeds("1,5,9") == (1, 5, 9)
    with pytest.raises(ValueError, match="0-4"):
        parse_seeds("a-b")
    with pytest.raises(ValueError, match="choose from"):
        parse_faults("link_drop,meteor")


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (FlyArgs(fast=True), "--fast only"),
        (FlyArgs(faults=("link_drop",)), "add --sim"),
        (FlyArgs(packet_loss=0.2), "add --sim"),
        (FlyArgs(sim=True, scenario="moon"), "unknown scenario"),
    ],
)
def test_bad_arguments_are_one_line_errors(args: FlyArgs, message: str, capsys) -> None:
    # Without --sim these would fly on the radio if the check regressed: no link, no flight.
    with (
        patch.object(app, "_make_link", side_effect=AssertionError("opened a link")) as link,
        patch.object(app, "fly", side_effect=AssertionError("flew")) as flown,
    ):
        assert app.main(args) == 2
    link.assert_not_called()
    flown.assert_not_called()
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_sim_fast_flight_end_to_end_writes_log_figure_and_json(tmp_path: Path) -> None:
    args = FlyArgs(
        sim=True,
        fast=True,
        live=False,
        out_dir=str(tmp_path / "flight"),
        json_path=str(tmp_path / "summary.json"),
    )
    with patch.object(app, "_load_policy", return_value=GoToPolicy()):
        assert app.main(args) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["outcome"] == "landed" and summary["reached_target"]
    log = np.load(tmp_path / "flight" / "flight.npz")
    assert {"takeoff", "policy", "land"} <= set(log["phase"].tolist())
    assert np.isfinite(log["true_x"]).all()
    assert (tmp_path / "flight" / "flight.csv").read_text().startswith("t_s,phase,")
    assert (tmp_path / "flight" / "flight.png").stat().st_size > 10_000


def test_fault_campaign_cli_prints_the_table_and_writes_json(tmp_path: Path, capsys) -> None:
    args = FlyArgs(
        sim=True,
        fast=True,
        faults=("link_drop", "frozen_estimator"),
        seeds=(3,),
        json_path=str(tmp_path / "faults.json"),
    )
    with patch.object(app, "_load_policy", return_value=GoToPolicy()):
        assert app.main(args) == 0
    out = capsys.readouterr().out
    assert "link_drop" in out and "2/2 cases ended safely" in out
    summary = json.loads((tmp_path / "faults.json").read_text())
    assert summary["safe"] == summary["total"] == 2
    assert {c["fault"] for c in summary["cases"]} == {"link_drop", "frozen_estimator"}


def test_missing_policy_file_is_a_one_line_error(capsys) -> None:
    assert app.main(FlyArgs(sim=True, fast=True, live=False, policy="no/such/policy.zip")) == 2
    err = capsys.readouterr().err
    assert "no/such/policy.zip" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


def test_a_policy_that_fails_to_build_is_a_one_line_error(capsys) -> None:
    def broken(*args, **kwargs):
        raise ImportError("cannot import name 'X'")

    with patch("cf_overtake.policies.load_policy", side_effect=broken):
        assert app.main(FlyArgs(sim=True, fast=True, live=False)) == 2
    err = capsys.readouterr().err
    assert "could not load policy 'mpc': ImportError" in err and "Traceback" not in err


@pytest.mark.slow
@pytest.mark.parametrize("policy", ["mpc", "nn"])
def test_fly_sim_fast_flies_the_seed_scenario_to_the_target(policy: str, tmp_path: Path) -> None:
    out = tmp_path / "summary.json"
    done = _fly_script("--sim", "--fast", "--policy", policy, "--no-live", "--json", str(out))
    assert done.returncode == 0, done.stderr[-2000:]
    summary = json.loads(out.read_text())
    assert summary["reached_target"], summary
    assert summary["outcome"] == "landed"
    assert summary["counters"]["geofence"] == 0


@pytest.mark.slow
def test_fault_campaign_with_the_mpc_every_case_ends_safely(tmp_path: Path) -> None:
    out = tmp_path / "faults.json"
    argv = ["--sim", "--fast", "--policy", "mpc", "--faults", "all", "--seeds", "0-1"]
    done = _fly_script(*argv, "--json", str(out))
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-2000:]
    summary = json.loads(out.read_text())
    assert summary["safe"] == summary["total"] == 10
    assert not any(case["geofence_breach"] for case in summary["cases"])
    assert not any(c["breach_after_loop"] for c in summary["cases"] if c["fault"] != "link_drop")


# ---------------------------------------------------------------------- validation first


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--sim", "--seeds", ","], "give no seed"),
        (["--sim", "--faults", "all", "--seeds", ","], "give no seed"),
        (["--sim", "--uplink-ms", "-5"], "--uplink-ms"),
        (["--sim", "--downlink-ms", "nan"], "--downlink-ms"),
        (["--sim", "--policy-timeout", "0"], "--policy-timeout"),
        (["--sim", "--packet-loss", "1.5"], "--packet-loss"),
        (["--sim", "--fast", "--no-live", "--out", "/proc/flightlog"], "--out /proc/flightlog"),
        (["--sim", "--json", "/proc/x.json"], "--json /proc/x.json"),
        (["--sim", "--json", "/tmp"], "is a folder"),
        (["--sim", "--control", "wings"], "--control"),
    ],
)
def test_bad_arguments_and_output_paths_fail_before_flying_in_one_line(
    argv: list[str], message: str, capsys, load_script
) -> None:
    with (
        patch.object(app, "fly", side_effect=AssertionError("flew")) as flown,
        patch.object(app, "_load_policy", side_effect=AssertionError("loaded")),
    ):
        try:
            code = app.main(load_script("fly").parse_args(argv))
        except SystemExit as exit_:  # argparse's own errors
            code = exit_.code
    assert code == 2
    flown.assert_not_called()
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


class _Interrupts:
    """SimLink.sleep_until that raises KeyboardInterrupt at the given link times (s)."""

    def __init__(self, *times_s: float) -> None:
        from cf_overtake.hardware.sim_link import SimLink

        self.times = list(times_s)
        self.original = SimLink.sleep_until

    def patch(self):
        def sleep_until(link, t_s: float) -> None:
            self.original(link, t_s)
            if self.times and link.now() >= self.times[0]:
                self.times.pop(0)
                raise KeyboardInterrupt

        return sleep_until


@pytest.mark.parametrize("presses", [1, 2], ids=["one Ctrl-C", "two Ctrl-C"])
def test_ctrl_c_exits_130_and_leaves_a_readable_flight_log(presses: int, tmp_path, capsys):
    from cf_overtake.hardware.sim_link import SimLink

    interrupts = _Interrupts(*[7.0, 7.6][:presses])  # in the policy phase, then landing
    args = FlyArgs(sim=True, fast=True, live=False, figures=False, out_dir=str(tmp_path))
    with (
        patch.object(app, "_load_policy", return_value=GoToPolicy()),
        patch.object(SimLink, "sleep_until", interrupts.patch()),
    ):
        assert app.main(args) == 130
    err = capsys.readouterr().err
    assert f"flight log: {tmp_path / 'flight.npz'}" in err and "Traceback" not in err
    log = np.load(tmp_path / "flight.npz")
    assert {"takeoff", "policy"} <= set(log["phase"].tolist())
    assert len(log["t_s"]) > 100


def test_fly_path_gives_the_attitude_mpc_its_noise_tolerant_weights() -> None:
    seen: dict[str, object] = {}

    def load_policy(name, env_config, *, trust_pickle=False, **overrides):
        seen.update(name=name, env_config=env_config, overrides=overrides)
        seen.update(trust_pickle=trust_pickle)
        return GoToPolicy()

    config = app._flight_config(FlyArgs(sim=True, fast=True))
    with patch("cf_overtake.policies.load_policy", side_effect=load_policy):
        app._load_policy(FlyArgs(sim=True, fast=True), config)
    assert seen["env_config"]["control"] == "attitude"
    assert seen["name"] == app.fly_mpc_settings() == ROOT / "agents" / "mpc_fly.toml"
    assert seen["overrides"] == {"max_tilt_step_deg": config.max_tilt_step_deg}  # attitude
    assert seen["trust_pickle"] is False  # a student file is not unpickled unless asked
    with patch("cf_overtake.policies.load_policy", side_effect=load_policy):
        app._load_policy(FlyArgs(sim=True, fast=True, policy="agents/x.toml"), config)
    assert seen["name"] == "agents/x.toml"  # a settings file of the user's, as it is
    with patch("cf_overtake.policies.load_policy", side_effect=load_policy):
        app._load_policy(FlyArgs(sim=True, fast=True, control="rotor_speeds"), config)
    assert seen["name"] == "mpc"  # the rotor-speed MPC is the env's expert


def test_the_fly_path_mpc_flies_what_agents_mpc_fly_toml_says() -> None:
    import tomllib

    from cf_overtake.policies.mpc_policy import MPCPolicy

    seen: list[object] = []

    def from_settings(config, policy, env):
        seen.extend([config, policy])
        return GoToPolicy()

    config = app._flight_config(FlyArgs(sim=True, fast=True))
    with patch.object(MPCPolicy, "from_settings", side_effect=from_settings):
        app._load_policy(FlyArgs(sim=True, fast=True), config)
    mpc, policy = seen
    with (ROOT / "agents" / "mpc_fly.toml").open("rb") as f:
        file = tomllib.load(f)
    for table, settings in (("mpc", mpc), ("policy", policy)):
        for key, value in file[table].items():
            expected = tuple(value) if isinstance(value, list) else value
            assert getattr(settings, key) == expected, (table, key)
    assert mpc.slack_l1 == 1e3 and mpc.attitude_r_diag[0] == 6000.0  # not the expert's


def test_a_bad_key_in_the_fly_settings_is_a_one_line_error_naming_the_file(
    tmp_path: Path, capsys
) -> None:
    bad = tmp_path / "mpc_fly.toml"
    text = (ROOT / "agents" / "mpc_fly.toml").read_text()
    bad.write_text(text.replace("slack_l1 = 1e3", "slack_l3 = 1e3"))
    with (
        patch("cf_overtake.hardware.fly_policy.fly_mpc_settings", return_value=bad),
        patch.object(app, "fly", side_effect=AssertionError("flew")) as flown,
    ):
        assert app.main(FlyArgs(sim=True, fast=True, live=False)) == 2
    flown.assert_not_called()
    err = capsys.readouterr().err
    assert str(bad) in err and "slack_l3" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["seed", "overtake", "crossing"])
def test_mpc_setpoints_on_the_fly_path_change_at_most_2_deg_rms_per_step(
    scenario: str, tmp_path: Path
) -> None:
    out = tmp_path / "summary.json"
    args = FlyArgs(sim=True, fast=True, live=False, scenario=scenario, json_path=str(out))
    assert app.main(args) == 0
    summary = json.loads(out.read_text())
    assert summary["reached_target"] and summary["counters"]["geofence"] == 0
    assert summary["setpoint_step_rms_deg"] <= 2.0, summary["setpoint_step_rms_deg"]
    assert summary["min_obstacle_distance_m"] > 0.138  # outside the keep-out 3d


@pytest.mark.parametrize("shipped", [True, False], ids=["attitude student", "rotor student"])
def test_nn_asks_the_loader_for_the_attitude_env_when_the_attitude_student_is_shipped(
    shipped: bool, tmp_path: Path
) -> None:
    # Which env the loader is asked for, by whether agents/ holds the file (the flight of
    # the real shipped student is the next test).
    if shipped:
        (tmp_path / "student_attitude.zip").write_bytes(b"")
    seen: dict[str, object] = {}

    def load_policy(name, env_config, *, trust_pickle=False, **overrides):
        seen.update(env_config=env_config, overrides=overrides, trust_pickle=trust_pickle)
        return GoToPolicy()

    config = app._flight_config(FlyArgs(sim=True, fast=True))
    with (
        patch("cf_overtake.policies.agents.agents_dir", return_value=tmp_path),
        patch("cf_overtake.policies.load_policy", side_effect=load_policy),
    ):
        app._load_policy(FlyArgs(sim=True, fast=True, policy="nn"), config)
    limit = {"max_tilt_step_deg": config.max_tilt_step_deg}  # for attitude setpoints only
    assert seen["overrides"] == (limit if shipped else {})
    if shipped:
        assert seen["env_config"]["control"] == "attitude"
    else:
        assert "control" not in seen["env_config"]  # the rotor student keeps its own


@pytest.mark.slow
def test_fly_sim_fast_flies_the_shipped_attitude_student_on_its_own_setpoints(
    tmp_path: Path,
) -> None:
    from cf_overtake.policies.student import StudentPolicy
    from cf_overtake.policies.tilt_step_limit import TiltStepLimit

    loaded: list[object] = []
    real_load = app._load_policy

    def load_and_keep(*args, **kwargs):
        loaded.append(real_load(*args, **kwargs))
        return loaded[-1]

    out = tmp_path / "summary.json"
    args = FlyArgs(sim=True, fast=True, live=False, policy="nn", json_path=str(out))
    with patch.object(app, "_load_policy", side_effect=load_and_keep):
        assert app.main(args) == 0
    (limited,) = loaded  # agents/student_attitude.zip through the real loader
    assert isinstance(limited, TiltStepLimit)  # within FlightConfig.max_tilt_step_deg
    policy = limited.policy
    assert isinstance(policy, StudentPolicy) and policy.control == "attitude"
    summary = json.loads(out.read_text())
    assert summary["control"] == "attitude" and summary["outcome"] == "landed"
    assert summary["reached_target"], summary


def test_the_simulated_drone_defaults_have_one_home() -> None:
    # DroneConfig holds them (the battery's VBAT_AT_REST_V among them); FlyArgs' --sim-*
    # options and SimLinkConfig read them, so none can drift.
    from dataclasses import fields

    from cf_overtake.cli import field_default
    from cf_overtake.hardware.drone_config import VBAT_AT_REST_V, DroneConfig
    from cf_overtake.hardware.fly_args import SIM_DRONE_FIELDS
    from cf_overtake.hardware.sim_link import SimLinkConfig

    assert DroneConfig().vbat_v == VBAT_AT_REST_V
    for name, drone in SIM_DRONE_FIELDS.items():
        assert field_default(FlyArgs, name) == field_default(DroneConfig, drone), name
    for f in fields(DroneConfig):
        assert field_default(SimLinkConfig, f.name) == field_default(DroneConfig, f.name)
    app.check_args(FlyArgs(sim_vbat_v=VBAT_AT_REST_V))  # the default is no --sim-* option
    with pytest.raises(ValueError, match="add --sim"):
        app.check_args(FlyArgs(sim_vbat_v=VBAT_AT_REST_V - 0.1))


def test_every_fly_args_field_is_a_flag_with_its_docstring_and_default(load_script) -> None:
    from dataclasses import fields

    from cf_overtake.envs.scenarios import SCENARIO_NAMES
    from cf_overtake.hardware.fly_cli import build_parser, param_docs

    docs = param_docs(FlyArgs)
    assert set(docs) == {f.name for f in fields(FlyArgs)}  # each documented once
    dests = {a.dest for a in build_parser()._actions} - {"help"}
    assert dests == set(docs)
    assert load_script("fly").parse_args([]) == FlyArgs()  # the dataclass's defaults
    text = " ".join(build_parser().format_help().split())
    assert ", ".join(SCENARIO_NAMES) in text  # every scenario, not four of them
    assert "--sim-vbat SIM_VBAT its battery at rest (V) (default: 3.9)" in text


@pytest.mark.parametrize("to", ["file", "stdout"])
def test_the_json_summary_is_standard_json_written_atomically(
    to: str, tmp_path: Path, capsys
) -> None:
    # A scene without another drone has an infinite separation: json.dumps wrote it as
    # Infinity, which no strict parser reads; now null, and the file appears whole.
    from cf_overtake.hardware.flight_config import FlightResult, Outcome

    result = FlightResult(Outcome.LANDED, "landed", reached_target=True)
    result.min_obstacle_distance_m = float("inf")
    path = tmp_path / "out" / "summary.json"
    args = FlyArgs(sim=True, fast=True, live=False, json_path="-" if to == "stdout" else str(path))
    with (
        patch.object(app, "_load_policy", return_value=GoToPolicy()),
        patch.object(app, "fly", return_value=result),
        patch("cf_overtake.jsonio.os.replace", wraps=os.replace) as renamed,
    ):
        assert app.main(args) == 0
    text = capsys.readouterr().out if to == "stdout" else path.read_text()

    def refuse(constant: str) -> None:
        raise AssertionError(f"{constant} is not standard JSON")

    summary = json.loads(text, parse_constant=refuse)
    assert summary["min_obstacle_distance_m"] is None and summary["outcome"] == "landed"
    if to == "file":
        renamed.assert_called_once()  # written next to it, then renamed into place
        assert [p.name for p in path.parent.iterdir()] == ["summary.json"]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (FlyArgs(sim=True, obstacle_uri="radio://0/80/2M/E7E7E7E7E8"), "--sim-obstacle-drone"),
        (
            FlyArgs(uri="radio://0/80/2M/E7E7E7E7E7", obstacle_uri="radio://0/80/2M/E7E7E7E7E7"),
            "its own address",
        ),
        (FlyArgs(obstacle_uri="radio://0/80/2M/NOTHEX"), "is not a Crazyflie URI"),
        (FlyArgs(sim=True, fast=True, sim_obstacle_drone=True), "drop --fast"),
        (FlyArgs(sim_obstacle_drone=True), "add --sim"),
        (FlyArgs(sim=True, faults=("obstacle_drift",)), "add --sim-obstacle-drone"),
        (FlyArgs(sim=True, sim_obstacle_drone=True, faults=("link_drop",)), "two_drone"),
    ],
)
def test_two_drone_arguments_are_checked_before_any_link(
    args: FlyArgs, message: str, capsys
) -> None:
    with patch.object(app, "_make_link", side_effect=AssertionError("opened a link")) as link:
        assert app.main(args) == 2
    link.assert_not_called()
    assert message in capsys.readouterr().err


def test_two_drone_fault_names_parse() -> None:
    from cf_overtake.hardware.two_drone_faults import TWO_DRONE_FAULT_NAMES

    assert parse_faults("two_drone") == TWO_DRONE_FAULT_NAMES
    assert parse_faults("obstacle_drift") == ("obstacle_drift",)


def test_a_negative_sim_offset_parses_with_or_without_the_equals_sign() -> None:
    from cf_overtake.hardware.fly_cli import parse_args

    assert parse_args(["--sim", "--sim-offset", "-1.06,1.06"]).sim_offset_m == (-1.06, 1.06)
    assert parse_args(["--sim", "--sim-offset=-1.5,-0.5"]).sim_offset_m == (-1.5, -0.5)
    assert parse_args(["--sim", "--sim-offset", "0.5,-1"]).sim_offset_m == (0.5, -1.0)
    assert parse_args(["--sim"]).sim_offset_m == FlyArgs().sim_offset_m
    with pytest.raises(SystemExit):  # a flag after it is still a flag, not an offset
        parse_args(["--sim", "--sim-offset", "--fast"])
