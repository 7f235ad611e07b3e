"""Safety checks fail closed (issue 20): a NaN in a comparison is a failure (``x > limit``
is False for NaN), a diverged MuJoCo simulation is a failed flight, and ``fly.py``
refuses non-finite arguments and an ``--out`` that holds a flight log before anything
connects. Everything here flies the simulated link or nothing."""

from __future__ import annotations

import json
import math
from pathlib import Path
from unittest.mock import patch

import numpy as np
import pytest
from doubles import GoToPolicy

from cf_overtake.hardware import app
from cf_overtake.hardware.app import FlyArgs
from cf_overtake.hardware.link import SimulationUnstableError, StateEstimate
from cf_overtake.hardware.supervisor import (
    Geofence,
    LowBatteryError,
    SafetyAction,
    SafetySupervisor,
)

NAN = float("nan")


def _estimate(t: float, position=(0.0, 0.0, 0.5), velocity=(0.0, 0.0, 0.0)) -> StateEstimate:
    state = np.zeros(13)
    state[:3] = position
    state[3] = 1.0
    state[7:10] = velocity
    return StateEstimate(state, t, (int(t * 1000), *(0 if math.isnan(v) else 1 for v in state)))


def _check(sup: SafetySupervisor, t: float, estimate: StateEstimate | None, **kw):  # noqa: ANN202
    kw.setdefault("link_lost", False)
    kw.setdefault("vbat_v", 3.9)
    return sup.check(t, estimate, check_floor=True, **kw)


# ---------------------------------------------------------------- the supervisor
def test_a_nan_battery_reading_refuses_the_take_off() -> None:
    with pytest.raises(LowBatteryError, match="not a number"):
        SafetySupervisor().preflight(NAN)


def test_a_nan_battery_reading_in_flight_lands() -> None:
    sup = SafetySupervisor()
    verdict = _check(sup, 1.0, _estimate(1.0), vbat_v=NAN)
    assert verdict.action == SafetyAction.LAND and "battery" in verdict.reason
    assert sup.counters.battery == 1


@pytest.mark.parametrize(
    "position", [(NAN, 0.0, 0.5), (0.0, NAN, 0.5), (0.0, 0.0, NAN)], ids=["x", "y", "z"]
)
def test_the_fence_says_a_nan_position_is_outside(position: tuple[float, float, float]) -> None:
    assert Geofence().breach(np.array(position))


@pytest.mark.parametrize(
    "position, velocity",
    [((NAN, 0.0, 0.5), (0.0, 0.0, 0.0)), ((0.0, 0.0, 0.5), (NAN, 0.0, 0.0))],
    ids=["position", "velocity"],
)
def test_a_nan_estimate_is_no_estimate_it_hovers_then_lands_blind(
    position: tuple[float, float, float], velocity: tuple[float, float, float]
) -> None:
    sup = SafetySupervisor()
    assert _check(sup, 1.0, _estimate(1.0)).action == SafetyAction.CONTINUE
    broken = _estimate(1.02, position, velocity)
    verdict = _check(sup, 1.02, broken)
    assert verdict.action == SafetyAction.HOVER_LEVEL and "not a number" in verdict.reason
    assert _check(sup, 1.6, _estimate(1.6, position, velocity)).action == SafetyAction.BLIND_LAND
    assert sup.counters.stale == 1


def test_a_nan_clock_is_a_stale_estimate() -> None:
    sup = SafetySupervisor()
    assert _check(sup, NAN, _estimate(1.0)).action == SafetyAction.BLIND_LAND


def test_nan_limits_fail_closed_too() -> None:
    from cf_overtake.hardware.supervisor import SupervisorConfig

    sup = SafetySupervisor(SupervisorConfig(max_speed_mps=NAN))
    assert _check(sup, 1.0, _estimate(1.0)).action == SafetyAction.LAND
    with pytest.raises(LowBatteryError):
        SafetySupervisor(SupervisorConfig(vbat_low_v=NAN)).preflight(3.9)


def test_a_nan_action_from_the_policy_is_a_policy_error_the_flight_lands_on() -> None:
    from cf_overtake.envs.actions import ControlMode
    from cf_overtake.hardware.policy_runner import PolicyError, PolicyRunner
    from cf_overtake.params import DEFAULT_PARAMS

    class NanPolicy(GoToPolicy):
        def act(self, obs: np.ndarray) -> np.ndarray:
            return np.full(4, np.nan)

    runner = PolicyRunner(NanPolicy(), ControlMode.ATTITUDE, DEFAULT_PARAMS, 0.02, 0.05)
    state = _estimate(0.0).state
    with pytest.raises(PolicyError, match="not finite"):
        runner.step(0, np.zeros(19, dtype=np.float32), state)


# ---------------------------------------------------------------- the simulator
def test_a_diverged_simulation_raises_and_writes_no_mujoco_log(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from cf_overtake.envs.scenarios import make_scenario
    from cf_overtake.hardware.sim_drone import SimDrone

    monkeypatch.chdir(tmp_path)
    drone = SimDrone(make_scenario("seed"))
    drone._data.qvel[0] = 1e300  # what a diverging integration gives
    with pytest.raises(SimulationUnstableError, match="unstable"):
        for _ in range(5):
            drone.step()
    assert drone.unstable
    drone.step()  # from then on it stands still, without raising again
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()


@pytest.mark.parametrize(
    "field, value",
    [("vbat_v", NAN), ("battery_sag_at_hover_v", -3.0), ("start_offset_m", (NAN, 0.0)),
     ("mass_scale", math.inf)],
)  # fmt: skip
def test_the_simulated_drone_refuses_non_finite_settings(field: str, value: object) -> None:
    from cf_overtake.hardware.sim_drone import DroneConfig

    with pytest.raises(ValueError, match=field):
        DroneConfig(**{field: value})


@pytest.mark.parametrize("fast", [True, False], ids=["sim-fast", "virtual-crazyflie"])
def test_a_flight_whose_simulation_diverges_is_a_failed_flight(
    fast: bool, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    from cf_overtake.hardware.sim_drone import SimDrone

    monkeypatch.chdir(tmp_path)
    original = SimDrone.step

    def diverging(self: SimDrone) -> None:
        if self.t > 6.0 and not self.unstable:  # in the policy phase
            self._data.qvel[0] = 1e300
        original(self)

    args = FlyArgs(sim=True, fast=fast, live=False, figures=False, out_dir=str(tmp_path / "f"))
    with (
        patch.object(app, "_load_policy", return_value=GoToPolicy()),
        patch.object(SimDrone, "step", diverging),
    ):
        assert app.main(args) == 1
    out = capsys.readouterr().out
    assert out.startswith("sim_unstable:") and "did not reach" in out
    summary = json.loads((tmp_path / "f" / "summary.json").read_text())
    assert summary["outcome"] == "sim_unstable" and not summary["reached_target"]
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()


# ---------------------------------------------------------------- fly.py arguments
@pytest.mark.parametrize(
    "args, message",
    [
        (FlyArgs(sim=True, fast=True, sim_vbat_v=NAN), "--sim-vbat"),
        (FlyArgs(sim=True, fast=True, sim_vbat_sag_v=-3.0), "--sim-vbat-sag"),
        (FlyArgs(sim=True, fast=True, sim_offset_m=(NAN, 0.0)), "--sim-offset"),
        (FlyArgs(sim=True, fast=True, sim_offset_m=(0.0, math.inf)), "--sim-offset"),
        (FlyArgs(uri="http://foo"), "not a Crazyflie URI"),
        (FlyArgs(uri="radio://0/80/2M", sim=True), "--uri names a real Crazyflie"),
        (FlyArgs(sim=True, fast=True, seeds=(0, 1)), "--seeds are the fault campaign's"),
        (FlyArgs(sim=True, fast=True, seed=-1), "--seed is"),
        (FlyArgs(sim=True, fast=True, packet_loss=NAN), "--packet-loss"),
    ],
)
def test_fly_refuses_before_connecting(
    args: FlyArgs, message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with (
        patch.object(app, "_make_link", side_effect=AssertionError("opened a link")) as link,
        patch.object(app, "fly", side_effect=AssertionError("flew")),
    ):
        assert app.main(args) == 2
    link.assert_not_called()
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("held", ["flight.npz", "flight.csv", "summary.json"])
def test_an_out_folder_holding_a_flight_log_is_refused_before_connecting(
    tmp_path: Path, held: str, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / held).write_text("the first flight")
    args = FlyArgs(sim=True, fast=True, live=False, out_dir=str(tmp_path))
    with patch.object(app, "_make_link", side_effect=AssertionError("opened a link")) as link:
        assert app.main(args) == 2
    link.assert_not_called()
    assert "already holds a flight log" in capsys.readouterr().err
    assert (tmp_path / held).read_text() == "the first flight"


def test_the_json_may_not_be_a_file_of_the_flight_log(tmp_path: Path) -> None:
    args = FlyArgs(
        sim=True, fast=True, out_dir=str(tmp_path), json_path=str(tmp_path / "flight.csv")
    )
    with pytest.raises(ValueError, match="--json"):
        app.check_args(args)


def test_fly_help_says_an_out_folder_with_a_log_is_refused() -> None:
    import subprocess
    import sys

    root = Path(__file__).resolve().parents[1]
    text = subprocess.run(
        [sys.executable, str(root / "scripts" / "fly.py"), "--help"],
        capture_output=True, text=True, check=True, cwd=root,
    ).stdout  # fmt: skip
    assert "already holds a flight log is refused" in " ".join(text.split())


def test_ctrl_c_while_the_figure_is_drawn_keeps_the_summary_and_prints_the_log(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = FlyArgs(sim=True, fast=True, live=False, out_dir=str(tmp_path / "f"))
    with (
        patch.object(app, "_load_policy", return_value=GoToPolicy()),
        patch.object(app, "plot_flight", side_effect=KeyboardInterrupt),
    ):
        assert app.main(args) == 130
    err = capsys.readouterr().err
    summary = json.loads((tmp_path / "f" / "summary.json").read_text())
    assert summary["outcome"] == "landed" and summary["reached_target"]
    assert f"flight log: {tmp_path / 'f' / 'flight.npz'}" in err
    assert "while drawing the figure" in err and "landed" in err
