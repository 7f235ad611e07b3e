#!/usr/bin/env python
"""Evaluate a policy on CfOvertake-v0 (MuJoCo): success, collisions, separation, compute.

python scripts/evaluate.py --policy mpc --scenario seed --episodes 50 --json out.json
python scripts/evaluate.py --policy nn --scenario overtake --episodes 50 --video ep.mp4
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")


def build_parser() -> argparse.ArgumentParser:
    """The command line (every env realism option has a flag)."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--policy", default="mpc", help="mpc, nn, or a path (.toml MPC / .zip student)")
    p.add_argument("--scenario", default="seed", help="seed, overtake, crossing or random")
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--seed", type=int, default=1000, help="first episode seed (seed + i)")
    p.add_argument("--workers", type=int, default=None, help="processes (default: cores)")
    p.add_argument("--json", type=Path, help="write the metrics here")
    p.add_argument("--plots", type=Path, help="folder for figures of the first episode")
    p.add_argument("--video", type=Path, help="mp4 of the first episode")
    p.add_argument("--control", default="rotor_speeds", choices=["rotor_speeds", "attitude"])
    p.add_argument("--action-delay", type=int, default=1, help="tau_t in control steps")
    p.add_argument("--observation-delay", type=int, default=0, help="tau_r in control steps")
    p.add_argument("--motor-lag", type=float, default=0.0, help="motor time constant (s)")
    p.add_argument("--obs-noise", type=float, default=0.0, help="observation noise std")
    p.add_argument("--jitter", type=float, default=0.05, help="start jitter per axis (m)")
    p.add_argument("--mass-rand", type=float, default=0.1, help="mass randomisation (± frac)")
    p.add_argument("--inertia-rand", type=float, default=0.0)
    p.add_argument("--ct-rand", type=float, default=0.0)
    p.add_argument("--cd-rand", type=float, default=0.0)
    p.add_argument("--privileged", action="store_true",
                   help="MPC: predict the obstacle from the scenario's true motion")  # fmt: skip
    p.add_argument("--filter", action="store_true", help="student: MPC safety filter")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def main(argv: list[str] | None = None) -> int:
    """Parse arguments, evaluate, print a summary; returns the exit code."""
    args = build_parser().parse_args(argv)
    from cf_overtake.evaluate import EvalConfig, evaluate

    fractions = {"mass": args.mass_rand, "inertia": args.inertia_rand, "ct": args.ct_rand,
                 "cd": args.cd_rand}  # fmt: skip
    randomize = {k: v for k, v in fractions.items() if v > 0}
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
    if args.privileged:
        policy_options["obstacle_prediction"] = "privileged"
    if args.filter:
        policy_options["safety_filter"] = True
    config = EvalConfig(args.policy, args.scenario, args.episodes, args.seed, args.workers,
                        env_options, policy_options)  # fmt: skip
    try:
        metrics = evaluate(config, json_path=args.json, plots_dir=args.plots,
                           video_path=args.video, progress=not args.quiet)  # fmt: skip
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    summary = {k: v for k, v in metrics.items() if k not in ("config",)}
    print(json.dumps(summary, indent=2))
    for what, path in (("metrics", args.json), ("figures", args.plots), ("video", args.video)):
        if path:
            print(f"{what}: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
