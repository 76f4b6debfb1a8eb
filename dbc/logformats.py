"""CAN log formats as python-can has them: which suffix is which, what each can carry.

Shared by ``drive-emulator bench --record``, ``drive-emulator review`` and
``drive-ecu replay`` (both nodes share only ``dbc/``), so that the three say
the same about a format and refuse the same files with the same line.

python-can chooses a reader (``can.LogReader``) or a writer (``can.Logger``)
from the file's suffix. Which formats it has: ``can.io.player.MESSAGE_READERS``
and ``can.io.logger.MESSAGE_WRITERS``. The limits the bench has to know:

* ``.txt`` (``can.Printer``) is written, never read: a printout for people.
* ``.mf4`` needs the optional ``asammdf`` package (``pip install .[mf4]``).
* ``.blf``, ``.db`` and ``.mf4`` cannot be written gzipped (``.blf`` and
  ``.db`` are refused by ``can.Logger``; the MF4 writer seeks backwards,
  which a gzip stream cannot); a gzipped ``.blf`` or ``.mf4`` made by gzip
  afterwards is read, a ``.db`` (an SQLite file, opened by name) is not.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
from pathlib import Path

__all__ = ["defer_asammdf", "MF4_MISSING", "WRITE_ONLY", "NO_GZIP", "NO_GZIP_READ", "LOSES", "log_format", "asammdf_missing",
           "readable_problem", "writable_problem"]

#: the one line printed when an ``.mf4`` file is asked for and asammdf is not installed
MF4_MISSING = ("MF4 files need the asammdf package: pip install 'drive-hil-bench[mf4]' "
               "(or pip install asammdf)")

#: formats python-can writes but cannot read back
WRITE_ONLY = {".txt": "python-can writes .txt (a printout) but cannot read it back"}

#: formats python-can cannot write or read through gzip
NO_GZIP = (".blf", ".db", ".mf4")

#: frame kinds a format loses as python-can 4.6 writes it: frames not written
#: at all, or written without their CAN FD flag (checked by the tests)
LOSES = {
    ".trc": {"remote": "remote frames not written (python-can's TRC writer has none)",
             "fd": "CAN FD frames not written (python-can's TRC writer has none)"},
    ".csv": {"fd": "CAN FD frames written without their FD flag (read back as classic frames)"},
    ".db": {"fd": "CAN FD frames written without their FD flag (read back as classic frames)"},
}

#: formats python-can cannot read through gzip
NO_GZIP_READ = (".db",)


def log_format(path: str | Path) -> tuple[str, bool]:
    """The format suffix of *path* (lower case, ``.gz`` taken off) and whether it is gzipped.

    ``bench.log.gz`` gives ``(".log", True)``, ``x.ASC`` ``(".asc", False)``,
    a name without a suffix ``("", False)``.
    """
    suffixes = [s.lower() for s in Path(path).suffixes]
    gz = bool(suffixes) and suffixes[-1] == ".gz"
    if gz:
        suffixes = suffixes[:-1]
    return (suffixes[-1] if suffixes else ""), gz


#: whether :func:`defer_asammdf` has kept asammdf out of python-can's import
_deferred = False


def defer_asammdf() -> None:
    """Keep ``import can`` from importing asammdf until an ``.mf4`` file is met.

    python-can's ``can.io.mf4`` imports asammdf when ``can`` is imported,
    and asammdf brings pandas: about 1.2 s of every command's start-up
    (``import can`` 0.2 s without it, 1.4 s with it, on the bench machine),
    paid even when no MF4 file is involved. The command-line entry points
    call this first: asammdf is marked as not importable, and
    :func:`asammdf_missing` (which every ``.mf4`` path passes through)
    undoes that and re-runs ``can.io.mf4`` with asammdf present. Reloading
    keeps the module's namespace, so the MF4 classes python-can's format
    tables already hold see asammdf too.
    """
    global _deferred
    if "can" in sys.modules or "asammdf" in sys.modules:
        return  # too late to matter, or asammdf already in (or hidden by a test)
    if importlib.util.find_spec("asammdf") is None:
        return  # not installed: nothing to defer
    sys.modules["asammdf"] = None
    _deferred = True


def _undefer() -> None:
    global _deferred
    if not _deferred:
        return
    _deferred = False
    if "asammdf" in sys.modules and sys.modules["asammdf"] is None:
        del sys.modules["asammdf"]
    try:
        import asammdf  # noqa: F401
    except ImportError:
        return
    mf4 = sys.modules.get("can.io.mf4")
    if mf4 is not None:
        importlib.reload(mf4)


def asammdf_missing() -> bool:
    """Whether asammdf cannot be imported (python-can's MF4 reader and writer need it).

    An import, not a look-up of the module's spec: a module set to ``None``
    in ``sys.modules`` (how the tests hide it) must count as missing. Undoes
    :func:`defer_asammdf` first.
    """
    _undefer()
    try:
        import asammdf  # noqa: F401
    except ImportError:
        return True
    return False


def _known(table: dict) -> str:
    return ", ".join(sorted(table))


def readable_problem(path: str | Path) -> str | None:
    """Why python-can cannot read the log *path* by its suffix, in one line; else None.

    The file itself is not opened: a damaged file is the reader's to report.
    """
    from can.io.player import MESSAGE_READERS

    name = Path(path).name
    suffix, gz = log_format(path)
    if suffix in WRITE_ONLY:
        return f"{name}: {WRITE_ONLY[suffix]}; record to .log, .asc, .blf, .trc, .csv, .db or .mf4"
    if suffix not in MESSAGE_READERS:
        shown = "".join(Path(path).suffixes) or "(no suffix)"
        return (f"{name}: unknown log format {shown} "
                f"(python-can reads {_known(MESSAGE_READERS)}, optionally .gz)")
    if gz and suffix in NO_GZIP_READ:
        return f"{name}: python-can reads no gzipped {suffix} files; gunzip it first"
    if suffix == ".mf4" and asammdf_missing():
        return f"{name}: {MF4_MISSING}"
    return None


def writable_problem(path: str | Path) -> str | None:
    """Why python-can cannot write a log *path* by its suffix, in one line; else None."""
    from can.io.logger import MESSAGE_WRITERS

    suffix, gz = log_format(path)
    shown = "".join(Path(path).suffixes[-2:] if gz else Path(path).suffixes[-1:]) or "(no suffix)"
    if suffix not in MESSAGE_WRITERS:
        return f"python-can writes no {shown.lower()} files (it writes {_known(MESSAGE_WRITERS)}, optionally .gz)"
    if gz and suffix in NO_GZIP:
        return f"python-can cannot gzip {suffix} files; record to {suffix} and compress it afterwards"
    if suffix == ".mf4" and asammdf_missing():
        return MF4_MISSING + ", or record to .blf, .asc or .log"
    return None
