#!/usr/bin/env python
"""The MPC expert's online action-delay estimate against the env's true delay
(cf_overtake.delay_estimate).

python scripts/delay_estimate.py --control attitude --episodes 10 --json out/delay.json
"""

from __future__ import annotations

import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")


def main(argv: list[str] | None = None) -> int:
    """Parse the arguments, fly, print one line per true delay; the exit code."""
    from cf_overtake.cli import OneLineParser, output_file
    from cf_overtake.delay_estimate import delay_estimate_report
    from cf_overtake.jsonio import write_json

    parser = OneLineParser(description=__doc__.splitlines()[0])
    parser.add_argument("--control", choices=("rotor_speeds", "attitude"), default="rotor_speeds")
    parser.add_argument("--episodes", type=int, default=10, help="episodes per true delay")
    parser.add_argument("--seed", type=int, default=5000, help="first seed (held out: 5000+)")
    parser.add_argument("--mass-rand", type=float, default=0.2, help="mass ± fraction (-)")
    parser.add_argument(
        "--noise", type=float, default=0.002, help="estimator noise std (m, rad, m/s, rad/s)"
    )
    parser.add_argument("--json", default=None, type=output_file(".json"), help="write here")
    args = parser.parse_args(argv)
    options = {"randomize": {"mass": args.mass_rand}, "obs_noise_std": args.noise,
               "start_jitter_m": 0.05}  # fmt: skip
    try:
        report = delay_estimate_report(
            args.control, episodes=args.episodes, seed=args.seed, env_options=options
        )
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"{'delay':>5} {'correct':>8} {'worst':>8} {'settled after (steps)':>24} {'success':>8}")
    for d, row in report["delays"].items():
        mean, worst = 100 * row["correct_share_mean"], 100 * row["correct_share_min"]
        settled, success = max(row["settled_after_steps"]), 100 * row["success_rate"]
        print(f"{d:>5} {mean:>7.1f}% {worst:>7.1f}% {settled:>24} {success:>7.1f}%")
    if args.json:
        write_json(args.json, report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
