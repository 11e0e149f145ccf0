"""Progress bars that stay readable in a log.

On a terminal a bar redraws itself in place (tqdm). Off one (a headless run's log file, a batch
job's output, CI) the same bar writes a plain ASCII line at most every :data:`LOG_INTERVAL`
seconds, and one when it ends, each ending in a newline: the log keeps a readable history of
the run instead of one line of carriage returns that only a terminal can replay.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from typing import Any, TextIO

from tqdm import tqdm

LOG_INTERVAL = 30.0  # seconds between a bar's lines off a terminal
# such a line: the counts, times and the caller's figures, without the bar's picture
LOG_FORMAT = ("{desc}: {percentage:3.0f}% {n_fmt}/{total_fmt} "
              "[{elapsed}<{remaining}, {rate_fmt}{postfix}]")


class _Lines:
    """The stream a bar writes to off a terminal. tqdm redraws with ``\\r`` and the bar, as
    often as it updates or its caller sets a postfix; this keeps the latest redraw and writes
    it as a line once ``interval`` seconds have passed since the last line, or when the bar
    ends (tqdm's closing newline). Blank redraws and repeats are dropped."""

    def __init__(self, stream: TextIO, interval: float,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self._stream, self._interval, self._clock = stream, interval, clock
        self._pending = ""
        self._last = ""
        self._last_time = -math.inf

    def write(self, text: str) -> None:
        if text == "\n":  # the bar ends: its last state, whenever the line before was
            self._emit()
            return
        for part in text.replace("\r", "\n").split("\n"):
            line = part.rstrip()
            if line:
                self._pending = line
        if self._pending and self._clock() - self._last_time >= self._interval:
            self._emit()

    def flush(self) -> None:
        self._stream.flush()

    def _emit(self) -> None:
        if self._pending and self._pending != self._last:
            self._stream.write(self._pending + "\n")
            self._stream.flush()
            self._last, self._last_time = self._pending, self._clock()
        self._pending = ""


def _is_terminal(stream: Any) -> bool:
    isatty = getattr(stream, "isatty", None)
    return bool(isatty and isatty())


def progress(*args: Any, stream: TextIO | None = None, interval: float = LOG_INTERVAL,
             **kwargs: Any) -> tqdm:
    """A tqdm bar on ``stream`` (stderr by default) with tqdm's arguments: as given on a
    terminal; off one, an ASCII line (:data:`LOG_FORMAT`) at most every ``interval`` seconds
    and one when the bar ends (a bar that clears itself on a terminal,
    ``leave=False``, leaves its last line in a log)."""
    stream = sys.stderr if stream is None else stream
    if kwargs.get("disable") or _is_terminal(stream):
        return tqdm(*args, file=stream, **kwargs)
    kwargs.update(file=_Lines(stream, interval), ascii=True, dynamic_ncols=False,
                  bar_format=LOG_FORMAT, leave=True)
    return tqdm(*args, **kwargs)
