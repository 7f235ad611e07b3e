#!/usr/bin/env python
"""A policy under the conditions of a real flight, one at a time (cf_overtake.robustness).

python scripts/robustness.py --policy nn --episodes 200 --seed 5000 --json out/nn.json
python scripts/robustness.py --policy mpc --control attitude --conditions delay_3 mass_20
python scripts/robustness.py --policy nn --filter --json out/nn_filtered.json
"""

from __future__ import annotations

import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")


def main(argv: list[str] | None = None) -> int:
    """Parse the arguments, evaluate, print one line per condition; the exit code."""
    from cf_overtake.cli import OneLineParser, output_file
    from cf_overtake.evaluate import EvaluationInterrupted
    from cf_overtake.robustness import CONDITIONS, evaluate_conditions

    parser = OneLineParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default="nn", help="mpc, nn or a student .zip / settings .toml")
    parser.add_argument(
        "--control",
        choices=("rotor_speeds", "attitude"),
        default=None,
        help="the env's control mode (default: the env's, rotor speeds)",
    )
    parser.add_argument("--scenario", default="mixed", help="env scenario (default mixed)")
    parser.add_argument("--episodes", type=int, default=200, help="episodes per condition")
    parser.add_argument("--seed", type=int, default=5000, help="first seed (held out: 5000+)")
    parser.add_argument("--workers", type=int, default=None, help="processes (default: cores)")
    parser.add_argument(
        "--conditions",
        nargs="+",
        choices=list(CONDITIONS),
        default=None,
        help="which conditions (default: all)",
    )
    parser.add_argument(
        "--filter", action="store_true", help="wrap a student in the MPC safety filter and monitor"
    )
    parser.add_argument(
        "--max-tilt-step", type=float, default=None, metavar="DEG",
        help="attitude mode: roll / pitch setpoints move at most DEG per step",
    )  # fmt: skip
    parser.add_argument(
        "--json", default=None, type=output_file(".json"), help="write the figures here"
    )
    args = parser.parse_args(argv)  # fmt: skip
    if args.episodes < 1 or args.seed < 0 or (args.workers is not None and args.workers < 1):
        parser.error("--episodes and --workers must be >= 1, --seed >= 0")
    options = {"safety_filter": True} if args.filter else {}
    if args.max_tilt_step is not None:
        options["max_tilt_step_deg"] = args.max_tilt_step
    try:
        result = evaluate_conditions(
            args.policy, scenario=args.scenario, episodes=args.episodes, seed=args.seed,
            control=args.control, conditions=args.conditions, policy_options=options,
            workers=args.workers, json_path=args.json,
        )  # fmt: skip
    except EvaluationInterrupted:
        print("interrupted: the finished conditions are in the JSON", file=sys.stderr)
        return 130
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"{'condition':<14} {'success':>8} {'collide':>8} {'crash':>8} {'min sep':>8}")
    for name, row in result["conditions"].items():

        def pct(v: float | None) -> str:
            return "-" if v is None else f"{100 * v:.1f}%"

        sep = row["min_separation_m"]
        print(f"{name:<14} {pct(row['success_rate']):>8} {pct(row['collision_rate']):>8} "
              f"{pct(row['crash_rate']):>8} {'-' if sep is None else f'{sep:.3f}':>8}")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
