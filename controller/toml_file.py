"""Reading a TOML input file (preset, replay mapping) into a dict, or one line saying why not.

TOML is UTF-8 by definition; a file in another encoding, a binary file, or a
document nested deeper than Python's recursion limit (tomllib parses arrays
and inline tables recursively) is refused here with one line naming the file,
so that each loader raises only its own error type.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any


def read_toml(path: Path) -> dict[str, Any]:
    """The parsed document of *path*.

    Raises
    ------
    ValueError
        One line, starting with the file's name: unreadable, not UTF-8 text,
        TOML syntax, nested too deeply.
    """
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ValueError(f"{path.name}: cannot read: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        hint = " (UTF-16? save it as UTF-8)" if raw[:2] in (b"\xff\xfe", b"\xfe\xff") else ""
        raise ValueError(f"{path.name}: not UTF-8 text: byte 0x{raw[exc.start]:02x} at offset "
                         f"{exc.start}{hint}") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path.name}: TOML syntax: {exc}") from None
    except RecursionError:
        raise ValueError(f"{path.name}: arrays or tables nested too deeply to read") from None


__all__ = ["read_toml"]
