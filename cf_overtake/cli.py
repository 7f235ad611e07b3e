"""What the command-line scripts share: one-line argument errors, defaults read from
the dataclass fields they fill (so a default is written once)."""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from collections.abc import Callable
from dataclasses import MISSING, fields
from pathlib import Path
from typing import Any, NoReturn

__all__ = [
    "OneLineParser",
    "field_default",
    "check_output_file",
    "output_file",
    "check_output_folder",
    "check_distinct_outputs",
    "EXIT_USAGE",
    "EXIT_INTERRUPTED",
]

EXIT_USAGE = 2
"""Exit code of a bad argument or input."""
EXIT_INTERRUPTED = 130
"""Exit code after Ctrl-C (128 + SIGINT)."""


class OneLineParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line on stderr (and exit 2)."""

    def error(self, message: str) -> NoReturn:
        print(f"{self.prog}: error: {message} (see --help)", file=sys.stderr)
        sys.exit(EXIT_USAGE)


def field_default(cls: type, name: str) -> Any:
    """The default of the dataclass field ``name`` of ``cls`` (factories called).

    :raises KeyError: no such field, or one without a default.
    """
    for f in fields(cls):
        if f.name == name:
            if f.default is not MISSING:
                return f.default
            if f.default_factory is not MISSING:
                return f.default_factory()
    raise KeyError(f"{cls.__name__} has no field {name!r} with a default")


def check_output_folder(folder: str | Path, what: str) -> None:
    """``folder`` (created if missing) accepts a new file, else ``ValueError`` naming
    ``what`` (e.g. ``"--plots out/"``)."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise ValueError(f"{what}: {folder} exists and is not a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".write-test-"):
            pass
    except OSError as e:
        raise ValueError(f"{what}: cannot write into {folder} ({e.strerror or e})") from None


def check_output_file(path: str | Path, what: str, suffix: str | None = None) -> None:
    """``path`` can be written as a file (its folder is created if missing), else
    ``ValueError`` naming ``what`` (e.g. ``"--json"``).

    :param suffix: the file kind required, e.g. ``".mp4"``.
    """
    path = Path(path)
    if path.is_dir() or str(path).endswith(os.sep):
        raise ValueError(f"{what} {path} is a folder: give a file name")
    if suffix is not None and path.suffix.lower() != suffix:
        raise ValueError(f"{what} {path}: the file is written as {suffix}")
    check_output_folder(path.parent, f"{what} {path}")


def output_file(suffix: str | None = None) -> Callable[[str], str]:
    """An argparse ``type`` for an output file: the path if :func:`check_output_file`
    accepts it, else the parser's one-line error naming the flag."""

    def parse(text: str) -> str:
        try:
            check_output_file(text, "the file", suffix)
        except ValueError as e:
            raise argparse.ArgumentTypeError(str(e)) from None
        return text

    return parse


def check_distinct_outputs(outputs: dict[str, str | Path | None]) -> None:
    """No two outputs (flag -> path; None: not asked for) on the same path, else
    ``ValueError`` naming both flags (one would overwrite the other)."""
    seen: dict[Path, str] = {}
    for what, path in outputs.items():
        if path is None:
            continue
        resolved = Path(path).expanduser().resolve()
        if resolved in seen:
            raise ValueError(
                f"{seen[resolved]} and {what} are the same path {path}: one would overwrite "
                "the other; give each its own"
            )
        seen[resolved] = what
