#!/usr/bin/env python
"""Passes beneath a hovering obstacle with downwash on: the MPC with the sphere vs an ellipsoid.

The ego flies from (0, 0, 0.5) m to (1, 0, 0.5) m; the other drone hovers above the middle
of that line, --heights above it. Each pass is flown with the env's downwash on
(cf_overtake/envs/downwash.py) and again with it off (same seed, same keep-out): the
height lost is the largest z(off) - z(on) at the same time. docs/downwash.md reports it.

python scripts/downwash_pass.py --json out/downwash_pass.json
python scripts/downwash_pass.py --heights 0.2 --seeds 1 --radii 0.24 0.24 0.6
"""

from __future__ import annotations

import math
import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")

START_M, TARGET_M = (0.0, 0.0, 0.5), (1.0, 0.0, 0.5)
MAX_STEPS = 500  # the registration's 10 s


def _fly(keep_out, height_m: float, seed: int, jitter_m: float, downwash: bool) -> dict:
    """One pass; its figures and its ego heights (m) per step."""
    import numpy as np

    from cf_overtake import load_policy
    from cf_overtake.envs.cf_overtake_env import CfOvertakeEnv
    from cf_overtake.envs.downwash import DEFAULT_DOWNWASH
    from cf_overtake.envs.scenarios import Scenario

    obstacle = (0.5, 0.0, START_M[2] + height_m)
    # the seed's start: jittered here (the env jitters named scenarios, not a Scenario)
    start = np.add(START_M, np.random.default_rng(seed).uniform(-jitter_m, jitter_m, 3))
    scenario = Scenario(tuple(start), TARGET_M, obstacle, name=f"under_{height_m:g}")
    env = CfOvertakeEnv(scenario=scenario, downwash=downwash)
    options = {} if keep_out is None else {"keep_out_radii_m": tuple(keep_out)}
    policy = load_policy("mpc", env, **options)
    obs, info = env.reset(seed=seed)
    policy.reset()
    z, separation, force = [info["ego_state"][2]], [info["separation_m"]], [0.0]
    success = collision = crash = False
    for _ in range(MAX_STEPS):
        obs, _, terminated, _, info = env.step(policy.act(obs))
        p = info["ego_state"][0:3]
        z.append(float(p[2]))
        separation.append(float(info["separation_m"]))
        force.append(DEFAULT_DOWNWASH.force_n(p, info["obstacle_pos"]) if downwash else 0.0)
        success, collision = bool(info["is_success"]), bool(info["collision"])
        crash = bool(info["out_of_bounds"] or info["floor_contact"])
        if terminated:
            break
    env.close()
    return {
        "success": success,
        "collision": collision,
        "crash": crash,
        "min_separation_m": float(min(separation)),
        "max_drop_below_start_m": float(max(0.0, start[2] - min(z))),
        "max_downwash_force_n": float(max(force)),
        "time_s": (len(z) - 1) * env.control_dt_s,
        "z": np.array(z),
    }


def run(keep_outs: dict, heights: list[float], seeds: int, jitter_m: float) -> dict:
    """Every keep-out on every height and seed, downwash on and off."""
    rows = []
    for name, radii in keep_outs.items():
        for height in heights:
            for seed in range(seeds):
                on = _fly(radii, height, seed, jitter_m, downwash=True)
                off = _fly(radii, height, seed, jitter_m, downwash=False)
                n = min(len(on["z"]), len(off["z"]))
                lost = float(max(0.0, (off["z"][:n] - on["z"][:n]).max()))
                rows.append({
                    "keep_out": name, "radii_m": radii, "height_above_m": height, "seed": seed,
                    "height_lost_m": lost, "success_without_downwash": off["success"],
                    **{k: v for k, v in on.items() if k != "z"},
                })  # fmt: skip
    summary = {}
    for name in keep_outs:
        mine = [r for r in rows if r["keep_out"] == name]
        summary[name] = {
            "passes": len(mine),
            "success": sum(r["success"] for r in mine),
            "collisions": sum(r["collision"] for r in mine),
            "crashes": sum(r["crash"] for r in mine),
            "min_separation_m": min(r["min_separation_m"] for r in mine),
            "max_height_lost_m": max(r["height_lost_m"] for r in mine),
            "mean_height_lost_m": sum(r["height_lost_m"] for r in mine) / len(mine),
            "max_downwash_force_n": max(r["max_downwash_force_n"] for r in mine),
        }
    return {"keep_outs": keep_outs, "heights_m": heights, "seeds": seeds,
            "start_jitter_m": jitter_m, "passes": rows, "summary": summary}  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    """Parse, fly, print a table (and write --json); exit code 0."""
    from cf_overtake.cli import OneLineParser, output_file
    from cf_overtake.jsonio import write_json
    from cf_overtake.params import DEFAULT_PARAMS

    parser = OneLineParser(description=__doc__.splitlines()[0])
    parser.add_argument("--heights", type=float, nargs="+", default=[0.15, 0.2, 0.25, 0.3],
                        help="obstacle height above the path (m)")  # fmt: skip
    parser.add_argument("--seeds", type=int, default=2, help="passes per height (start jitter)")
    parser.add_argument("--jitter", type=float, default=0.02, help="start jitter per axis (m)")
    parser.add_argument("--radii", type=float, nargs=3, default=None, metavar=("RX", "RY", "RZ"),
                        help="the ellipsoid's radii (m; default 3d, 3d, 0.3)")  # fmt: skip
    parser.add_argument(
        "--json", default=None, type=output_file(".json"), help="write the figures here"
    )
    args = parser.parse_args(argv)
    if args.seeds < 1 or not all(0.0 < h < 0.9 and math.isfinite(h) for h in args.heights):
        parser.error("--seeds must be >= 1 and --heights in (0, 0.9) m")
    if not (0.0 <= args.jitter <= 0.05):
        parser.error("--jitter must lie in [0, 0.05] m")
    radii = args.radii or [DEFAULT_PARAMS.safety_radius_m, DEFAULT_PARAMS.safety_radius_m, 0.3]
    if not all(0.0 < r < 1.0 for r in radii):
        parser.error("--radii must lie in (0, 1) m")
    keep_outs = {"sphere": None, "ellipsoid": [float(r) for r in radii]}
    result = run(keep_outs, args.heights, args.seeds, args.jitter)
    print(f"{'keep-out':10} {'h (m)':>6} {'seed':>4} {'ok':>3} {'coll':>4} {'min sep':>8} "
          f"{'lost (m)':>8} {'drop (m)':>8} {'F max (N)':>9}")  # fmt: skip
    for r in result["passes"]:
        print(f"{r['keep_out']:10} {r['height_above_m']:6.2f} {r['seed']:4d} "
              f"{'y' if r['success'] else 'n':>3} {'y' if r['collision'] else 'n':>4} "
              f"{r['min_separation_m']:8.3f} {r['height_lost_m']:8.3f} "
              f"{r['max_drop_below_start_m']:8.3f} {r['max_downwash_force_n']:9.4f}")  # fmt: skip
    for name, s in result["summary"].items():
        print(f"{name}: {s['success']}/{s['passes']} success, {s['collisions']} collisions, "
              f"min separation {s['min_separation_m']:.3f} m, height lost max "
              f"{s['max_height_lost_m']:.3f} m (mean {s['mean_height_lost_m']:.3f})")  # fmt: skip
    if args.json is not None:
        print(f"wrote {write_json(args.json, result)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
