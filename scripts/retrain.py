#!/usr/bin/env python
"""Train a fresh student on a finished distillation run's labels (cf_overtake.distill.retrain).

python scripts/retrain.py runs/X out/h0.zip --history-steps 0     # ablate the history
python scripts/retrain.py runs/X out/wide.zip --net-arch 512 512 --epochs 40
"""

from __future__ import annotations

import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")


def main(argv: list[str] | None = None) -> int:
    """Parse, retrain, print where the student is; the exit code."""
    import torch

    from cf_overtake.cli import OneLineParser, output_file
    from cf_overtake.distill.retrain import retrain

    torch.set_num_threads(1)  # 2 threads spin-wait on 2-core machines
    parser = OneLineParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", help="a finished run folder (its manifest.json)")
    parser.add_argument("out", type=output_file(".zip"), help="the new student .zip")
    parser.add_argument("--epochs", type=int, default=30, help="passes over the labels")
    parser.add_argument("--history-steps", type=int, default=None, help="remembered steps")
    parser.add_argument("--net-arch", type=int, nargs="+", default=None, help="hidden widths")
    parser.add_argument("--seed", type=int, default=None, help="initialisation seed")
    parser.add_argument(
        "--action-change-weight",
        type=float,
        default=None,
        help="smoothness term of the loss (see DistillConfig)",
    )
    parser.add_argument(
        "--proximity-weight",
        type=float,
        default=None,
        help="extra loss weight of the labels near the other drone (see DistillConfig)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    args = parser.parse_args(argv)
    changes = {k: v for k, v in (("history_steps", args.history_steps), ("seed", args.seed),
                                 ("net_arch", args.net_arch),
                                 ("action_change_weight", args.action_change_weight),
                                 ("proximity_weight", args.proximity_weight))
               if v is not None}  # fmt: skip
    try:
        result = retrain(args.run, args.out, epochs=args.epochs, progress=not args.quiet,
                         **changes)  # fmt: skip
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"student: {result['student']} (holdout MSE {result['training']['holdout_mse'][-1]:.3g})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
