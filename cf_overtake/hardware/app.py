"""What ``scripts/fly.py`` does, as importable functions (tests call :func:`run` directly).

- one flight, on the radio (:class:`~cf_overtake.hardware.cflib_link.CflibLink`) or in
  simulation (:class:`~cf_overtake.hardware.sim_link.SimLink`, ``--sim``), with the same
  :func:`~cf_overtake.hardware.flight.fly`; the flight log (NPZ + CSV), a figure and a
  JSON summary go to ``out_dir``;
- a fault-injection campaign in simulation (``--faults``): every fault over a batch of
  seeds, a summary table and ``--json``;
- an on-board flight (``--onboard``): the student's C flies on the (virtual or flashed)
  Crazyflie, the host sends the target and the obstacle
  (:func:`~cf_overtake.onboard.flight.fly_onboard`), with the same log, figure and summary.

The link is opened before the policy is loaded, so a missing radio is reported at once.
Errors are raised as :class:`~cf_overtake.hardware.link.LinkError` (or ``ValueError``
for bad arguments); :func:`main` turns them into a one-line message and an exit code.
"""

from __future__ import annotations

import contextlib
import logging
import math
import signal
import sys
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

from cf_overtake.envs.actions import ControlMode
from cf_overtake.envs.scenarios import make_scenario
from cf_overtake.hardware.flight import FlightConfig, FlightResult, fly
from cf_overtake.hardware.flight_config import Outcome
from cf_overtake.hardware.fly_args import (
    FlyArgs,
    check_args,
    check_output_path,
    parse_faults,
    parse_seeds,
)
from cf_overtake.hardware.fly_links import make_links
from cf_overtake.hardware.fly_links import sim_config as _sim_config
from cf_overtake.hardware.fly_policy import PolicyLoadError, fly_mpc_settings, policy_control
from cf_overtake.hardware.fly_policy import load_fly_policy as _load_policy
from cf_overtake.hardware.link import Link, LinkError, SimulationUnstableError
from cf_overtake.hardware.obstacle_drone import ObstacleDrone
from cf_overtake.hardware.sim_link import SimLink
from cf_overtake.hardware.supervisor import SafetySupervisor, SupervisorConfig
from cf_overtake.hardware.telemetry import FlightLog, LiveView, plot_flight
from cf_overtake.jsonio import dumps, write_json
from cf_overtake.onboard.host import OnboardBuildError

__all__ = [
    "FlyArgs",
    "FlightInterrupted",
    "PolicyLoadError",
    "run",
    "main",
    "parse_seeds",
    "parse_faults",
    "check_output_path",
    "fly_mpc_settings",
    "policy_control",
]

logger = logging.getLogger(__name__)


def _flight_config(args: FlyArgs) -> FlightConfig:
    return FlightConfig(
        control=args.control or str(ControlMode.ROTOR_SPEEDS),
        policy_timeout_s=args.policy_timeout_s,
        max_tilt_step_deg=args.max_tilt_step_deg,
        dry_run=args.dry_run,
        threaded_policy=not (args.sim and args.fast),
    )


def _make_link(args: FlyArgs, scenario: Any) -> tuple[Any, Any]:
    """The ego's link and the obstacle drone's, or None (the seam tests patch)."""
    return make_links(args, scenario)


def _link_figures(link: Any, opened_s: float) -> dict[str, float]:
    """One link's state rate (Hz, over the time it was open), latency (ms, cflib's
    p95 ping) and packet loss (-)."""
    stats = link.stats()
    open_s = max(time.monotonic() - opened_s, 1e-9)
    return {
        "state_rate_hz": stats.estimates_received / open_s,
        "latency_ms": stats.latency_ms,
        "packet_loss": stats.packet_loss,
        "retries": stats.retries,
    }


def _obstacle_drone(
    link: Any, scenario: Any, config: FlightConfig, log: FlightLog
) -> ObstacleDrone | None:
    """The obstacle drone on its open link (None without one)."""
    if link is None:
        return None
    supervisor = SafetySupervisor(SupervisorConfig.from_params())
    return ObstacleDrone(link, scenario, config, supervisor, log=log)


def _write_json(summary: dict[str, Any], path: str | None) -> None:
    """``--json``: standard JSON (a NaN is ``null``), a file written atomically, or
    stdout for ``-``."""
    if path is None:
        return
    if path == "-":
        print(dumps(summary))
    else:
        write_json(path, summary)


class FlightInterrupted(KeyboardInterrupt):
    """Ctrl-C ended the flight (after the stop sequence); the log, if asked for, is saved.

    :param log_path: where the flight log went (None without ``--out``).
    :param after: the flight's outcome if it had ended before the Ctrl-C (e.g. while the
        figure was drawn): nothing was interrupted in the air.
    """

    def __init__(self, log_path: Path | None, after: str = "") -> None:
        super().__init__()
        self.log_path = log_path
        self.after = after


class _NoInterrupts:
    """Ignore Ctrl-C while the flight log is written (a second Ctrl-C must not lose it)."""

    def __enter__(self) -> None:
        self._previous = None
        with contextlib.suppress(ValueError):  # not the main thread: nothing to guard
            self._previous = signal.signal(signal.SIGINT, signal.SIG_IGN)

    def __exit__(self, *exc: object) -> None:
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)


@contextlib.contextmanager
def _log_saved(
    log: FlightLog, out_dir: str | None, live: LiveView, saved: dict[str, str]
) -> Iterator[None]:
    """The flight's log saved however the block ends, its files put in ``saved``: on
    Ctrl-C first, then :class:`FlightInterrupted`; otherwise after the block."""
    try:
        yield
    except KeyboardInterrupt:
        live.close()
        log.metadata["interrupted"] = 1
        saved.update(_save_log(log, out_dir))
        raise FlightInterrupted(Path(saved["npz"]) if saved else None) from None
    finally:
        if not saved and len(log):
            saved.update(_save_log(log, out_dir))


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
    check_args(args)
    if args.onboard:
        return run_onboard_flight(args)
    scenario = make_scenario(args.scenario, _rng(args.seed))
    config = _flight_config(args)
    link, obstacle_link = _make_link(args, scenario)
    live = LiveView(enabled=args.live)
    log = FlightLog()
    start = time.monotonic()
    saved: dict[str, str] = {}
    radio: dict[str, dict[str, float]] = {}
    with _log_saved(log, args.out_dir, live, saved), contextlib.ExitStack() as links:
        links.enter_context(link)
        if obstacle_link is not None:
            links.enter_context(obstacle_link)
        opened_s = time.monotonic()
        policy = _load_policy(args, config)
        config = replace(config, control=policy_control(policy, args.control))
        obstacle = _obstacle_drone(obstacle_link, scenario, config, log)
        result = fly(link, policy, scenario, config, live=live, log=log, obstacle=obstacle)
        radio["ego"] = _link_figures(link, opened_s)
        if obstacle_link is not None:
            radio["obstacle"] = _link_figures(obstacle_link, opened_s)
        if isinstance(link, SimLink):  # --sim --fast: let the drone settle
            try:
                link.run_for(1.0)
            except SimulationUnstableError as diverged:
                result.outcome, result.reason = Outcome.SIM_UNSTABLE, str(diverged)
        for one in (link, obstacle_link):  # a virtual Crazyflie's physics gave way:
            diverged = _virtual_divergence(one)  # its link went silent, but that is
            if diverged:  # not what ended the flight
                result.outcome, result.reason = Outcome.SIM_UNSTABLE, diverged
    summary = {
        "mode": "sim" if args.sim else "radio",
        "obstacle": "drone" if obstacle_link is not None else "planned",
        "fast": args.fast,
        "policy": args.policy,
        "control": config.control,
        "scenario": scenario.name,
        "seed": args.seed,
        "wall_time_s": time.monotonic() - start,
        **result.summary(),
        "links": radio,
    }
    _write_outputs(args, result, summary, saved, scenario.name)
    return result, summary


def _write_outputs(
    args: FlyArgs,
    result: FlightResult,
    summary: dict[str, Any],
    saved: dict[str, str],
    scenario_name: str,
) -> None:
    """``summary.json`` and the figure into ``--out`` (if given), ``--json``."""
    if args.out_dir is not None:
        out = Path(args.out_dir)
        summary["files"] = {**saved, "summary": str(out / "summary.json")}
        with _NoInterrupts():  # before the figure: a Ctrl-C while it is drawn loses nothing
            write_json(out / "summary.json", summary)
        if args.figures and len(result.log):
            title = f"{args.policy} / {scenario_name}: {result.outcome} ({result.reason})"
            try:
                figure = plot_flight(result.log, out / "flight.png", title)
            except KeyboardInterrupt:
                _write_json(summary, args.json_path)
                raise FlightInterrupted(
                    Path(saved["npz"]), after=f"{result.outcome}: {result.reason}"
                ) from None
            summary["files"]["figure"] = str(figure)
            with _NoInterrupts():
                write_json(out / "summary.json", summary)
    _write_json(summary, args.json_path)


def run_onboard_flight(args: FlyArgs) -> tuple[FlightResult, dict[str, Any]]:
    """One ``--onboard`` flight: the app flies, the host sends target and obstacle
    (:mod:`cf_overtake.onboard.flight`); the log, figure and summary as :func:`run_flight`'s,
    plus the touchdown speed of the simulated drone (m/s, from its physics).

    :raises FlightInterrupted: on Ctrl-C (the log saved first).
    """
    from cf_overtake.hardware.link import NoRadioError
    from cf_overtake.onboard.connect import onboard_connection
    from cf_overtake.onboard.flight import FLASH_HINT, AppLink, fly_onboard

    scenario = make_scenario(args.scenario, _rng(args.seed))
    config = replace(_flight_config(args), control=str(ControlMode.ATTITUDE))
    connection = onboard_connection(args, scenario)
    live = LiveView(enabled=args.live)
    log = FlightLog()
    start = time.monotonic()
    saved: dict[str, str] = {}
    with _log_saved(log, args.out_dir, live, saved):
        try:
            connection.link.open()
        except NoRadioError as exc:
            raise NoRadioError(f"{exc} (--onboard on a real Crazyflie: {FLASH_HINT})") from None
        try:
            opened_s = time.monotonic()
            app = AppLink(connection.link, connection.crazyflie, args.param_timeout_s)
            result = fly_onboard(app, scenario, config, live=live, log=log,
                                 wait_down=connection.wait_down)  # fmt: skip
            radio = {"ego": _link_figures(connection.link, opened_s)}
        finally:
            connection.link.close()
        diverged = _virtual_divergence(connection.link)
        if diverged:
            result.outcome, result.reason = Outcome.SIM_UNSTABLE, diverged
    touchdown = connection.touchdown_speed_mps
    summary = {
        "mode": "sim" if args.sim else "radio",
        "obstacle": "planned",
        "onboard": True,
        "uri": connection.link.uri,
        "student": None if connection.student is None else str(connection.student),
        "fast": False,
        "policy": args.policy,
        "control": config.control,
        "scenario": scenario.name,
        "seed": args.seed,
        "wall_time_s": time.monotonic() - start,
        **result.summary(),
        "touchdown_speed_mps": None if touchdown is None else touchdown(),
        "app_phases": log.metadata.get("app_phases", ""),
        "links": radio,
    }
    _write_outputs(args, result, summary, saved, scenario.name)
    return result, summary


def _campaign_summary(
    args: FlyArgs, config: FlightConfig, scenario: Any, results: list[Any], start: float
) -> dict[str, Any]:
    """A campaign's JSON summary (its cases, how many ended safe), written to
    ``args.json_path``; ``start`` is the campaign's ``time.monotonic()`` (s)."""
    summary = {
        "policy": args.policy,
        "control": config.control,
        "scenario": scenario.name,
        "faults": list(args.faults),
        "seeds": list(args.campaign_seeds),
        "cases": [r.as_dict() for r in results],
        "safe": sum(r.safe for r in results),
        "total": len(results),
        "wall_time_s": time.monotonic() - start,
    }
    _write_json(summary, args.json_path)
    return summary


def run_campaign(args: FlyArgs) -> dict[str, Any]:
    """The fault-injection campaign; prints the table, returns the JSON summary."""
    from cf_overtake.hardware.faults import run_fault_campaign, summary_table

    check_args(args)
    scenario = make_scenario(args.scenario, _rng(args.seed))
    config = replace(_flight_config(args), threaded_policy=False)
    start = time.monotonic()
    policy = _load_policy(args, config)
    config = replace(config, control=policy_control(policy, args.control))
    if args.sim_obstacle_drone:
        return _two_drone_campaign(args, scenario, policy, replace(config, threaded_policy=True))
    results = run_fault_campaign(
        policy,
        scenario,
        args.faults,
        args.campaign_seeds,
        config,
        _sim_config(args, realtime=False),
    )
    table = summary_table(results)
    print(table, file=sys.stderr if args.json_path == "-" else sys.stdout)
    return _campaign_summary(args, config, scenario, results, start)


def _two_drone_campaign(
    args: FlyArgs, scenario: Any, policy: Any, config: FlightConfig
) -> dict[str, Any]:
    """The two-drone cases, each a real-time flight through cflib (two virtual drones)."""
    from cf_overtake.hardware.two_drone_faults import run_two_drone_case, two_drone_table

    start = time.monotonic()
    results = [
        run_two_drone_case(policy, scenario, fault, seed, config, args.param_timeout_s)
        for fault in args.faults
        for seed in args.campaign_seeds
    ]
    print(two_drone_table(results), file=sys.stderr if args.json_path == "-" else sys.stdout)
    return _campaign_summary(args, config, scenario, results, start)


def run(args: FlyArgs) -> dict[str, Any]:
    """A campaign if ``args.faults``, else one flight; the JSON summary."""
    if args.faults:
        return run_campaign(args)
    return run_flight(args)[1]


def _virtual_divergence(link: Link | None) -> str:
    """Why the virtual Crazyflie behind ``link`` stopped simulating (its MuJoCo state
    diverged), or "" (it did not, or ``link`` is not a ``sim://`` one)."""
    uri = str(getattr(link, "uri", ""))
    if link is None or not uri.startswith("sim://"):
        return ""
    from cf_overtake.hardware.virtual_cf.driver import running_firmware

    firmware = running_firmware(uri)
    return "" if firmware is None else str(getattr(firmware.drone, "unstable", "") or "")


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
    except (ValueError, FileNotFoundError, PolicyLoadError, OnboardBuildError) as exc:
        print(f"fly.py: {exc}", file=sys.stderr)
        return 2
    except FlightInterrupted as stop:
        where = f"flight log: {stop.log_path}" if stop.log_path else "no flight log (no --out)"
        if stop.after:
            summary_path = stop.log_path.parent / "summary.json" if stop.log_path else None
            print(f"\nfly.py: interrupted while drawing the figure, after the flight ended "
                  f"({stop.after}); {where}, summary: {summary_path}", file=sys.stderr)  # fmt: skip
            return 130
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
