#!/usr/bin/env python
"""Benchmarks that print a table and write JSON.

python scripts/benchmark.py mpc --json outputs/benchmark_mpc.json [--quick]
python scripts/benchmark.py policy --json outputs/benchmark_policy.json [--student PATH]
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence


def main(argv: Sequence[str] | None = None) -> int:
    """Parse arguments and run one benchmark; returns the exit code."""
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    sub = parser.add_subparsers(dest="what", required=True)
    mpc = sub.add_parser("mpc", help="ipopt-seed vs the real-time solver on the model closed loops")
    mpc.add_argument("--json", metavar="PATH", help="write the figures to this JSON file")
    mpc.add_argument("--quick", action="store_true", help="0.3 s per case (for tests)")
    env = sub.add_parser("env", help="CfOvertake-v0 steps per second (one process, vectorised)")
    env.add_argument("--json", metavar="PATH", help="write the figures to this JSON file")
    env.add_argument("--seconds", type=float, default=5.0, help="duration of each run (s)")
    env.add_argument("--worlds", default="1,64,1024", help="world counts of the batched env")
    pol = sub.add_parser("policy", help="student vs acados-rti vs ipopt-seed, per action")
    pol.add_argument("--json", metavar="PATH", help="write the figures to this JSON file")
    pol.add_argument("--student", default="nn", help="nn (agents/student.zip) or a zip path")
    pol.add_argument("--quick", action="store_true", help="a few calls of each (for tests)")
    args = parser.parse_args(argv)

    if args.what == "mpc":
        from cf_overtake.benchmark_mpc import format_table, run_mpc_benchmark

        report = run_mpc_benchmark(quick=args.quick, json_path=args.json)
        print(format_table(report))
        if args.json:
            print(f"wrote {args.json}")
        else:
            json.dump(report["speedup"], sys.stdout)
            print()
    elif args.what == "env":
        from cf_overtake.envs.benchmark import format_table as env_table
        from cf_overtake.envs.benchmark import run_env_benchmark

        worlds = tuple(int(n) for n in args.worlds.split(",") if n)
        report = run_env_benchmark(duration_s=args.seconds, json_path=args.json, worlds=worlds)
        print(env_table(report))
        if args.json:
            print(f"wrote {args.json}")
    elif args.what == "policy":
        from cf_overtake.benchmark_policy import format_table as policy_table
        from cf_overtake.benchmark_policy import run_policy_benchmark

        sizes = {"scenarios": ("seed",), "student_calls": 500, "ipopt_seed_calls": 2,
                 "mpc_max_calls": 20} if args.quick else {}  # fmt: skip
        report = run_policy_benchmark(args.json, student=args.student, **sizes)
        print(policy_table(report))
        if args.json:
            print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
