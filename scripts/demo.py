#!/usr/bin/env python
"""The main job of `make demo`: fly the MPC expert, write figures, video and metrics."""

from __future__ import annotations

import argparse
import logging
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", type=Path, default=None, help="output folder")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(message)s")
    from cf_overtake.demo import main as run

    out = run(args.out)
    print(f"\nDemo outputs (figures, metrics.json, videos) are in: {out.resolve()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
