"""The student on board the virtual Crazyflie: its C (the firmware app of
cf_overtake/onboard/app, built for this machine) runs inside the virtual firmware behind
the real cflib stack, from the drone's own estimate; the host sends only the target and
the obstacle (``fly.py --sim --onboard``).

Pinned: an on-board flight reaches the target and the app lands it; with the obstacle
packets stopped (the link up) the app holds where it is, then lands on its own; with
the link dropped mid-policy the app lands on its own, slower than 1 m/s at the floor
(the physics' touchdown speed, not the app's belief) and without the commander's
watchdog cut; bad input is one line with exit code 2. Real time (~15 s a flight);
skipped without gcc.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from unittest.mock import patch

import numpy as np
import pytest

from cf_overtake.envs.scenarios import make_scenario
from cf_overtake.hardware import app
from cf_overtake.hardware.app import FlyArgs
from cf_overtake.hardware.flight_config import FlightConfig, Outcome
from cf_overtake.hardware.link import NoRadioError
from cf_overtake.hardware.supervisor import SupervisorConfig
from cf_overtake.hardware.virtual_cf.driver import drop_link, running_firmware
from cf_overtake.onboard.connect import onboard_connection
from cf_overtake.onboard.flight import AppLink, AppPhase, fly_onboard
from cf_overtake.onboard.host import find_compiler

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(
        find_compiler("gcc") is None,
        reason="gcc is not installed (apt-get install gcc): the on-board app cannot be "
        "built for the virtual Crazyflie",
    ),
]

MAX_TOUCHDOWN_MPS = 1.0


def _args(**overrides) -> FlyArgs:
    base = dict(sim=True, onboard=True, policy="nn", control="attitude", scenario="seed",
                live=False, figures=False)  # fmt: skip
    return FlyArgs(**{**base, **overrides})


def _phase(uri: str) -> AppPhase:
    return AppPhase(int(running_firmware(uri).app.logs["cfo.phase"].read()))


def _wait_for(uri: str, phase: AppPhase, timeout_s: float) -> float:
    """Wait until the app is in ``phase``; the wall time (s) it was first seen."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if _phase(uri) == phase:
            return time.monotonic()
        time.sleep(0.005)
    raise AssertionError(f"the app never reached {phase.name} within {timeout_s} s")


def test_onboard_flight_reaches_the_target_and_the_app_lands_it() -> None:
    result, summary = app.run_onboard_flight(_args())
    assert summary["onboard"] and summary["student"].endswith("onboard/student_attitude.zip")
    assert result.outcome == Outcome.LANDED and result.reason == "target reached"
    assert result.reached_target
    assert summary["app_phases"] == "idle,takeoff,policy,land,done"
    firmware = running_firmware(summary["uri"])
    assert firmware.counters.setpoints == 0  # no attitude setpoint came over the radio
    assert firmware.at_rest() and not firmware.drone.fw.shutdown
    assert summary["touchdown_speed_mps"] <= MAX_TOUCHDOWN_MPS


def _start_app(tmp_path: Path, **overrides) -> tuple[AppLink, str, object]:
    """An open link to a virtual Crazyflie with the app; returns (app, uri, scenario)."""
    args = _args(**overrides)
    scenario = make_scenario(args.scenario, np.random.default_rng(args.seed))
    connection = onboard_connection(args, scenario)
    return AppLink(connection.link, connection.crazyflie), connection.link.uri, scenario


def test_stale_obstacle_holds_where_it_is_then_lands_on_its_own(tmp_path: Path) -> None:
    """The link stays up; only the obstacle packets stop."""
    supervisor = SupervisorConfig()
    app_link, uri, scenario = _start_app(tmp_path)
    link = app_link.link
    with link:
        firmware = running_firmware(uri)
        app_link.set_target(np.asarray(scenario.target_m), scenario.start_m[2])
        link.arm()
        link.sleep_until(link.now() + 1.0)
        app_link.start()
        p, v = scenario.obstacle_state(0.0)
        end = time.monotonic() + 15.0
        while _phase(uri) != AppPhase.POLICY:  # obstacle packets at 50 Hz until it flies
            assert time.monotonic() < end, "the app never handed over to its policy"
            app_link.send_obstacle(np.asarray(p), np.asarray(v))
            time.sleep(0.02)
        for _ in range(25):  # 0.5 s of policy
            app_link.send_obstacle(np.asarray(p), np.asarray(v))
            time.sleep(0.02)
        stopped = time.monotonic()
        held = _wait_for(uri, AppPhase.HOLD, 1.0)
        assert held - stopped < supervisor.stale_after_s + 0.15
        at_hold = firmware.true_state()[:3]
        assert at_hold[2] > 0.3  # in the air
        # both counted from the last update: it holds for blind_land - stale (0.4 s)
        time.sleep(0.6 * (supervisor.blind_land_after_s - supervisor.stale_after_s))
        assert _phase(uri) == AppPhase.HOLD
        drift = np.linalg.norm(firmware.true_state()[:3] - at_hold)
        assert drift < 0.1, f"drifted {drift:.3f} m while holding"
        landing = _wait_for(uri, AppPhase.LAND, 1.0)
        assert landing - stopped == pytest.approx(supervisor.blind_land_after_s, abs=0.15)
        _wait_for(uri, AppPhase.DONE, 10.0)
        end = time.monotonic() + 3.0
        while not firmware.at_rest() and time.monotonic() < end:
            time.sleep(0.02)
        assert firmware.at_rest() and not firmware.drone.fw.shutdown  # no watchdog cut
        assert firmware.drone.touchdown_speed_mps <= MAX_TOUCHDOWN_MPS
        landed = firmware.true_state()[:2]
        assert np.linalg.norm(landed - at_hold[:2]) < 0.15  # straight down from the hold


def test_link_lost_mid_policy_the_app_lands_on_its_own_below_1_mps(tmp_path: Path) -> None:
    args = _args(scenario="overtake")
    scenario = make_scenario(args.scenario, np.random.default_rng(args.seed))
    connection = onboard_connection(args, scenario)
    uri = connection.link.uri
    dropped: list[tuple[float, np.ndarray]] = []

    def drop_mid_policy() -> None:
        end = time.monotonic() + 30.0
        while time.monotonic() < end:
            firmware = running_firmware(uri)
            if firmware is not None and _phase(uri) == AppPhase.POLICY:
                time.sleep(1.0)
                drop_link(uri)
                dropped.append((firmware.drone.t, firmware.true_state()))
                return
            time.sleep(0.01)

    watcher = threading.Thread(target=drop_mid_policy, daemon=True)
    with connection.link:
        watcher.start()
        app_link = AppLink(connection.link, connection.crazyflie)
        result = fly_onboard(app_link, scenario, FlightConfig(),
                             wait_down=connection.wait_down)  # fmt: skip
    watcher.join(1.0)
    assert dropped, "the link was never dropped"
    t_drop, state = dropped[0]
    assert state[2] > 0.4  # mid-air, flying the policy
    assert result.outcome == Outcome.LINK_LOST
    firmware = running_firmware(uri)
    assert firmware.at_rest(), "not down on the floor with the motors off"
    assert not firmware.drone.fw.shutdown  # the commander's watchdog never cut the motors
    assert firmware.drone.touchdown_speed_mps <= MAX_TOUCHDOWN_MPS
    after = [(t, s) for t, s, _ in firmware.history if t > t_drop]
    assert max(s[2] for _, s in after) < state[2] + 0.2  # it did not fly away


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"policy": "mpc"}, "--policy nn"),
        ({"policy": "agents/student.zip"}, "'rotor_speeds' student"),
        ({"control": "rotor_speeds"}, "--control attitude"),
        ({"fast": True}, "drop --fast"),
    ],
)
def test_bad_onboard_input_is_one_line_and_exit_2(overrides, message, capsys) -> None:
    assert app.main(_args(**overrides)) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err


def test_onboard_without_sim_and_no_radio_says_to_flash_the_app(capsys) -> None:
    refusal = NoRadioError("No Crazyradio found (no device). Plug in a Crazyradio")
    with patch("cf_overtake.hardware.cflib_link.find_crazyflies", side_effect=refusal):
        assert app.main(_args(sim=False)) == 2
    err = capsys.readouterr().err.strip()
    assert "No Crazyradio found" in err and "cf_overtake/onboard/app" in err
    assert "\n" not in err
