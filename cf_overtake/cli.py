"""What the command-line scripts share: one-line argument errors, defaults read from
the dataclass fields they fill (so a default is written once)."""

from __future__ import annotations

import argparse
import sys
from dataclasses import MISSING, fields
from typing import Any, NoReturn

__all__ = ["OneLineParser", "field_default", "EXIT_USAGE", "EXIT_INTERRUPTED"]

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
