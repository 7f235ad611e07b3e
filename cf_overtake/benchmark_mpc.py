"""Benchmark: the report's solver (``ipopt-seed``) against the real-time one on the same
closed-loop cases, in one process, on the model plant.

Timings are wall-clock solve times per control step (parameter updates included),
measured by :func:`cf_overtake.mpc.closed_loop.run_closed_loop`. Speed-ups are ratios of
medians from the same run.
"""

from __future__ import annotations

import os
import platform
from pathlib import Path
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from cf_overtake.jsonio import write_json
from cf_overtake.mpc.closed_loop import CASES, ClosedLoopResult, run_closed_loop
from cf_overtake.mpc.config import MPCConfig
from cf_overtake.mpc.controller import MPC

__all__ = ["run_mpc_benchmark", "summarize", "format_table"]

BASELINE = "ipopt-seed"
REALTIME = "acados-rti"


def summarize(result: ClosedLoopResult) -> dict[str, Any]:
    """The benchmark's figures of one closed loop."""
    ms = result.solve_ms
    return {
        "steps": int(ms.size),
        "median_ms": float(np.median(ms)),
        "p95_ms": float(np.percentile(ms, 95)),
        "p99_ms": float(np.percentile(ms, 99)),
        "max_ms": float(ms.max()),
        "iterations_median": float(np.median(result.iterations)),
        "failures": int(result.failures),
        "closed_loop_cost": float(result.closed_loop_cost),
        "final_target_distance_m": result.final_target_distance_m,
        "min_obstacle_distance_m": result.min_obstacle_distance_m,
    }


def run_mpc_benchmark(
    *,
    quick: bool = False,
    solvers: tuple[str, ...] = (BASELINE, REALTIME),
    base_config: MPCConfig | None = None,
    json_path: str | Path | None = None,
) -> dict[str, Any]:
    """Fly every case with every solver; return (and optionally write) the figures.

    :param quick: 0.3 s per case instead of the full manoeuvre (for tests).
    """
    base = base_config or MPCConfig()
    out: dict[str, Any] = {
        "machine": {
            "processor": platform.processor(),
            "python": platform.python_version(),
            "cpus": os.cpu_count(),
            "load_average_at_start": os.getloadavg(),
        },
        "quick": quick,
        "cases": {},
        "speedup": {},
    }
    jobs = [(case, solver) for case in CASES for solver in solvers]
    for case, solver in tqdm(jobs, desc="MPC benchmark", unit="run"):
        cfg = case.config(base.with_(solver=solver))
        mpc = MPC(cfg)  # built (and, for acados, compiled) outside the timed loop
        duration = 0.3 if quick else case.duration_s
        result = run_closed_loop(case, duration_s=duration, mpc=mpc)
        out["cases"].setdefault(case.name, {})[solver] = summarize(result)
    out["machine"]["load_average_at_end"] = os.getloadavg()
    for name, by_solver in out["cases"].items():
        if BASELINE in by_solver and REALTIME in by_solver:
            out["speedup"][name] = (
                by_solver[BASELINE]["median_ms"] / by_solver[REALTIME]["median_ms"]
            )
    if json_path is not None:
        write_json(json_path, out)
    return out


def format_table(report: dict[str, Any]) -> str:
    """A plain-text table of a benchmark report."""
    head = (
        f"{'case':22s} {'solver':11s} {'median':>8s} {'p95':>8s} {'p99':>8s} {'max':>8s} "
        f"{'iter':>5s} {'fail':>4s} {'cost':>10s} {'to target':>9s} {'min gap':>8s}"
    )
    lines = [head, "-" * len(head)]
    for name, by_solver in report["cases"].items():
        for solver, s in by_solver.items():
            lines.append(
                f"{name:22s} {solver:11s} {s['median_ms']:7.2f}m {s['p95_ms']:7.2f}m "
                f"{s['p99_ms']:7.2f}m {s['max_ms']:7.2f}m {s['iterations_median']:5.0f} "
                f"{s['failures']:4d} {s['closed_loop_cost']:10.1f} "
                f"{s['final_target_distance_m']:8.4f}m {s['min_obstacle_distance_m']:7.3f}m"
            )
        if name in report["speedup"]:
            lines.append(
                f"{'':22s} speed-up {BASELINE} / {REALTIME}: {report['speedup'][name]:.0f}x"
            )
    lines.append("(times in ms per control step; 'to target' = final distance)")
    return "\n".join(lines)
