"""The virtual Crazyflie's parameter and log tables of contents (TOC version 2).

Type codes and the wire layout are the firmware's (``log.h``, ``param.h``,
``log.c``/``param_logic.c``): a TOC item is ``[cmd, id (uint16 LE), type,
group NUL name NUL]``; the info answer is ``[cmd, count (uint16 LE), crc (uint32 LE),
...]``. The CRC identifies the TOC's content, so cflib's TOC cache can recognise it.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Callable
from dataclasses import dataclass

__all__ = [
    "LOG_TYPES",
    "PARAM_TYPES",
    "LogVariable",
    "Parameter",
    "Toc",
    "PARAM_READ_ONLY",
]

LOG_TYPES: dict[str, tuple[int, str]] = {
    "uint8_t": (1, "<B"),
    "uint16_t": (2, "<H"),
    "uint32_t": (3, "<I"),
    "int8_t": (4, "<b"),
    "int16_t": (5, "<h"),
    "int32_t": (6, "<i"),
    "float": (7, "<f"),
    "FP16": (8, "<e"),
}
"""Log type name -> (firmware type code, struct format)."""

_LOG_FORMAT = {code: fmt for code, fmt in LOG_TYPES.values()}

PARAM_TYPES: dict[str, tuple[int, str]] = {
    "uint8_t": (0x08, "<B"),
    "uint16_t": (0x09, "<H"),
    "uint32_t": (0x0A, "<I"),
    "int8_t": (0x00, "<b"),
    "int16_t": (0x01, "<h"),
    "int32_t": (0x02, "<i"),
    "float": (0x06, "<f"),
}
"""Parameter type name -> (firmware type byte without flags, struct format)."""

PARAM_READ_ONLY = 0x40
"""``PARAM_RONLY``: the flag of a read-only parameter's type byte."""


def log_format(type_code: int) -> str:
    """The struct format of a firmware log type code."""
    try:
        return _LOG_FORMAT[type_code]
    except KeyError:
        raise ValueError(f"unknown log type code {type_code}") from None


@dataclass
class LogVariable:
    """One loggable variable: ``group.name``, its stored type, how to read it now."""

    name: str
    ctype: str
    read: Callable[[], float]

    @property
    def type_code(self) -> int:
        """The firmware's log type code."""
        return LOG_TYPES[self.ctype][0]


@dataclass
class Parameter:
    """One parameter: ``group.name``, type, value; ``on_write`` sees every write;
    ``read`` (if given) is where the value lives (an on-board app's variable, which the
    app may change itself), else ``value``."""

    name: str
    ctype: str
    value: float
    read_only: bool = False
    on_write: Callable[[float], None] | None = None
    read: Callable[[], float] | None = None

    @property
    def type_byte(self) -> int:
        """The TOC type byte (type and the read-only flag)."""
        return PARAM_TYPES[self.ctype][0] | (PARAM_READ_ONLY if self.read_only else 0)

    @property
    def format(self) -> str:
        """struct format of the value."""
        return PARAM_TYPES[self.ctype][1]

    def pack(self) -> bytes:
        """The value as the firmware sends it."""
        now = self.value if self.read is None else self.read()
        value = now if self.ctype == "float" else int(now)
        return struct.pack(self.format, value)

    def unpack(self, data: bytes) -> float:
        """A value from the wire."""
        return struct.unpack(self.format, data[: struct.calcsize(self.format)])[0]


class Toc:
    """An ordered TOC: ids are positions; items are (type byte, ``group.name``)."""

    def __init__(self, items: list[tuple[int, str]]) -> None:
        self.items = items
        self.ids = {name: i for i, (_, name) in enumerate(items)}
        blob = b"".join(bytes([t]) + name.encode() for t, name in items)
        self.crc = zlib.crc32(blob) & 0xFFFFFFFF

    def info_v2(self, command: int, extra: bytes = b"") -> bytes:
        """The TOC info answer: command, count, CRC (+ ``extra``, e.g. block limits)."""
        return struct.pack("<BHI", command, len(self.items), self.crc) + extra

    def item_v2(self, command: int, ident: int) -> bytes:
        """The TOC item answer for ``ident`` (just the command if out of range)."""
        if not 0 <= ident < len(self.items):
            return bytes([command])
        type_byte, name = self.items[ident]
        group, _, variable = name.partition(".")
        return (
            struct.pack("<BHB", command, ident, type_byte)
            + group.encode()
            + b"\0"
            + variable.encode()
            + b"\0"
        )
