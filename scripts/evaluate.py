#!/usr/bin/env python
"""Evaluate a policy on CfOvertake-v0 (MuJoCo): success, collisions, separation, compute.

python scripts/evaluate.py --policy mpc --scenario seed --episodes 50 --json out.json
python scripts/evaluate.py --policy nn --scenario overtake --episodes 50 --video ep.mp4
python scripts/evaluate.py --compare mpc nn --scenario overtake --video side_by_side.mp4
python scripts/evaluate.py --policy mpc --episodes 400 --ray-address 10.0.0.5:6379  # a Ray cluster
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")


def _int_at_least(low: int):  # noqa: ANN202
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"{value} must be >= {low}")
        return value

    return parse


def _non_negative(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (value >= 0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"{value} must be a finite number >= 0")
    return value


def build_parser() -> argparse.ArgumentParser:
    """The command line (every env realism option has a flag). Defaults are read from
    :class:`~cf_overtake.evaluate.EvalConfig`, ``DEFAULT_ENV_OPTIONS`` and the env's
    own keyword defaults, so each is written once."""
    import inspect

    from cf_overtake.cli import OneLineParser, field_default
    from cf_overtake.envs.cf_overtake_env import CfOvertakeEnv
    from cf_overtake.envs.realism import DomainRandomization
    from cf_overtake.envs.scenarios import SCENARIO_NAMES
    from cf_overtake.evaluate import DEFAULT_ENV_OPTIONS, EvalConfig

    env_default = {k: v.default for k, v in inspect.signature(CfOvertakeEnv).parameters.items()}
    env_default.update(DEFAULT_ENV_OPTIONS)
    rand_default = {
        f: field_default(DomainRandomization, f) for f in ("mass", "inertia", "ct", "cd")
    }
    rand_default.update(env_default.get("randomize") or {})

    def cfg(name: str):  # noqa: ANN202
        return field_default(EvalConfig, name)

    p = OneLineParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument(
        "--policy", default=cfg("policy"), help="mpc, nn, or a path (.toml MPC / .zip student)"
    )
    p.add_argument("--scenario", default=cfg("scenario"), help=", ".join(SCENARIO_NAMES))
    p.add_argument("--episodes", type=_int_at_least(1), default=cfg("episodes"))
    p.add_argument(
        "--seed", type=_int_at_least(0), default=cfg("seed"), help="first episode seed (seed + i)"
    )
    p.add_argument(
        "--workers",
        type=_int_at_least(1),
        default=cfg("workers"),
        help="processes (default: cores)",
    )
    p.add_argument(
        "--ray",
        action="store_true",
        help="run the episodes on Ray: a local Ray, or $RAY_ADDRESS's cluster if set",
    )
    p.add_argument(
        "--ray-address",
        default=cfg("ray_address"),
        metavar="ADDRESS",
        help="join this Ray cluster (host:port from `ray start --head`; implies --ray)",
    )
    p.add_argument("--json", type=Path, help="write the metrics here (after every episode)")
    p.add_argument("--plots", type=Path, help="folder for figures of the first episode")
    p.add_argument("--video", type=Path, help="mp4 of the first episode")
    p.add_argument("--camera", default=None, help="video camera: chase (default), wide, overview")
    p.add_argument(
        "--compare",
        nargs="+",
        metavar="POLICY",
        help="only a video: these side by side on --seed (needs --video)",
    )
    p.add_argument(
        "--control", default=str(env_default["control"]), choices=["rotor_speeds", "attitude"]
    )
    p.add_argument(
        "--action-delay",
        type=_int_at_least(0),
        default=env_default["action_delay_steps"],
        help="tau_t in control steps",
    )
    p.add_argument(
        "--observation-delay",
        type=_int_at_least(0),
        default=env_default["observation_delay_steps"],
        help="tau_r in control steps",
    )
    p.add_argument(
        "--motor-lag",
        type=_non_negative,
        default=env_default["motor_time_constant_s"],
        help="motor time constant (s)",
    )
    p.add_argument(
        "--obs-noise",
        type=_non_negative,
        default=env_default["obs_noise_std"],
        help="observation noise std",
    )
    p.add_argument(
        "--jitter",
        type=_non_negative,
        default=env_default["start_jitter_m"],
        help="start jitter per axis (m)",
    )
    for name, what in (("mass", "mass"), ("inertia", "inertia"), ("ct", "Ct"), ("cd", "Cd")):
        p.add_argument(
            f"--{name}-rand",
            type=_non_negative,
            default=rand_default[name],
            help=f"{what} randomisation (± fraction, < 1)",
        )
    p.add_argument(
        "--privileged",
        action="store_true",
        help="MPC: predict the obstacle from the scenario's true motion",
    )
    p.add_argument("--filter", action="store_true", help="student: MPC safety filter")
    p.add_argument(
        "--max-tilt-step", type=float, default=None, metavar="DEG",
        help="attitude mode: roll / pitch setpoints move at most DEG per step",
    )  # fmt: skip
    p.add_argument(
        "--trust-pickled-student",
        action="store_true",
        help="also load SB3 student zips without cf-overtake's JSON description, with "
        "PPO.load: this RUNS CODE stored in the file (only for files you trust)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def _config(args: argparse.Namespace):  # noqa: ANN202
    from cf_overtake.evaluate import EvalConfig

    fractions = {
        "mass": args.mass_rand,
        "inertia": args.inertia_rand,
        "ct": args.ct_rand,
        "cd": args.cd_rand,
    }
    randomize = {k: v for k, v in fractions.items() if v != 0}
    env_options = {
        "control": args.control,
        "action_delay_steps": args.action_delay,
        "observation_delay_steps": args.observation_delay,
        "motor_time_constant_s": args.motor_lag,
        "obs_noise_std": args.obs_noise,
        "start_jitter_m": args.jitter,
        "randomize": randomize or None,
    }
    policy_options: dict = {}
    if args.camera:
        env_options["camera"] = args.camera
    if args.privileged:
        policy_options["obstacle_prediction"] = "privileged"
    if args.filter:
        policy_options["safety_filter"] = True
    if args.max_tilt_step is not None:
        policy_options["max_tilt_step_deg"] = args.max_tilt_step
    if args.trust_pickled_student:
        policy_options["trust_pickle"] = True
    return EvalConfig(
        args.policy,
        args.scenario,
        args.episodes,
        args.seed,
        args.workers,
        env_options,
        policy_options,
        backend="ray" if args.ray or args.ray_address else "pool",
        ray_address=args.ray_address,
    )


def main(argv: list[str] | None = None) -> int:
    """Parse arguments, evaluate, print a summary; returns the exit code (2: bad input,
    130: interrupted, with the finished episodes in --json)."""
    args = build_parser().parse_args(argv)
    from cf_overtake.evaluate import EvaluationInterrupted, evaluate
    from cf_overtake.parallel import WorkerStartError

    unused = _unused_flags(args)
    if unused:
        print(f"error: {unused}", file=sys.stderr)
        return 2
    config = _config(args)
    if args.compare:
        return _compare(args, config)
    try:
        metrics = evaluate(
            config,
            json_path=args.json,
            plots_dir=args.plots,
            video_path=args.video,
            progress=not args.quiet,
        )
    except (ValueError, FileNotFoundError, TypeError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except WorkerStartError as e:
        print(f"error: {e}".splitlines()[0], file=sys.stderr)
        return 1
    except EvaluationInterrupted as e:
        where = (
            f"; the {e.episodes_done} finished episode(s) are in {e.json_path}"
            if e.json_path
            else ""
        )
        if e.during != "episodes":
            print(f"interrupted while making the {e.during}, after all {e.episodes_done} "
                  f"episode(s) had finished{where}; no partial video was left",
                  file=sys.stderr)  # fmt: skip
        else:
            print(f"interrupted{where}", file=sys.stderr)
        return 130
    except KeyboardInterrupt:
        print("interrupted before the first episode", file=sys.stderr)
        return 130
    summary = {k: v for k, v in metrics.items() if k not in ("config", "per_episode")}
    print(json.dumps(summary, indent=2))
    if metrics.get("note"):
        print(f"note: {metrics['note']}")
    for failed in metrics["episodes_failed"]:
        print(f"episode seed {failed['seed']} failed: {failed['error']}", file=sys.stderr)
    for what, path in (("metrics", args.json), ("figures", args.plots), ("video", args.video)):
        if path:
            print(f"{what}: {path}")
    return 0


def _unused_flags(args: argparse.Namespace) -> str:
    """Why a flag would do nothing in the chosen mode ("" if none would)."""
    if args.compare and (args.json is not None or args.plots is not None):
        return "--compare writes only the side-by-side --video: drop --json/--plots"
    if args.camera is not None and args.video is None:
        return "--camera picks the video's camera: add --video out.mp4 (or drop --camera)"
    return ""


def _compare(args: argparse.Namespace, config) -> int:
    """--compare: the side-by-side video only."""
    from cf_overtake.video import compare_video

    if args.video is None:
        print("error: --compare writes a video: give --video out.mp4", file=sys.stderr)
        return 2
    try:
        summary = compare_video(config, tuple(args.compare), args.video)
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"interrupted: no video written to {args.video}", file=sys.stderr)
        return 130
    print(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
