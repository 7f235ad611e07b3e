"""The arguments of ``scripts/fly.py`` (:class:`FlyArgs`) and their checks, all made
before anything connects, loads or flies."""

from __future__ import annotations

import math
import os
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cf_overtake.cli import field_default
from cf_overtake.envs.scenarios import SCENARIO_NAMES
from cf_overtake.hardware.drone_config import DroneConfig
from cf_overtake.hardware.flight_config import FlightConfig

__all__ = [
    "FlyArgs",
    "SIM_DRONE_FIELDS",
    "CONTROL_MODES",
    "parse_seeds",
    "parse_faults",
    "parse_pair",
    "check_output_path",
    "check_args",
    "check_uri",
    "FLIGHT_LOG_FILES",
    "DEFAULT_CAMPAIGN_SEEDS",
]

FLIGHT_LOG_FILES = ("flight.npz", "flight.csv", "summary.json", "flight.png")
"""What one flight writes into ``--out``: a folder holding any of them is refused."""

DEFAULT_CAMPAIGN_SEEDS: tuple[int, ...] = (0, 1, 2, 3, 4)
"""Seeds of a fault campaign without ``--seeds``."""

_URI = re.compile(
    r"^(radio://(\d+|\*)/(?P<channel>\d+)/(250K|1M|2M)(/[0-9A-Fa-f]{1,10})?/?|usb://\d+)(\?.*)?$"
)


SIM_DRONE_FIELDS: dict[str, str] = {
    "sim_offset_m": "start_offset_m",
    "sim_mass_scale": "mass_scale",
    "sim_motor_scale": "motor_scale",
    "sim_locked": "supervisor_locked",
    "sim_vbat_v": "vbat_v",
    "sim_vbat_sag_v": "battery_sag_at_hover_v",
}
"""The ``--sim-*`` fields of :class:`FlyArgs` that set the simulated drone: each one's
:class:`~cf_overtake.hardware.drone_config.DroneConfig` field, whose default it takes."""

CONTROL_MODES = ("attitude", "rotor_speeds")
"""What ``--control`` takes (the env's control modes)."""


def _drone(name: str) -> Any:
    """The default of the :class:`DroneConfig` field behind ``FlyArgs.name``."""
    return field_default(DroneConfig, SIM_DRONE_FIELDS[name])


def parse_seeds(text: str) -> tuple[int, ...]:
    """``"0-4"`` or ``"1,5,9"`` -> seeds; at least one."""
    try:
        if "-" in text.strip()[1:] and "," not in text:
            low, high = (int(part) for part in text.split("-", 1))
            seeds = tuple(range(low, high + 1))
        else:
            seeds = tuple(int(part) for part in text.split(",") if part.strip())
    except ValueError:
        raise ValueError(f"seeds must look like 0-4 or 1,5,9, got {text!r}") from None
    if not seeds:
        raise ValueError(f"seeds {text!r} give no seed; use e.g. 0-4 or 1,5,9")
    return seeds


def parse_faults(text: str) -> tuple[str, ...]:
    """``"all"`` (the one-drone faults), ``"two_drone"`` (the obstacle drone's, with
    --sim-obstacle-drone) or a comma-separated list of fault names."""
    from cf_overtake.hardware.faults import FAULT_NAMES
    from cf_overtake.hardware.two_drone_faults import TWO_DRONE_FAULT_NAMES

    match text.strip():
        case "all":
            names = FAULT_NAMES
        case "two_drone":
            names = TWO_DRONE_FAULT_NAMES
        case _:
            names = tuple(part.strip() for part in text.split(",") if part.strip())
    known = (*FAULT_NAMES, *TWO_DRONE_FAULT_NAMES)
    unknown = [n for n in names if n not in known]
    if unknown:
        raise ValueError(f"unknown fault(s) {unknown}; choose from {list(known)}, all or two_drone")
    return names


def parse_pair(text: str) -> tuple[float, float]:
    """``"1.0,-0.5"`` -> (1.0, -0.5)."""
    try:
        x, y = (float(part) for part in text.split(","))
    except ValueError:
        raise ValueError(f"expected X,Y in metres, got {text!r}") from None
    return (x, y)


def parse_tilt_step(text: str) -> float | None:
    """``--max-tilt-step``: degrees per control step, or ``none`` (no limit).

    :raises ValueError: neither a finite number > 0 nor ``none``.
    """
    if text.strip().lower() == "none":
        return None
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"--max-tilt-step takes degrees > 0 or 'none', got {text!r}")
    return value


def _option(
    default: Any,
    flag: str | None = None,
    *,
    sim: bool = False,
    parse: Callable[[str], Any] | None = None,
    choices: tuple[str, ...] | None = None,
    listed: tuple[str, ...] | None = None,
    metavar: str | None = None,
    repeat: bool = False,
) -> Any:
    """A :class:`FlyArgs` field and how ``scripts/fly.py`` spells it
    (:func:`cf_overtake.hardware.fly_cli.build_parser` reads this metadata).

    :param flag: the flag, if not ``--`` + the field's name with dashes.
    :param sim: listed under the simulation options (they need ``--sim``).
    :param parse: text -> value (a ``ValueError`` is the one-line message).
    :param choices: the values the flag takes.
    :param listed: values to name in the help (``--scenario``'s).
    :param repeat: the flag may be given more than once, each adds one value.
    """
    cli = {"flag": flag, "sim": sim, "parse": parse, "choices": choices, "listed": listed,
           "metavar": metavar, "repeat": repeat}  # fmt: skip
    return field(default=default, metadata={"cli": cli})


@dataclass(frozen=True)
class FlyArgs:
    """Arguments of ``scripts/fly.py``: one flag each, its help the text below.

    :param policy: mpc, nn or a path to a saved policy (a student .zip or an MPC settings
        .toml, flown as it is); mpc in attitude mode flies agents/mpc_fly.toml.
    :param uri: Crazyflie URI, radio://... or usb://...; none = $CFLIB_URI or
        radio://0/80/2M/E7E7E7E7E7 (not with --sim).
    :param obstacle_uri: the obstacle is a second Crazyflie at this URI (e.g.
        radio://0/80/2M/E7E7E7E7E8: the same Crazyradio and channel, another address),
        flown by its high-level commander along the scenario's obstacle path; the
        policy sees its measured state (docs/two_drones.md). None = the planned obstacle.
    :param sim: fly the simulated Crazyflie instead of the radio.
    :param fast: in simulation, run as fast as possible instead of in real time.
    :param dry_run: connect, log and print the setpoints; never command the motors.
    :param scenario: one of the env's scenarios.
    :param seed: seed of the scenario draw and of the simulation's noise.
    :param control: the policy's control mode; none = the policy's own (as loaded), else
        the env's default.
    :param json_path: write the summary as JSON here (- = stdout).
    :param out_dir: folder for the flight log (flight.npz, flight.csv), flight.png and
        summary.json; none = no files. A folder that already holds a flight log is
        refused (nothing is ever overwritten: give a new folder per flight).
    :param figures: draw the flight figure at the end.
    :param live: draw the live terminal line.
    :param policy_timeout_s: land if the target is not reached in this many seconds (s).
    :param max_tilt_step_deg: attitude mode: roll and pitch setpoints move at most this
        far per 20 ms step, for any policy (deg; ``none``: as the policy asks).
    :param uplink_ms: simulated uplink latency tau_t (ms).
    :param downlink_ms: simulated downlink latency tau_r (ms).
    :param packet_loss: simulated packet loss each way for a single flight (0..1).
    :param link_drop_at_s: drop the simulated link at this time (s), single flight.
    :param latency_spike_at_s: +100 ms simulated latency for 0.5 s from this time (s),
        single flight.
    :param freeze_estimator_at_s: freeze the simulated estimator from this time (s),
        single flight.
    :param faults: fault campaign: all, or names (e.g. link_drop,packet_loss; see
        cf_overtake.hardware.faults); with --sim-obstacle-drone: two_drone, or names of
        cf_overtake.hardware.two_drone_faults (real time, ~25 s a case).
    :param seeds: seeds of the fault campaign, e.g. 0-4 or 1,5,9; none = 0-4 (needs
        --faults).
    :param param_timeout_s: longest wait for the parameter download and each
        configuration step after connecting (s).
    :param sim_offset_m: the simulated drone stands X,Y m from the start (e.g. 1.0,-1.0).
    :param sim_mass_scale: its real mass over the model's (e.g. 1.1).
    :param sim_motor_scale: its rotors' thrust coefficient over the model's (e.g. 0.9).
    :param sim_locked: its supervisor starts Locked (an earlier flight's emergency stop:
        the flight must refuse).
    :param sim_vbat_v: its battery at rest (V).
    :param sim_vbat_sag_v: the battery's sag under the hover load (V).
    :param sim_attempt_loss: virtual Crazyflie: loss of one radio attempt, each way
        (0..1); the radio retries up to 3 times.
    :param sim_silent_params: virtual Crazyflie: never answer reads of this parameter
        (repeatable).
    :param sim_obstacle_drone: virtual Crazyflie: the obstacle is a second virtual
        Crazyflie in the same MuJoCo world (its own link, a rigid body that can be hit,
        downwash on), flown as --obstacle-uri flies a real one.
    :param onboard: the policy flies ON the Crazyflie: the student's C, the firmware app
        of cf_overtake/onboard/app, from the drone's own estimate; the host sends only the
        target (parameters) and the obstacle (app channel), and the app holds and lands
        on its own when they stop. With --sim the virtual Crazyflie runs that C (built
        here with gcc); on a real one the app must be flashed (docs/onboard.md). --policy
        nn = agents/onboard/student_attitude.zip, or a student zip (attitude mode).
    :param trust_pickled_student: also load SB3 student zips without cf-overtake's JSON
        description, with PPO.load: this RUNS CODE stored in the file (only for files
        you trust; docs/student.md §7).

    Paths: ``--sim --fast`` (and ``--faults``) fly :class:`SimLink` (simulated time, as
    fast as possible); ``--sim`` alone flies the virtual Crazyflie behind cflib with the
    radio's :class:`CflibLink` (real time); without ``--sim``, the Crazyradio.
    """

    policy: str = "mpc"
    uri: str | None = None
    obstacle_uri: str | None = _option(None, metavar="URI")
    sim: bool = False
    fast: bool = False
    dry_run: bool = False
    scenario: str = _option("seed", listed=SCENARIO_NAMES)
    seed: int = 0
    control: str | None = _option(None, choices=CONTROL_MODES)
    json_path: str | None = _option(None, "--json", metavar="PATH")
    out_dir: str | None = _option(None, "--out", metavar="DIR")
    figures: bool = True
    live: bool = True
    policy_timeout_s: float = _option(15.0, "--policy-timeout")
    max_tilt_step_deg: float | None = _option(
        field_default(FlightConfig, "max_tilt_step_deg"), "--max-tilt-step",
        parse=parse_tilt_step, metavar="DEG|none",
    )  # fmt: skip
    uplink_ms: float = _option(5.0, sim=True)
    downlink_ms: float = _option(10.0, sim=True)
    packet_loss: float = _option(0.0, sim=True)
    link_drop_at_s: float | None = _option(None, "--link-drop-at", sim=True)
    latency_spike_at_s: float | None = _option(None, "--latency-spike-at", sim=True)
    freeze_estimator_at_s: float | None = _option(None, "--freeze-estimator-at", sim=True)
    faults: tuple[str, ...] = _option((), sim=True, parse=parse_faults)
    seeds: tuple[int, ...] | None = _option(None, sim=True, parse=parse_seeds)
    param_timeout_s: float = _option(5.0, "--param-timeout")
    sim_offset_m: tuple[float, float] = _option(
        _drone("sim_offset_m"), "--sim-offset", sim=True, parse=parse_pair, metavar="X,Y"
    )
    sim_mass_scale: float = _option(_drone("sim_mass_scale"), sim=True)
    sim_motor_scale: float = _option(_drone("sim_motor_scale"), sim=True)
    sim_locked: bool = _option(_drone("sim_locked"), sim=True)
    sim_vbat_v: float = _option(_drone("sim_vbat_v"), "--sim-vbat", sim=True)
    sim_vbat_sag_v: float = _option(_drone("sim_vbat_sag_v"), "--sim-vbat-sag", sim=True)
    sim_attempt_loss: float = _option(0.0, sim=True)
    sim_silent_params: tuple[str, ...] = _option(
        (), "--sim-silent-param", sim=True, repeat=True, metavar="NAME"
    )
    sim_obstacle_drone: bool = _option(False, sim=True)
    onboard: bool = False
    trust_pickled_student: bool = False

    @property
    def campaign_seeds(self) -> tuple[int, ...]:
        """The fault campaign's seeds (``seeds``, or the default ones)."""
        return DEFAULT_CAMPAIGN_SEEDS if self.seeds is None else self.seeds


def check_output_path(path: str | None, *, directory: bool, what: str) -> None:
    """Refuse, before anything flies, an output path that cannot be written.

    :param path: the path (None = not asked for, ``-`` = stdout for a file).
    :param directory: the path is a folder to create (else a file).
    :param what: the option's name, for the message.
    :raises ValueError: with the path and why.
    """
    if path is None or (path == "-" and not directory):
        return
    target = Path(path)
    folder = target if directory else target.parent
    if directory and target.exists() and not target.is_dir():
        raise ValueError(f"{what} {path}: exists and is not a folder")
    if not directory and target.is_dir():
        raise ValueError(f"{what} {path}: is a folder; give a file name")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = folder / f".fly-write-test-{os.getpid()}"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise ValueError(
            f"{what} {path}: cannot write there ({exc.strerror or exc}); choose another path"
        ) from None


def check_uri(uri: str, what: str = "--uri") -> None:
    """A Crazyflie URI cflib can open on this project's links (``radio://`` or
    ``usb://``), else ``ValueError`` naming ``what`` (the flag or ``$CFLIB_URI``)."""
    match = _URI.match(uri)
    if match is None or (match["channel"] is not None and int(match["channel"]) > 125):
        raise ValueError(
            f"{what} {uri!r} is not a Crazyflie URI: expected radio://<dongle>/<channel "
            "0-125>/<250K|1M|2M>/<address>, e.g. radio://0/80/2M/E7E7E7E7E7, or usb://0"
        )


def check_no_flight_log(out_dir: str | None, json_path: str | None) -> None:
    """Refuse an ``--out`` that already holds a flight log, and a ``--json`` that is one
    of the files the flight writes there (nothing is ever overwritten)."""
    if out_dir is None:
        return
    folder = Path(out_dir)
    held = [name for name in FLIGHT_LOG_FILES if (folder / name).exists()]
    if held:
        raise ValueError(
            f"--out {out_dir} already holds a flight log ({', '.join(held)}); a flight never "
            "overwrites one: give a new folder, or move the old log away"
        )
    if json_path not in (None, "-") and Path(json_path).resolve() in {
        (folder / name).resolve() for name in FLIGHT_LOG_FILES
    }:
        raise ValueError(f"--json {json_path} is a file the flight writes into --out {out_dir}")


def _check_fault_kinds(args: FlyArgs) -> None:
    """The two-drone faults need the obstacle drone; the others fly one drone."""
    from cf_overtake.hardware.two_drone_faults import TWO_DRONE_FAULT_NAMES

    two = [f for f in args.faults if f in TWO_DRONE_FAULT_NAMES]
    one = [f for f in args.faults if f not in TWO_DRONE_FAULT_NAMES]
    if two and not args.sim_obstacle_drone:
        raise ValueError(f"the faults {two} are the obstacle drone's: add --sim-obstacle-drone")
    if one and args.sim_obstacle_drone:
        raise ValueError(
            f"the faults {one} are one-drone faults (--sim --fast); with "
            "--sim-obstacle-drone use --faults two_drone"
        )


def _check_onboard(args: FlyArgs) -> None:
    """``--onboard``: a student on the virtual or a flashed Crazyflie, one drone, flown
    through cflib (one line naming what to change)."""
    if not args.onboard:
        return
    if args.policy == "mpc" or str(args.policy).endswith(".toml"):
        raise ValueError(
            "--onboard flies the distilled student on the Crazyflie (the MPC does not fit "
            "on board): use --policy nn (agents/onboard/student_attitude.zip) or a student zip"
        )
    if args.control not in (None, "attitude"):
        raise ValueError(
            "--onboard flies an attitude-mode student (send_setpoint's roll, pitch, yaw "
            f"rate and thrust from the app): use --control attitude, not {args.control}"
        )
    refused = (
        (args.fast, "--fast (the app runs in the virtual Crazyflie behind cflib, in real "
                    "time: drop --fast)"),
        (args.dry_run, "--dry-run (the app flies itself once started: nothing to print "
                       "instead of flying)"),
        (args.obstacle_uri is not None or args.sim_obstacle_drone,
         "an obstacle drone (the host sends the scenario's planned obstacle; drop "
         "--obstacle-uri / --sim-obstacle-drone)"),
        (bool(args.faults), "--faults (the fault campaign flies the host's policy on the "
                            "fast simulated link; fly one --onboard flight with "
                            "--link-drop-at S instead)"),
        (args.max_tilt_step_deg != field_default(FlyArgs, "max_tilt_step_deg"),
         "--max-tilt-step (the host limits the setpoints of the policies it flies; the "
         "app sends its own)"),
    )  # fmt: skip
    for refuse, what in refused:
        if refuse:
            raise ValueError(f"--onboard does not take {what}")


def _finite(*values: float) -> bool:
    return all(isinstance(v, int | float) and math.isfinite(v) for v in values)


def check_args(args: FlyArgs) -> None:
    """Every argument and output path, before anything connects, loads or flies (a
    number that is not finite is refused like one out of its range)."""
    if isinstance(args.seed, bool) or not isinstance(args.seed, int) or not 0 <= args.seed < 2**32:
        raise ValueError(
            f"--seed is the scenario and simulation seed, an integer >= 0; got {args.seed}"
        )
    if args.uri is not None and args.sim:
        raise ValueError(
            "--uri names a real Crazyflie, --sim flies a simulated one: drop one of them"
        )
    if args.obstacle_uri is not None and args.sim:
        raise ValueError(
            "--obstacle-uri names a real Crazyflie; in simulation the obstacle drone is "
            "--sim-obstacle-drone"
        )
    if args.obstacle_uri is not None:
        check_uri(args.obstacle_uri, "--obstacle-uri")
        if args.obstacle_uri == (args.uri or os.environ.get("CFLIB_URI")):
            raise ValueError(
                f"--obstacle-uri {args.obstacle_uri} is the ego's URI too: give each "
                "Crazyflie its own address (e.g. ...E7E7E7E7E7 and ...E7E7E7E7E8)"
            )
    if args.sim_obstacle_drone and args.fast:
        raise ValueError(
            "--sim-obstacle-drone flies two virtual Crazyflies behind cflib, in real "
            "time: drop --fast"
        )
    _check_fault_kinds(args)
    _check_onboard(args)
    if args.uri is not None:
        check_uri(args.uri, "--uri")
    elif not args.sim and os.environ.get("CFLIB_URI"):
        check_uri(os.environ["CFLIB_URI"], "$CFLIB_URI")
    if args.seeds is not None and not args.faults:
        raise ValueError(
            "--seeds are the fault campaign's seeds: add --faults (a single flight flies --seed)"
        )
    if args.scenario not in SCENARIO_NAMES:
        raise ValueError(f"unknown scenario {args.scenario!r}; choose from {list(SCENARIO_NAMES)}")
    if args.control is not None and args.control not in CONTROL_MODES:
        raise ValueError(f"control must be attitude or rotor_speeds, got {args.control!r}")
    if args.fast and not args.sim:
        raise ValueError("--fast only makes sense with --sim")
    if args.faults and not args.sim:
        raise ValueError("fault injection runs in simulation: add --sim")
    sim_only = (
        args.packet_loss,
        args.link_drop_at_s,
        args.latency_spike_at_s,
        args.freeze_estimator_at_s,
    )
    if not args.sim and any(v not in (None, 0.0) for v in sim_only):
        raise ValueError("the fault options simulate the radio: add --sim")
    for name, value in (("--uplink-ms", args.uplink_ms), ("--downlink-ms", args.downlink_ms)):
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(f"{name} is a latency in ms, >= 0; got {value}")
    if not (math.isfinite(args.policy_timeout_s) and args.policy_timeout_s > 0):
        raise ValueError(
            f"--policy-timeout is the policy's time to reach the target in s, > 0; "
            f"got {args.policy_timeout_s}"
        )
    if not (_finite(args.packet_loss) and 0.0 <= args.packet_loss < 1.0):
        raise ValueError(f"--packet-loss is a probability in [0, 1); got {args.packet_loss}")
    for name, value in (
        ("--link-drop-at", args.link_drop_at_s),
        ("--latency-spike-at", args.latency_spike_at_s),
        ("--freeze-estimator-at", args.freeze_estimator_at_s),
    ):
        if value is not None and not (math.isfinite(value) and value >= 0):
            raise ValueError(f"{name} is a time in s, >= 0; got {value}")
    sim_only_drone = (
        *SIM_DRONE_FIELDS,
        "sim_attempt_loss",
        "sim_silent_params",
        "sim_obstacle_drone",
    )
    if not args.sim and any(
        getattr(args, name) != field_default(FlyArgs, name) for name in sim_only_drone
    ):
        raise ValueError("the --sim-* options describe the simulated drone: add --sim")
    if args.fast and (args.sim_attempt_loss or args.sim_silent_params):
        raise ValueError(
            "--sim-attempt-loss and --sim-silent-param are the virtual Crazyflie's "
            "(--sim without --fast)"
        )
    for name, value in (
        ("--sim-mass-scale", args.sim_mass_scale),
        ("--sim-motor-scale", args.sim_motor_scale),
    ):
        if not (math.isfinite(value) and 0.5 <= value <= 2.0):
            raise ValueError(f"{name} is a ratio to the model's, 0.5..2; got {value}")
    if not (_finite(args.sim_attempt_loss) and 0.0 <= args.sim_attempt_loss < 1.0):
        raise ValueError(
            f"--sim-attempt-loss is a probability in [0, 1); got {args.sim_attempt_loss}"
        )
    if not _finite(*args.sim_offset_m):
        x, y = args.sim_offset_m
        raise ValueError(f"--sim-offset is X,Y in m, both finite; got {x},{y}")
    if not (_finite(args.sim_vbat_v) and 0.0 < args.sim_vbat_v <= 4.5):
        raise ValueError(
            f"--sim-vbat is a 1S LiPo's voltage at rest, 0..4.5 V; got {args.sim_vbat_v}"
        )
    if not (_finite(args.sim_vbat_sag_v) and 0.0 <= args.sim_vbat_sag_v < args.sim_vbat_v):
        raise ValueError(
            f"--sim-vbat-sag is the voltage drop at hover, >= 0 V and below --sim-vbat; "
            f"got {args.sim_vbat_sag_v}"
        )
    if not (math.isfinite(args.param_timeout_s) and args.param_timeout_s > 0):
        raise ValueError(f"--param-timeout is in s, > 0; got {args.param_timeout_s}")
    if args.faults and not args.campaign_seeds:
        raise ValueError("--seeds gives no seed: the campaign would have 0 cases (e.g. 0-4)")
    if args.faults and args.out_dir is not None:
        raise ValueError("--out is for a single flight; a campaign writes --json")
    check_no_flight_log(args.out_dir, args.json_path)
    check_output_path(args.out_dir, directory=True, what="--out")
    check_output_path(args.json_path, directory=False, what="--json")
