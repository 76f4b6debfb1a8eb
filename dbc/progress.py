"""Progress of long work on stderr, shared by both nodes' commands.

A command makes one :class:`Progress` per piece of long work (a μ sweep, the
frames of a log) and passes it, or its :meth:`Progress.update`, to the loop as
a plain callback ``progress(done, total)``: the numerical cores take that
callback and never import this module.

On a terminal the progress is a tqdm bar on stderr (it redraws one line in
place). When stderr is not a terminal (CI logs, pipes, a file) a bar's
carriage returns would fill the log with thousands of half lines, so it is
plain lines instead, one at most every :data:`PLAIN_EVERY` seconds and one at
the end::

    analyze: 40/120 frequencies (33 %), 12 s

Nothing is ever written to stdout: the commands print their results there
and scripts and tests parse it. tqdm is imported only when a bar is drawn,
so that importing a command's module stays light.

With ``delay`` (s) nothing at all is shown for work that ends before it (a
short log's replay stays as quiet as before); ``enabled=False`` (a command's
``--quiet``) shows nothing.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Callable, TextIO

__all__ = ["PLAIN_EVERY", "Progress", "ProgressCallback", "Stages", "line_count"]

#: seconds between two plain lines (stderr not a terminal)
PLAIN_EVERY = 5.0

#: the callback the numerical loops take: (items done, items in all)
ProgressCallback = Callable[[int, int], None]


def _is_terminal(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # no isatty, or a closed stream
        return False


class Progress:
    """Progress of one piece of work: a tqdm bar on a terminal, plain lines otherwise.

    Parameters
    ----------
    label : str
        What is being done, first on every line (``"analyze: K1 μ RS"``).
    total : int, optional
        Items in all; None when not known in advance (a log read as it
        streams): then the count and the rate are shown without a percentage.
    unit : str
        The items' name, plural (``"frequencies"``, ``"frames"``).
    stream : file, optional
        Where to write (default: ``sys.stderr`` as it is when this is made).
    enabled : bool
        False: show nothing (``--quiet``).
    delay : float
        Seconds (wall clock) before anything is shown; work that is finished
        by then shows nothing.
    every : float
        Seconds between two plain lines.
    clock : callable
        Seconds, monotonic (a test passes its own).

    Notes
    -----
    Use as a context manager, or call :meth:`close` at the end: the last
    plain line (with the final count) is written there.
    """

    def __init__(self, label: str, total: int | None = None, unit: str = "items", *,
                 stream: TextIO | None = None, enabled: bool = True, delay: float = 0.0,
                 every: float = PLAIN_EVERY, clock: Callable[[], float] = time.monotonic) -> None:
        self.label = label
        self.total = total
        self.unit = unit
        self.stream = sys.stderr if stream is None else stream
        self.enabled = enabled
        self.delay = delay
        self.every = every
        self.clock = clock
        self.done = 0
        self.terminal = enabled and _is_terminal(self.stream)
        self._t0 = clock()
        self._last_line: float | None = None  # when the last plain line was written
        self._last_done: int | None = None  # and the count it showed
        self._bar = None
        self._closed = False

    # --- the callback ---------------------------------------------------------------

    def update(self, done: int, total: int | None = None) -> None:
        """*done* items of *total* (or of the total given before); absolute, not an increment."""
        if total is not None:
            self.total = int(total)
        self.done = int(done)
        if not self.enabled or self._closed:
            return
        if self.terminal:
            self._draw_bar()
            return
        now = self.clock()
        if now - self._t0 < self.delay:
            return
        if self._last_line is None or now - self._last_line >= self.every:
            self._line(now)

    __call__ = update

    def advance(self, n: int = 1) -> None:
        """*n* more items done."""
        self.update(self.done + n)

    def write(self, line: str, file: TextIO | None = None) -> None:
        """Print *line* to *file* (default stdout) without breaking the bar drawn on the terminal."""
        file = sys.stdout if file is None else file
        if self._bar is not None and not self._closed:
            self._bar.write(line, file=file)  # clears the bar, prints, redraws it
        else:
            print(line, file=file, flush=True)

    def close(self) -> None:
        """End: the bar is closed, the final plain line written (if anything was shown)."""
        if self._closed:
            return
        self._closed = True
        if not self.enabled:
            return
        if self._bar is not None:
            self._sync_bar()
            self._bar.close()
            return
        if self.terminal:
            return  # ended before the bar's delay: nothing was shown
        now = self.clock()
        if self._last_done == self.done and self._last_line is not None:
            return  # the last line already has the final count
        if self._last_line is not None or now - self._t0 >= self.delay:
            self._line(now)

    def __enter__(self) -> "Progress":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # --- the two displays -------------------------------------------------------------

    def _line(self, now: float) -> None:
        self._last_line, self._last_done = now, self.done
        if self.total:
            count = f"{self.done}/{self.total} {self.unit} ({100.0 * self.done / self.total:.0f} %)"
        else:
            count = f"{self.done} {self.unit}"
        print(f"{self.label}: {count}, {now - self._t0:.0f} s", file=self.stream, flush=True)

    def _draw_bar(self) -> None:
        if self._bar is None:
            from tqdm import tqdm  # here: only a terminal needs it

            # tqdm's own delay: a bar appears only if the work outlasts it
            self._bar = tqdm(total=self.total, desc=self.label, unit=f" {self.unit}",
                             file=self.stream, delay=self.delay, leave=True,
                             dynamic_ncols=True)
        self._sync_bar()

    def _sync_bar(self) -> None:
        bar = self._bar
        if self.total is not None and bar.total != self.total:
            bar.total = self.total
            bar.refresh()
        if self.done != bar.n:
            bar.update(self.done - bar.n)


class Stages:
    """Labelled progress ``stages(label, done, total)``: one :class:`Progress` per label, in turn.

    For work made of several counted loops one after the other (the μ sweeps
    of an analysis): a new label closes the previous one's display and opens
    its own. The orchestrating code takes this as a plain callable and does
    not import this module.

    Parameters
    ----------
    prefix : str
        Put before each label (the command: ``"drive-ecu analyze"``).
    unit : str
        The items' name, plural.
    **options
        Passed to each :class:`Progress` (``enabled``, ``stream``, ``delay``, ...).
    """

    def __init__(self, prefix: str, unit: str = "items", **options) -> None:
        self.prefix = prefix
        self.unit = unit
        self.options = options
        self.current: Progress | None = None
        self._label: str | None = None

    def __call__(self, label: str, done: int, total: int) -> None:
        if label != self._label:
            self.close()
            self._label = label
            self.current = Progress(f"{self.prefix}: {label}" if self.prefix else label,
                                    total, self.unit, **self.options)
        self.current.update(done, total)

    def write(self, line: str, file: TextIO | None = None) -> None:
        """Print *line* (default stdout) under the current label's bar, if any."""
        if self.current is not None:
            self.current.write(line, file)
        else:
            print(line, file=sys.stdout if file is None else file, flush=True)

    def close(self) -> None:
        """Close the display of the current label."""
        if self.current is not None:
            self.current.close()
        self.current, self._label = None, None

    def __enter__(self) -> "Stages":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def line_count(path: Path) -> int | None:
    """Newlines of a plain text log (a candump ``.log`` has one frame a line), or None.

    The total a progress display shows for reading such a log; counting
    newlines is a small fraction of decoding them. None when the file cannot
    be read or is empty.
    """
    n = 0
    try:
        with open(path, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                n += block.count(b"\n")
    except OSError:
        return None
    return n or None
