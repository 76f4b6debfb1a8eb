"""Exceptions of the ``dbc`` package: one root, each subclass also a builtin.

The receive path never raises these for a bad frame (it returns a
:class:`dbc.FrameStatus` instead); they signal misuse by the caller or a
database that cannot be used.
"""

from __future__ import annotations


class DbcError(Exception):
    """Root of every error raised by the ``dbc`` package."""


class EncodeError(DbcError, ValueError):
    """A frame cannot be packed (unknown signal name, NaN value, bad counter)."""


class DecodeError(DbcError, ValueError):
    """A frame cannot be decoded (unknown identifier, wrong length, junk)."""


class UnknownMessageError(DbcError, KeyError):
    """A message name that the database does not define."""

    def __str__(self) -> str:
        # KeyError quotes its argument; this message is a sentence.
        return str(self.args[0]) if self.args else ""


class BusSpecError(DbcError, OSError):
    """A bus spec that cannot be parsed or opened; the message is one line."""


class VcanError(DbcError, OSError):
    """A virtual SocketCAN interface cannot be created or removed; one line."""
