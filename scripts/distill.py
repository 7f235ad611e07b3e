#!/usr/bin/env python
"""Distil the MPC expert into a small neural policy by DAgger; ship it with --install.

    python scripts/distill.py                       # the default run (<= 20 min on 2 cores)
    python scripts/distill.py --install             # ... and copy it into agents/
    python scripts/distill.py --quick               # a few seconds (tests)
    python scripts/distill.py --resume runs/distill-X --iterations 12   # extend a run
    python scripts/distill.py --install-from runs/distill-X             # ship a finished run
    python scripts/distill.py --finetune-steps 50000  # PPO from the distilled student

Every field of cf_overtake.distill.DistillConfig is a flag (--episodes-per-iteration,
--net-arch 128 128, --env-options '{"action_delay_steps": 1}', ...). The run folder
(default runs/distill-<time>) gets the dataset, the latest student, student.zip and
student_card.json.
"""

from __future__ import annotations

import argparse
import ast
import inspect
import json
import os
import sys
import time
import typing
from dataclasses import MISSING, fields, replace
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_NUM_THREADS", "1")  # FACTS.md §4

REPO = Path(__file__).resolve().parents[1]


def _field_docs(cls: type) -> dict[str, str]:
    """Attribute docstrings of a dataclass (the string after each field)."""
    tree = ast.parse(inspect.getsource(cls))
    body = tree.body[0].body  # type: ignore[attr-defined]
    docs = {}
    for node, nxt in zip(body, body[1:], strict=False):
        if (
            isinstance(node, ast.AnnAssign)
            and isinstance(nxt, ast.Expr)
            and isinstance(getattr(nxt, "value", None), ast.Constant)
        ):
            docs[node.target.id] = str(nxt.value.value)  # type: ignore[attr-defined]
    return docs


def _optional(kind: type) -> typing.Callable[[str], object]:
    def parse(text: str) -> object:
        return None if text.lower() == "none" else kind(text)

    return parse


def build_parser() -> argparse.ArgumentParser:
    """The command line: run control flags, then one flag per DistillConfig field."""
    from cf_overtake.distill import DistillConfig

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--run-dir", type=Path, help="run folder (default runs/distill-<time>)")
    p.add_argument("--resume", type=Path, metavar="RUN_DIR", help="continue / extend this run")
    p.add_argument("--quick", action="store_true", help="a few seconds: 2 tiny iterations")
    p.add_argument("--install", action="store_true", help="copy the result into agents/")
    p.add_argument("--install-from", type=Path, metavar="RUN_DIR",
                   help="only copy this finished run into agents/")  # fmt: skip
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    docs = _field_docs(DistillConfig)
    hints = typing.get_type_hints(DistillConfig)
    group = p.add_argument_group("DistillConfig (defaults: the shipped student's run)")
    for f in fields(DistillConfig):
        flag = "--" + f.name.replace("_", "-")
        default = f.default if f.default is not MISSING else f.default_factory()  # type: ignore[misc]
        hint = hints[f.name]
        text = f"{docs.get(f.name, '')} (default: {default})".replace("%", "%%")
        kw: dict = {"default": argparse.SUPPRESS, "help": text}  # absent: not an override
        args_ = [a for a in typing.get_args(hint) if a is not type(None)]
        if type(None) in typing.get_args(hint):  # "X | None": a value, or "none"
            kw.update(type=_optional(args_[0]), metavar=args_[0].__name__.upper() + "|none")
        elif typing.get_origin(hint) is tuple:
            kw.update(nargs="+", type=typing.get_args(hint)[0])
        elif typing.get_origin(hint) is dict:
            kw.update(type=json.loads, metavar="JSON")
        else:
            kw.update(type=hint)
        group.add_argument(flag, dest=f.name, **kw)
    return p


def main(argv: list[str] | None = None) -> int:
    """Parse, run (or resume) the distillation, print the card's figures; exit code."""
    args = build_parser().parse_args(argv)
    from cf_overtake.distill import DistillConfig, distill, install, quick_config

    if args.install_from is not None:
        try:
            paths = install(args.install_from)
        except FileNotFoundError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        print("installed " + ", ".join(str(p) for p in paths))
        return 0
    given = vars(args)
    overrides = {f.name: given[f.name] for f in fields(DistillConfig) if f.name in given}
    if args.resume is not None:
        saved = json.loads((args.resume / "config.json").read_text())
        config = replace(DistillConfig.from_json(saved), **overrides)
        run_dir = args.resume
    else:
        config = quick_config(**overrides) if args.quick else DistillConfig(**overrides)
        stamp = time.strftime("%Y%m%d-%H%M%S")
        run_dir = args.run_dir or REPO / "runs" / f"distill-{'quick-' if args.quick else ''}{stamp}"
    try:
        card = distill(config, run_dir, resume=args.resume is not None, progress=not args.quiet)
    except (ValueError, FileNotFoundError, FileExistsError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    summary = {
        "run_dir": str(run_dir),
        "dataset_samples": card["dataset"]["samples"],
        "holdout_action_mse": card["training"]["holdout_action_mse"],
        "untrained_holdout_action_mse": card["training"]["untrained_holdout_action_mse"],
        "evaluation": {who: {s: m["success_rate"] for s, m in by.items()}
                       for who, by in card["evaluation"].items() if isinstance(by, dict)
                       and who in ("student", "expert", "student_filtered")},
        "success_gap_pp": card["evaluation"].get("success_gap_pp"),
        "student_us": card.get("inference", {}).get("student_us"),
        "wall_time_s": card["wall_time_s"],
    }  # fmt: skip
    print(json.dumps(summary, indent=2))
    if args.install:
        paths = install(run_dir)
        print("installed " + ", ".join(str(p) for p in paths))
    return 0


if __name__ == "__main__":
    sys.exit(main())
