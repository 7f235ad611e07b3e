#!/usr/bin/env python
"""Export an attitude-mode student as dependency-free C99 for the Crazyflie (docs/onboard.md).

python scripts/export_onboard.py --student agents/student_attitude.zip --out DIR
python scripts/export_onboard.py --check-observations 10000   # C vs torch / NumPy (gcc)
python scripts/export_onboard.py --arm                        # Cortex-M4F flash, RAM, cycles
"""

from __future__ import annotations

import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")


def main(argv: list[str] | None = None) -> int:
    """Parse, export, print the figures; the exit code (2: a student or build refused)."""
    from cf_overtake import jsonio
    from cf_overtake.onboard.export import ExportConfig, build_parser, run_export
    from cf_overtake.onboard.host import OnboardBuildError

    args = build_parser(__doc__).parse_args(argv)
    config = ExportConfig(**vars(args))
    try:
        figures = run_export(config)
    except (ValueError, FileNotFoundError, OnboardBuildError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(jsonio.dumps(figures))
    return 0


if __name__ == "__main__":
    sys.exit(main())
