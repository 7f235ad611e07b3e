"""What ``fly.py --onboard`` connects to: the student the app flies, and the link.

- ``--sim``: the student (``--policy nn``: :data:`ONBOARD_STUDENT`, the 128 x 128 sized
  for on board; or a student zip) is exported to C and built for this machine
  (:func:`~cf_overtake.onboard.host_app.app_library`, cached), and the virtual
  Crazyflie behind cflib runs it as its on-board app
  (:class:`~cf_overtake.hardware.virtual_cf.driver.VirtualCrazyflieConfig`'s
  ``onboard_app``), in real time;
- the radio: the same :class:`~cf_overtake.hardware.cflib_link.CflibLink` to a Crazyflie
  whose firmware carries the app (flashed beforehand: docs/onboard.md §4); the flight
  refuses one without it (:class:`~cf_overtake.onboard.flight.AppMissingError`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from cf_overtake.envs.scenarios import Scenario
from cf_overtake.hardware.fly_args import SIM_DRONE_FIELDS, FlyArgs

if TYPE_CHECKING:
    from cf_overtake.hardware.cflib_link import CflibLink

__all__ = ["ONBOARD_STUDENT", "OnboardConnection", "onboard_student", "onboard_connection"]

ONBOARD_STUDENT = "onboard/student_attitude.zip"
"""``--policy nn --onboard``: the student sized for on board, in ``agents/``
(docs/onboard.md §5)."""


def onboard_student(policy: str) -> Path:
    """The student zip ``--policy`` names for on board (``nn``: :data:`ONBOARD_STUDENT`),
    checked to be one the export takes (attitude mode).

    :raises ValueError: the MPC, or not a student zip (one line, what to do).
    :raises FileNotFoundError: no such file.
    :raises OnboardExportError: a student the export refuses (e.g. rotor speeds).
    """
    from cf_overtake.onboard.model import load_onboard_model

    if policy == "nn":
        from cf_overtake.policies.agents import agents_dir

        path = agents_dir() / ONBOARD_STUDENT
    else:
        path = Path(policy)
        if path.suffix != ".zip":
            raise ValueError(
                f"--onboard flies a distilled student on the Crazyflie; --policy {policy} is "
                "not a student zip: use --policy nn (agents/onboard/student_attitude.zip) "
                "or --policy PATH.zip"
            )
    load_onboard_model(path)  # an attitude student the C can fly, else a one-line refusal
    return path


@dataclass
class OnboardConnection:
    """The link of an on-board flight and what comes with it.

    :param link: the ego's link (open it with ``with link:``).
    :param crazyflie: its cflib ``Crazyflie`` (the app's parameters, log, app channel).
    :param student: the student the app flies (the simulation's), or None (the radio:
        whatever was flashed).
    :param wait_down: simulation: wait at most ``bound_s`` (s) for the drone to rest on
        the floor with its motors off, True if it does; None on the radio.
    :param touchdown_speed_mps: simulation: the drone's fastest vertical speed at the
        floor so far (m/s, from the physics); None on the radio.
    """

    link: CflibLink
    crazyflie: Any
    student: Path | None
    wait_down: Callable[[float], bool] | None = None
    touchdown_speed_mps: Callable[[], float] | None = None


def _sim_drone(args: FlyArgs) -> Any:
    """The simulated drone and radio faults of ``args`` (the ``--sim`` options)."""
    from cf_overtake.hardware.drone_config import DroneConfig
    from cf_overtake.hardware.fly_links import sim_config

    sim = sim_config(args, realtime=True)
    drone = DroneConfig(**{name: getattr(sim, name) for name in SIM_DRONE_FIELDS.values()})
    return drone, sim.faults


def onboard_connection(args: FlyArgs, scenario: Scenario) -> OnboardConnection:
    """The link of ``fly.py --onboard`` (see the module doc); nothing is opened yet.

    :raises OnboardBuildError: no gcc, or the app does not compile (simulation).
    """
    from cflib.crazyflie import Crazyflie

    from cf_overtake.hardware.cflib_link import CflibLink, default_cache_dir

    cache = default_cache_dir()
    cache.mkdir(parents=True, exist_ok=True)
    crazyflie = Crazyflie(rw_cache=str(cache))
    if not args.sim:
        onboard_student(args.policy)  # the same refusals as in simulation
        link = CflibLink(args.uri, crazyflie=crazyflie, param_timeout_s=args.param_timeout_s)
        return OnboardConnection(link, crazyflie, None)
    from cf_overtake.hardware.virtual_cf.driver import (
        VirtualCrazyflieConfig,
        VirtualRadio,
        install,
        register,
        running_firmware,
    )
    from cf_overtake.hardware.virtual_cf.firmware import FirmwareOptions
    from cf_overtake.onboard.host_app import app_library

    student = onboard_student(args.policy)
    library = app_library(student)
    drone, faults = _sim_drone(args)
    install()
    uri = register(
        VirtualCrazyflieConfig(
            scenario,
            drone=drone,
            firmware_options=FirmwareOptions(silent_params=args.sim_silent_params),
            radio=VirtualRadio(
                uplink_latency_s=args.uplink_ms / 1e3,
                downlink_latency_s=args.downlink_ms / 1e3,
                attempt_loss=args.sim_attempt_loss,
            ),
            faults=faults,
            seed=args.seed,
            onboard_app=str(library),
        )
    )

    def firmware() -> Any:
        running = running_firmware(uri)
        if running is None:
            raise RuntimeError(f"{uri} never connected")
        return running

    def wait_down(bound_s: float) -> bool:
        end = time.monotonic() + bound_s
        while time.monotonic() < end:
            if firmware().at_rest():
                return True
            time.sleep(0.05)
        return firmware().at_rest()

    link = CflibLink(
        uri,
        crazyflie=crazyflie,
        probe=False,
        param_timeout_s=args.param_timeout_s,
        truth=lambda: firmware().true_state(),
    )
    touchdown = lambda: float(firmware().drone.touchdown_speed_mps)  # noqa: E731
    return OnboardConnection(link, crazyflie, student, wait_down, touchdown)
