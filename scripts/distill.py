#!/usr/bin/env python
"""Distil the MPC expert into a small neural policy by DAgger; ship it with --install.

    python scripts/distill.py                       # rotor-speed student (<= 30 min, 2 cores)
    python scripts/distill.py --control attitude    # the send_setpoint (attitude) student
    python scripts/distill.py --install             # ... and copy it into agents/
    python scripts/distill.py --quick               # ~20 s (tests)
    python scripts/distill.py --large --workers 16  # more data, bigger net (more cores)
    python scripts/distill.py --large --workers 64 --ray-address 10.0.0.5:6379  # a Ray cluster
    python scripts/distill.py --resume runs/distill-X --iterations 12   # extend a run
    python scripts/distill.py --install-from runs/distill-X             # ship a finished run
    python scripts/distill.py --finetune-steps 50000  # PPO from the distilled student

Every field of cf_overtake.distill.DistillConfig is a flag (--episodes-per-iteration,
--net-arch 128 128, --env-options '{"action_delay_steps": 1}', ...). The run folder
(default runs/distill-<time>) gets manifest.json, data/ and students/ per iteration, and
at the end student.zip + student_card.json (student_attitude.* for --control attitude).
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
os.environ.setdefault("OMP_NUM_THREADS", "1")  # docs/software.md §2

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


def _boolean(text: str) -> bool:
    value = text.strip().lower()
    if value in ("1", "true", "yes", "on"):
        return True
    if value in ("0", "false", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"expected true or false, got {text!r}")


def _json_object(text: str) -> dict:
    try:
        value = json.loads(text)
    except json.JSONDecodeError as e:
        raise argparse.ArgumentTypeError(f"not JSON ({e.msg}): {text!r}") from None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"expected a JSON object {{...}}, got {text!r}")
    return value


def _optional(kind: type) -> typing.Callable[[str], object]:
    def parse(text: str) -> object:
        return None if text.lower() == "none" else kind(text)

    parse.__name__ = kind.__name__
    return parse


def build_parser() -> argparse.ArgumentParser:
    """The command line: run control flags, then one flag per DistillConfig field."""
    from cf_overtake.cli import OneLineParser
    from cf_overtake.distill import DistillConfig

    p = OneLineParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--run-dir", type=Path, help="run folder (default runs/distill-<time>)")
    p.add_argument("--resume", type=Path, metavar="RUN_DIR", help="continue / extend this run")
    p.add_argument("--quick", action="store_true", help="~20 s: 2 tiny iterations (tests)")
    p.add_argument(
        "--robust",
        action="store_true",
        help="the conditions of a real flight over the whole task space, a privileged "
        "teacher, six remembered steps (docs/student.md §8, §10: the shipped students)",
    )
    p.add_argument(
        "--large",
        action="store_true",
        help="more episodes and a bigger network, for machines with more cores",
    )
    p.add_argument(
        "--control",
        choices=("rotor_speeds", "attitude"),
        help="the student's control mode (sets env_options['control'])",
    )
    p.add_argument("--install", action="store_true", help="copy the result into agents/")
    p.add_argument("--install-from", type=Path, metavar="RUN_DIR",
                   help="only copy this finished run into agents/")  # fmt: skip
    p.add_argument(
        "--ray",
        action="store_true",
        help="rollouts and evaluations on Ray: a local Ray, or $RAY_ADDRESS's cluster if set "
        "(same as --backend ray)",
    )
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
            kw.update(type=_json_object, metavar="JSON")
        elif hint is bool:
            kw.update(type=_boolean, metavar="true|false")
        else:
            kw.update(type=hint)
        group.add_argument(flag, dest=f.name, **kw)
    return p


def _fail(message: str) -> int:
    print(f"error: {_flag_names(message)}", file=sys.stderr)
    return 2


def _flag_names(message: str) -> str:
    """A DistillConfig message that starts with a field's name, with the flag's name
    instead (``seed must be ...`` -> ``--seed must be ...``)."""
    from cf_overtake.distill import DistillConfig

    head, _, rest = message.partition(" ")
    if head in {f.name for f in fields(DistillConfig)}:
        return f"--{head.replace('_', '-')} {rest}"
    return message


def _config(args: argparse.Namespace) -> tuple[object, Path, bool]:
    """The run's configuration, folder and whether it resumes; ``ValueError`` if bad."""
    from cf_overtake.distill import (
        DistillConfig,
        Manifest,
        check_resume,
        large_config,
        quick_config,
        robust_config,
    )
    from cf_overtake.distill.run import check_env_options

    given = vars(args)
    overrides = {f.name: given[f.name] for f in fields(DistillConfig) if f.name in given}
    if args.control is not None:
        base_env = overrides.get("env_options")
        if base_env is not None and base_env.get("control", args.control) != args.control:
            raise ValueError(
                f"--control {args.control} contradicts --env-options' control "
                f"{base_env['control']!r}: give one of them"
            )
        if base_env is None:
            base_env = (
                quick_config()
                if args.quick
                else robust_config()
                if args.robust
                else DistillConfig()
            ).env_options
        overrides["env_options"] = {**base_env, "control": args.control}
    if args.ray:
        overrides["backend"] = "ray"
    if sum((args.quick, args.large, args.robust)) > 1:
        raise ValueError("--quick, --large and --robust exclude each other")
    if args.resume is not None:
        if args.run_dir is not None or args.quick or args.large or args.robust:
            raise ValueError(
                "--resume continues a run as it was made: drop --run-dir/--quick/--large/--robust"
            )
        saved = Manifest.load(args.resume).config
        config = replace(saved, **overrides)
        check_resume(args.resume, config)
        config.executor_spec().check()
        check_env_options(config)
        return config, args.resume, True
    preset = (
        quick_config
        if args.quick
        else large_config
        if args.large
        else robust_config
        if args.robust
        else DistillConfig
    )
    config = preset(**overrides)
    config.executor_spec().check()  # Ray missing, or an address that does not answer
    check_env_options(config)  # an unknown or bad env option, before the folder is made
    stamp = time.strftime("%Y%m%d-%H%M%S")
    kind = "quick-" if args.quick else "large-" if args.large else "robust-" if args.robust else ""
    run_dir = args.run_dir or REPO / "runs" / f"distill-{kind}{stamp}"
    if (run_dir / "manifest.json").exists():
        raise FileExistsError(f"{run_dir} holds a run already: resume it (--resume {run_dir})")
    if run_dir.exists() and not run_dir.is_dir():
        raise ValueError(f"--run-dir {run_dir} is a file, not a folder")
    _check_writable(run_dir)
    return config, run_dir, False


def _check_writable(folder: Path) -> None:
    """The run folder can be created and written (checked before any work is done; an
    empty folder is a valid place to start a run)."""
    probe = folder / ".write-test"
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe.write_text("")
        probe.unlink()
    except OSError as e:
        raise ValueError(f"cannot write the run folder {folder}: {e.strerror or e}") from None


def _what_is_saved(run_dir: Path) -> str:
    """What an interrupted run left in ``run_dir``, and how to go on from there."""
    from cf_overtake.distill import Manifest

    try:
        done = Manifest.load(run_dir).iterations_done
    except (FileNotFoundError, ValueError):
        done = 0
    if done == 0:
        return (f"no DAgger iteration had finished, nothing was saved to resume from "
                f"({run_dir}); start the run again (the same --run-dir may be reused)")  # fmt: skip
    return (f"{done} finished DAgger iteration(s) are saved in {run_dir}; continue with "
            f"`python scripts/distill.py --resume {run_dir}`")  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    """Parse and check everything, run (or resume) the distillation, print the card's
    figures; exit code (2: bad arguments, 130: interrupted)."""
    args = build_parser().parse_args(argv)
    from cf_overtake.distill import distill, install
    from cf_overtake.distill.rollouts import RolloutsFailedError
    from cf_overtake.parallel import WorkerStartError

    if args.install_from is not None:
        try:
            paths = install(args.install_from)
        except (FileNotFoundError, ValueError) as e:
            return _fail(str(e))
        print("installed " + ", ".join(str(p) for p in paths))
        return 0
    try:
        config, run_dir, resume = _config(args)
    except (ValueError, TypeError, FileNotFoundError, FileExistsError) as e:
        return _fail(str(e))
    try:
        card = distill(config, run_dir, resume=resume, progress=not args.quiet)
    except (ValueError, FileNotFoundError, FileExistsError) as e:
        return _fail(str(e))
    except (WorkerStartError, RolloutsFailedError) as e:
        print(f"error: {e}".splitlines()[0], file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"\ninterrupted: {_what_is_saved(run_dir)}", file=sys.stderr)
        return 130
    evaluation = card["evaluation"]
    summary = {
        "run_dir": str(run_dir),
        "control": card["student"]["control"],
        "dataset_samples": card["dataset"]["samples"],
        "label_failures": card["dataset"]["label_failures"],
        "holdout_action_mse": card["training"].get("holdout_action_mse"),
        "untrained_holdout_action_mse": card["training"].get("untrained_holdout_action_mse"),
        "evaluation": {who: {s: m["success_rate"] for s, m in by.items() if isinstance(m, dict)}
                       for who, by in evaluation.items()
                       if who in ("student", "expert", "student_filtered")},
        "intervention_rate": {s: m.get("intervention_rate") for s, m in
                              evaluation.get("student_filtered", {}).items()
                              if isinstance(m, dict)},
        "success_gap_pp": evaluation.get("success_gap_pp"),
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
