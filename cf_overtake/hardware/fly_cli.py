"""``scripts/fly.py``'s command line, derived from :class:`FlyArgs`: one flag per field,
its help the field's ``:param`` text, its default the field's (never restated), how it
is spelt and parsed the field's metadata (``fly_args._option``)."""

from __future__ import annotations

import argparse
import re
import sys
import typing
from collections.abc import Callable, Sequence
from dataclasses import fields
from typing import Any

from cf_overtake.cli import OneLineParser, field_default
from cf_overtake.hardware.fly_args import FlyArgs, parse_pair

__all__ = ["param_docs", "build_parser", "parse_args"]

SIM_GROUP = "simulated drone, radio and faults (with --sim)"

_PARAM = re.compile(r"^\s*:param (\w+):\s*(.*)$")


def param_docs(cls: type) -> dict[str, str]:
    """The ``:param name: text`` entries of ``cls``'s docstring, each on one line."""
    docs: dict[str, str] = {}
    name = None
    for line in (cls.__doc__ or "").splitlines():
        match = _PARAM.match(line)
        if match:
            name = match[1]
            docs[name] = match[2]
        elif name is not None and line.strip() and line.startswith(" " * 8):
            docs[name] += " " + line.strip()
        else:
            name = None
    return docs


def _one_line(parse: Callable[[str], Any]) -> Callable[[str], Any]:
    """argparse shows a type's ValueError as 'invalid value': keep our message."""

    def wrapped(text: str) -> Any:
        try:
            return parse(text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    wrapped.__name__ = parse.__name__
    return wrapped


def _scalar_type(hint: Any) -> Any:
    """``float | None`` -> float; ``int`` -> int; ``str`` -> str."""
    kinds = [kind for kind in typing.get_args(hint) if kind is not type(None)]
    return kinds[0] if kinds else hint


def build_parser(description: str | None = None) -> argparse.ArgumentParser:
    """The parser: a ``bool`` field is a switch (``--no-X`` if it defaults to True), any
    other takes a value; the ``sim`` ones are listed in their own group."""
    parser = OneLineParser(description=description)
    sim = parser.add_argument_group(SIM_GROUP)
    docs = param_docs(FlyArgs)
    hints = typing.get_type_hints(FlyArgs)
    for f in fields(FlyArgs):
        cli = f.metadata.get("cli", {})
        default = field_default(FlyArgs, f.name)
        flag = cli.get("flag") or "--" + f.name.replace("_", "-")
        text = docs[f.name].rstrip(".")
        if cli.get("listed"):
            text += ": " + ", ".join(cli["listed"])
        kw: dict[str, Any] = {"dest": f.name}
        if hints[f.name] is bool:
            if default:
                flag = "--no-" + flag.removeprefix("--")
                text = "do not " + text[0].lower() + text[1:]
            kw.update(action="store_false" if default else "store_true")
        else:
            parse = cli.get("parse")
            kw.update(
                type=_one_line(parse) if parse else _scalar_type(hints[f.name]),
                default=None if cli.get("repeat") else default,
                choices=cli.get("choices"),
                metavar=None if cli.get("choices") else cli.get("metavar") or _metavar(flag),
                action="append" if cli.get("repeat") else "store",
            )
            if default not in (None, ()):
                text += f" (default: {_shown(default)})"
        kw["help"] = text.replace("%", "%%")
        (sim if cli.get("sim") else parser).add_argument(flag, **kw)
    return parser


def _metavar(flag: str) -> str:
    return flag.removeprefix("--").upper().replace("-", "_")


def _shown(value: Any) -> str:
    return ",".join(map(str, value)) if isinstance(value, tuple) else str(value)


def _join_negative_pairs(argv: Sequence[str]) -> list[str]:
    """``["--sim-offset", "-1.0,0.5"]`` -> ``["--sim-offset=-1.0,0.5"]`` for the options
    that take an ``X,Y`` pair: argparse reads a value starting with ``-`` as an option."""
    pairs = set()
    for f in fields(FlyArgs):
        cli = f.metadata.get("cli", {})
        if cli.get("parse") is parse_pair:
            pairs.add(cli.get("flag") or "--" + f.name.replace("_", "-"))
    out: list[str] = []
    it = iter(argv)
    for token in it:
        if token in pairs:
            value = next(it, None)
            if value is not None and re.match(r"-[\d.]", value):
                out.append(f"{token}={value}")
                continue
            out.append(token)
            if value is not None:
                out.append(value)
            continue
        out.append(token)
    return out


def parse_args(argv: Sequence[str] | None = None, description: str | None = None) -> FlyArgs:
    """Command line -> :class:`FlyArgs` (see its docstring for every field)."""
    argv = sys.argv[1:] if argv is None else argv
    values = vars(build_parser(description).parse_args(_join_negative_pairs(argv)))
    for f in fields(FlyArgs):
        if f.metadata.get("cli", {}).get("repeat"):  # appended: a list, or None if absent
            given = values[f.name]
            values[f.name] = field_default(FlyArgs, f.name) if given is None else tuple(given)
    return FlyArgs(**values)
