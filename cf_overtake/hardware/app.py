"""What ``scripts/fly.py`` does, as importable functions (tests call :func:`run` directly).

- one flight, on the radio (:class:`~cf_overtake.hardware.cflib_link.CflibLink`) or in
  simulation (:class:`~cf_overtake.hardware.sim_link.SimLink`, ``--sim``), with the same
  :func:`~cf_overtake.hardware.flight.fly`; the flight log (NPZ + CSV), a figure and a
  JSON summary go to ``out_dir``;
- a fault-injection campaign in simulation (``--faults``): every fault over a batch of
  seeds, a summary table and ``--json``.

The link is opened before the policy is loaded, so a missing radio is reported at once.
Errors are raised as :class:`~cf_overtake.hardware.link.LinkError` (or ``ValueError``
for bad arguments); :func:`main` turns them into a one-line message and an exit code.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import signal
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from cf_overtake.envs.actions import ControlMode
from cf_overtake.envs.scenarios import SCENARIO_NAMES, Scenario, make_scenario
from cf_overtake.hardware.flight import FlightConfig, FlightResult, fly
from cf_overtake.hardware.link import Link, LinkError
from cf_overtake.hardware.telemetry import FlightLog, LiveView, plot_flight
from cf_overtake.policies.base import Policy

__all__ = [
    "FlyArgs",
    "FlightInterrupted",
    "PolicyLoadError",
    "run",
    "main",
    "parse_seeds",
    "parse_faults",
    "check_output_path",
]

logger = logging.getLogger(__name__)


class PolicyLoadError(RuntimeError):
    """The policy could not be loaded or built; nothing was sent to the drone."""


@dataclass(frozen=True)
class FlyArgs:
    """Arguments of ``scripts/fly.py``.

    :param policy: ``mpc``, ``nn`` or a path to a saved policy.
    :param uri: Crazyflie URI; None = ``$CFLIB_URI`` or ``radio://0/80/2M/E7E7E7E7E7``.
    :param sim: fly the simulated Crazyflie instead of the radio.
    :param fast: in simulation, run as fast as possible instead of in real time.
    :param dry_run: connect, log and print the setpoints; never command the motors.
    :param scenario: one of the env's scenarios.
    :param seed: seed of the scenario draw and of the simulation's noise.
    :param control: the policy's control mode, ``attitude`` or ``rotor_speeds``; None =
        the policy's own (as loaded), else the env's default.
    :param json_path: write the summary as JSON here (``-`` = stdout).
    :param out_dir: flight log, figure and summary go here; None = no files.
    :param figures: draw the flight figure at the end.
    :param live: draw the live terminal line.
    :param policy_timeout_s: land if the target is not reached by then (s).
    :param uplink_ms: simulated uplink latency tau_t (ms).
    :param downlink_ms: simulated downlink latency tau_r (ms).
    :param packet_loss: simulated packet loss each way for a single flight (-).
    :param link_drop_at_s: simulated link drop at this time (s), single flight.
    :param latency_spike_at_s: simulated +100 ms latency spike at this time (s), single flight.
    :param freeze_estimator_at_s: simulated frozen estimator from this time (s), single flight.
    :param faults: fault campaign: names (see ``cf_overtake.hardware.faults``) or ``all``.
    :param seeds: seeds of the fault campaign.
    :param param_timeout_s: longest wait for the parameter download and each
        configuration step after connecting (s).
    :param sim_offset_m: the simulated drone stands this far (x, y) from the start (m).
    :param sim_mass_scale: its real mass over the model's (-).
    :param sim_motor_scale: its rotors' thrust coefficient over the model's (-).
    :param sim_locked: its supervisor starts Locked (an earlier flight's emergency stop).
    :param sim_vbat_v: its battery at rest (V).
    :param sim_vbat_sag_v: the battery's sag under the hover load (V).
    :param sim_attempt_loss: virtual Crazyflie: loss of one radio attempt, each way (-);
        the radio retries up to 3 times.
    :param sim_silent_params: virtual Crazyflie: parameters whose reads it never answers.

    Paths: ``--sim --fast`` (and ``--faults``) fly :class:`SimLink` (simulated time, as
    fast as possible); ``--sim`` alone flies the virtual Crazyflie behind cflib with the
    radio's :class:`CflibLink` (real time); without ``--sim``, the Crazyradio.
    """

    policy: str = "mpc"
    uri: str | None = None
    sim: bool = False
    fast: bool = False
    dry_run: bool = False
    scenario: str = "seed"
    seed: int = 0
    control: str | None = None
    json_path: str | None = None
    out_dir: str | None = None
    figures: bool = True
    live: bool = True
    policy_timeout_s: float = 15.0
    uplink_ms: float = 5.0
    downlink_ms: float = 10.0
    packet_loss: float = 0.0
    link_drop_at_s: float | None = None
    latency_spike_at_s: float | None = None
    freeze_estimator_at_s: float | None = None
    faults: tuple[str, ...] = ()
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    param_timeout_s: float = 5.0
    sim_offset_m: tuple[float, float] = (0.0, 0.0)
    sim_mass_scale: float = 1.0
    sim_motor_scale: float = 1.0
    sim_locked: bool = False
    sim_vbat_v: float = 3.9
    sim_vbat_sag_v: float = 0.0
    sim_attempt_loss: float = 0.0
    sim_silent_params: tuple[str, ...] = ()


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
    """``"all"`` or a comma-separated list of fault names."""
    from cf_overtake.hardware.faults import FAULT_NAMES

    names = (
        FAULT_NAMES
        if text.strip() == "all"
        else tuple(part.strip() for part in text.split(",") if part.strip())
    )
    unknown = [n for n in names if n not in FAULT_NAMES]
    if unknown:
        raise ValueError(f"unknown fault(s) {unknown}; choose from {list(FAULT_NAMES)} or all")
    return names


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


def _check(args: FlyArgs) -> None:
    """Every argument and output path, before anything connects, loads or flies."""
    if args.scenario not in SCENARIO_NAMES:
        raise ValueError(f"unknown scenario {args.scenario!r}; choose from {list(SCENARIO_NAMES)}")
    if args.control not in (None, "attitude", "rotor_speeds"):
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
    if not 0.0 <= args.packet_loss < 1.0:
        raise ValueError(f"--packet-loss is a probability in [0, 1); got {args.packet_loss}")
    for name, value in (
        ("--link-drop-at", args.link_drop_at_s),
        ("--latency-spike-at", args.latency_spike_at_s),
        ("--freeze-estimator-at", args.freeze_estimator_at_s),
    ):
        if value is not None and not (math.isfinite(value) and value >= 0):
            raise ValueError(f"{name} is a time in s, >= 0; got {value}")
    sim_only_drone = (
        args.sim_offset_m != (0.0, 0.0),
        args.sim_mass_scale != 1.0,
        args.sim_motor_scale != 1.0,
        args.sim_locked,
        args.sim_vbat_v != 3.9,
        args.sim_vbat_sag_v != 0.0,
        args.sim_attempt_loss != 0.0,
        bool(args.sim_silent_params),
    )
    if not args.sim and any(sim_only_drone):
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
    if not 0.0 <= args.sim_attempt_loss < 1.0:
        raise ValueError(
            f"--sim-attempt-loss is a probability in [0, 1); got {args.sim_attempt_loss}"
        )
    if not (math.isfinite(args.param_timeout_s) and args.param_timeout_s > 0):
        raise ValueError(f"--param-timeout is in s, > 0; got {args.param_timeout_s}")
    if args.faults and not args.seeds:
        raise ValueError("--seeds gives no seed: the campaign would have 0 cases (e.g. 0-4)")
    if args.faults and args.out_dir is not None:
        raise ValueError("--out is for a single flight; a campaign writes --json")
    check_output_path(args.out_dir, directory=True, what="--out")
    check_output_path(args.json_path, directory=False, what="--json")


FLY_MPC_OVERRIDES: dict[str, Any] = {
    "attitude_r_diag": (6000.0, 6000.0, 10.0, 300.0),
    "slack_l1": 1e3,
    "slack_l2": 1e3,
}
"""The attitude MPC's settings on the fly.py path (``--policy mpc``; the env's expert
keeps ``agents/mpc_expert.toml``'s).

Why: the estimate a Crazyflie sends is noisy (the simulated EKF: 5 mm/s per packet on
the velocity), and the expert flies along its soft velocity bound. There, with slack
weights of 1e4, the OCP asked the whole correction of each noisy sample at stage 1,
and through the attitude loop's lag (tau = 1/6 s) a 5 mm/s correction in 20 ms is a
~12 deg setpoint jump: roll and pitch setpoints changed 9.4-10.2 deg RMS (max 31 deg)
per 20 ms step (measured without estimator noise: 3.5 deg; with the velocity noise
alone: 9.9). A 20x heavier tilt weight and 10x softer slack: 1.75-1.77 deg RMS (max
6.5 deg), every scenario still reached, clearances 0.175 / 0.453 / 0.245 m instead of
0.149 / 0.421 / 0.226 (overtake / seed / crossing, ``fly.py --sim --fast``)."""


def _load_policy(args: FlyArgs, config: FlightConfig) -> Policy:
    from cf_overtake.policies import load_policy  # mpc, nn, paths

    env_config = config.env_config()
    overrides: dict[str, Any] = {}
    if args.policy == "mpc" and args.control in (None, str(ControlMode.ATTITUDE)):
        overrides = dict(FLY_MPC_OVERRIDES)
    if args.control is None:
        if args.policy == "nn" and _attitude_student_exists():
            # An attitude-mode student's actions are the setpoints: flown as they are,
            # not a model rollout of a rotor-speed student.
            env_config = replace(config, control=str(ControlMode.ATTITUDE)).env_config()
        elif _is_mpc(args.policy):
            # The MPC plans with the attitude-controlled drone for send_setpoint flight
            # (cf_overtake/mpc/attitude_model.py): its commands are the setpoints.
            env_config = replace(config, control=str(ControlMode.ATTITUDE)).env_config()
        else:
            env_config.pop("control")  # let the policy keep its own
    try:
        return load_policy(args.policy, env_config, **overrides)
    except (ValueError, FileNotFoundError):
        raise  # already a message for the user
    except Exception as exc:
        logger.debug("loading the policy failed", exc_info=True)
        raise PolicyLoadError(
            f"could not load policy {args.policy!r}: {type(exc).__name__}: {exc} "
            "(nothing was sent to the drone)"
        ) from exc


def _attitude_student_exists() -> bool:
    """The shipped attitude-mode student (``agents/student_attitude.zip``) is there."""
    from cf_overtake.policies.agents import agents_dir
    from cf_overtake.policies.registry import STUDENT_FILES

    try:
        return (agents_dir() / STUDENT_FILES[str(ControlMode.ATTITUDE)]).is_file()
    except (FileNotFoundError, KeyError):
        return False


def _is_mpc(policy: str) -> bool:
    """True for the MPC expert: ``mpc`` or an MPC settings file (.toml)."""
    return policy == "mpc" or str(policy).endswith(".toml")


def policy_control(policy: Policy, requested: str | None) -> str:
    """The control mode the policy acts in: the one asked for, else the one it declares
    (``policy.control`` or ``policy.env.control``), else the env's default."""
    if requested is not None:
        return requested
    declared = getattr(policy, "control", None) or getattr(
        getattr(policy, "env", None), "control", None
    )
    return str(ControlMode(declared)) if declared is not None else str(ControlMode.ROTOR_SPEEDS)


def _flight_config(args: FlyArgs) -> FlightConfig:
    return FlightConfig(
        control=args.control or str(ControlMode.ROTOR_SPEEDS),
        policy_timeout_s=args.policy_timeout_s,
        dry_run=args.dry_run,
        threaded_policy=not (args.sim and args.fast),
    )


def _faults(args: FlyArgs) -> Any:
    from cf_overtake.hardware.sim_link import FaultPlan

    return FaultPlan(
        link_drop_at_s=args.link_drop_at_s,
        packet_loss=args.packet_loss,
        latency_spike_at_s=args.latency_spike_at_s,
        freeze_estimator_at_s=args.freeze_estimator_at_s,
    )


def _sim_config(args: FlyArgs, realtime: bool) -> Any:
    """The ``--fast`` path's simulated link (and the fault campaign's)."""
    from cf_overtake.hardware.sim_link import RadioModel, SimLinkConfig

    radio = RadioModel(
        uplink_latency_s=args.uplink_ms / 1e3, downlink_latency_s=args.downlink_ms / 1e3
    )
    drone = _drone_config(args)
    return SimLinkConfig(
        realtime=realtime,
        radio=radio,
        faults=_faults(args),
        seed=args.seed,
        vbat_v=drone.vbat_v,
        battery_sag_at_hover_v=drone.battery_sag_at_hover_v,
        start_offset_m=drone.start_offset_m,
        mass_scale=drone.mass_scale,
        motor_scale=drone.motor_scale,
        supervisor_locked=drone.supervisor_locked,
    )


def _drone_config(args: FlyArgs) -> Any:
    from cf_overtake.hardware.sim_drone import DroneConfig

    return DroneConfig(
        vbat_v=args.sim_vbat_v,
        battery_sag_at_hover_v=args.sim_vbat_sag_v,
        start_offset_m=args.sim_offset_m,
        mass_scale=args.sim_mass_scale,
        motor_scale=args.sim_motor_scale,
        supervisor_locked=args.sim_locked,
    )


def _virtual_crazyflie(args: FlyArgs, scenario: Scenario) -> Link:
    """``--sim`` without ``--fast``: the virtual Crazyflie behind the real cflib stack,
    flown by the same :class:`CflibLink` as the radio (real time)."""
    from cf_overtake.hardware.cflib_link import CflibLink
    from cf_overtake.hardware.virtual_cf.driver import (
        VirtualCrazyflieConfig,
        VirtualRadio,
        install,
        register,
        running_firmware,
    )
    from cf_overtake.hardware.virtual_cf.firmware import FirmwareOptions

    install()
    config = VirtualCrazyflieConfig(
        scenario,
        drone=_drone_config(args),
        firmware_options=FirmwareOptions(silent_params=args.sim_silent_params),
        radio=VirtualRadio(
            uplink_latency_s=args.uplink_ms / 1e3,
            downlink_latency_s=args.downlink_ms / 1e3,
            attempt_loss=args.sim_attempt_loss,
        ),
        faults=_faults(args),
        seed=args.seed,
    )
    uri = register(config)

    def truth() -> Any:
        firmware = running_firmware(uri)
        return None if firmware is None else firmware.true_state()

    return CflibLink(uri, probe=False, param_timeout_s=args.param_timeout_s, truth=truth)


def _make_link(args: FlyArgs, scenario: Scenario) -> Link:
    if args.sim and args.fast:
        from cf_overtake.hardware.sim_link import SimLink

        return SimLink(scenario, _sim_config(args, realtime=False))
    if args.sim:
        return _virtual_crazyflie(args, scenario)
    from cf_overtake.hardware.cflib_link import CflibLink

    return CflibLink(args.uri, param_timeout_s=args.param_timeout_s)


def _write_json(summary: dict[str, Any], path: str | None) -> None:
    if path is None:
        return
    text = json.dumps(summary, indent=2, default=_json_default)
    if path == "-":
        print(text)
    else:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        Path(path).write_text(text + "\n")


def _json_default(value: Any) -> Any:
    if hasattr(value, "item"):
        return value.item()
    return str(value)


class FlightInterrupted(KeyboardInterrupt):
    """Ctrl-C ended the flight (after the stop sequence); the log, if asked for, is saved.

    :param log_path: where the flight log went (None without ``--out``).
    """

    def __init__(self, log_path: Path | None) -> None:
        super().__init__()
        self.log_path = log_path


class _NoInterrupts:
    """Ignore Ctrl-C while the flight log is written (a second Ctrl-C must not lose it)."""

    def __enter__(self) -> None:
        self._previous = None
        with contextlib.suppress(ValueError):  # not the main thread: nothing to guard
            self._previous = signal.signal(signal.SIGINT, signal.SIG_IGN)

    def __exit__(self, *exc: object) -> None:
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)


def _save_log(log: FlightLog, out_dir: str | None) -> dict[str, str]:
    if out_dir is None:
        return {}
    with _NoInterrupts():
        return {k: str(v) for k, v in log.save(Path(out_dir)).items()}


def run_flight(args: FlyArgs) -> tuple[FlightResult, dict[str, Any]]:
    """One flight; returns the result and its JSON summary (files written if asked).

    The flight log is written to ``out_dir`` whatever happens once the link is open
    (a finished flight, an error, Ctrl-C), with Ctrl-C ignored while it is written.

    :raises FlightInterrupted: on Ctrl-C (the log saved first).
    """
    _check(args)
    scenario = make_scenario(args.scenario, _rng(args.seed))
    config = _flight_config(args)
    link = _make_link(args, scenario)
    live = LiveView(enabled=args.live)
    log = FlightLog()
    start = time.monotonic()
    saved: dict[str, str] = {}
    try:
        with link:
            policy = _load_policy(args, config)
            config = replace(config, control=policy_control(policy, args.control))
            result = fly(link, policy, scenario, config, live=live, log=log)
            if args.sim and args.fast:
                link.run_for(1.0)  # type: ignore[attr-defined]  # let the drone settle
    except KeyboardInterrupt:
        live.close()
        log.metadata["interrupted"] = 1
        saved = _save_log(log, args.out_dir)
        raise FlightInterrupted(Path(saved["npz"]) if saved else None) from None
    finally:
        if not saved and len(log):
            saved = _save_log(log, args.out_dir)
    summary = {
        "mode": "sim" if args.sim else "radio",
        "fast": args.fast,
        "policy": args.policy,
        "control": config.control,
        "scenario": scenario.name,
        "seed": args.seed,
        "wall_time_s": time.monotonic() - start,
        **result.summary(),
    }
    if args.out_dir is not None:
        out = Path(args.out_dir)
        summary["files"] = dict(saved)
        if args.figures and len(result.log):
            title = f"{args.policy} / {scenario.name}: {result.outcome} ({result.reason})"
            summary["files"]["figure"] = str(plot_flight(result.log, out / "flight.png", title))
        (out / "summary.json").write_text(json.dumps(summary, indent=2, default=_json_default))
    _write_json(summary, args.json_path)
    return result, summary


def run_campaign(args: FlyArgs) -> dict[str, Any]:
    """The fault-injection campaign; prints the table, returns the JSON summary."""
    from cf_overtake.hardware.faults import run_fault_campaign, summary_table

    _check(args)
    scenario = make_scenario(args.scenario, _rng(args.seed))
    config = replace(_flight_config(args), threaded_policy=False)
    start = time.monotonic()
    policy = _load_policy(args, config)
    config = replace(config, control=policy_control(policy, args.control))
    results = run_fault_campaign(
        policy, scenario, args.faults, args.seeds, config, _sim_config(args, realtime=False)
    )
    table = summary_table(results)
    print(table, file=sys.stderr if args.json_path == "-" else sys.stdout)
    summary = {
        "policy": args.policy,
        "control": config.control,
        "scenario": scenario.name,
        "faults": list(args.faults),
        "seeds": list(args.seeds),
        "cases": [r.as_dict() for r in results],
        "safe": sum(r.safe for r in results),
        "total": len(results),
        "wall_time_s": time.monotonic() - start,
    }
    _write_json(summary, args.json_path)
    return summary


def run(args: FlyArgs) -> dict[str, Any]:
    """A campaign if ``args.faults``, else one flight; the JSON summary."""
    if args.faults:
        return run_campaign(args)
    return run_flight(args)[1]


def _rng(seed: int) -> Any:
    import numpy as np

    return np.random.default_rng(seed)


def main(args: FlyArgs) -> int:
    """Run and turn every expected failure into one line on stderr; the exit code.

    0: flown to the target and landed (a dry run: done; a campaign: every case safe);
    1: flown, but the target was not reached or the flight did not end in a landing
    (a campaign: unsafe cases); 2: could not fly (no radio, no connection, a refusing
    supervisor, low battery, bad arguments); 130: interrupted (Ctrl-C), after the stop
    sequence; the flight log's path is printed.
    """
    try:
        summary = run(args)
    except LinkError as exc:
        print(f"fly.py: {exc}", file=sys.stderr)
        return 2
    except (ValueError, FileNotFoundError, PolicyLoadError) as exc:
        print(f"fly.py: {exc}", file=sys.stderr)
        return 2
    except FlightInterrupted as stop:
        where = f"flight log: {stop.log_path}" if stop.log_path else "no flight log (no --out)"
        print(f"\nfly.py: interrupted: motors stopped (stop and notify sent); {where}",
              file=sys.stderr)  # fmt: skip
        return 130
    except KeyboardInterrupt:
        print("\nfly.py: interrupted: motors stopped (stop and notify sent)", file=sys.stderr)
        return 130
    if args.faults:
        return 0 if summary["safe"] == summary["total"] else 1
    if args.dry_run:
        print(f"dry run: {summary['policy_ticks']} setpoints computed, none sent")
        return 0
    if summary["interrupted"]:
        where = summary.get("files", {}).get("npz", "no flight log (no --out)")
        print(f"fly.py: interrupted (Ctrl-C): {summary['outcome']}; flight log: {where}",
              file=sys.stderr)  # fmt: skip
        return 130
    elif not args.json_path:
        outcome = summary["outcome"]
        reached = "reached the target" if summary["reached_target"] else "did not reach it"
        final = summary["final_distance_to_target_m"]
        final_txt = "" if final is None or math.isnan(final) else f", {final:.3f} m from it"
        print(f"{outcome}: {summary['reason']} ({reached}{final_txt})")
    if "files" in summary and not args.json_path:
        print(f"flight log: {summary['files']['npz']}")
    return 0 if summary["reached_target"] and summary["outcome"] == "landed" else 1
