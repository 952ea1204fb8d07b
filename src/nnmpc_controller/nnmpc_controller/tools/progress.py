"""One progress bar for every long job (fly, replay, collect, train, report, experiments).

Each tool used to draw its own ``\\r`` line with its own layout. This module is
the one implementation: a single stderr line, redrawn in place, that shows the
fraction done, a free text chosen by the caller, the elapsed time and an
estimate of the time left. Disabled, it writes nothing at all, so callers pass
``enabled=not quiet`` and need no ``if`` of their own. The clock and the stream
can be injected, which makes the arithmetic testable without sleeping.

Example::

    with Progress(total=len(items), enabled=not args.quiet) as bar:
        for i, item in enumerate(items):
            work(item)
            bar.update(i + 1, f"item {item}")
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from types import TracebackType
from typing import TextIO

from quad_common.errors import ConfigError

__all__ = ["Progress", "format_duration"]


def format_duration(seconds: float) -> str:
    """``m:ss`` below an hour, ``h:mm:ss`` above (whole seconds, rounded down)."""
    total = max(0, int(seconds))
    hours, rest = divmod(total, 3600)
    minutes, secs = divmod(rest, 60)
    if hours:
        return f"{hours}:{minutes:02d}:{secs:02d}"
    return f"{minutes}:{secs:02d}"


class Progress:
    """A ``\\r``-redrawn progress line on stderr: ``[####....]  40% TEXT  0:12 elapsed, ETA 0:18``.

    ``total`` is in the caller's unit (messages, flights, simulated seconds);
    :meth:`update` sets the amount done so far and :meth:`advance` adds to it.
    Redraws closer than ``min_interval_s`` apart are skipped, except the one
    that reaches ``total``. :meth:`close` ends the line (once; only if anything
    was drawn). Used as a context manager, it closes on exit.
    """

    def __init__(
        self,
        total: float,
        *,
        enabled: bool = True,
        width: int = 30,
        min_interval_s: float = 0.0,
        stream: TextIO | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not total > 0:
            raise ConfigError(f"Progress total {total!r}: must be > 0")
        self.total = float(total)
        self.enabled = enabled
        self.width = width
        self.min_interval_s = min_interval_s
        self.done = 0.0
        self.text = ""
        self._stream = stream
        self._clock = clock
        self._start = clock()
        self._last_draw: float | None = None
        self._last_len = 0
        self._closed = False

    @property
    def fraction(self) -> float:
        """Share of ``total`` done, clipped to [0, 1]."""
        return min(1.0, max(0.0, self.done / self.total))

    @property
    def elapsed_s(self) -> float:
        """Seconds since the bar was made."""
        return self._clock() - self._start

    @property
    def eta_s(self) -> float | None:
        """Seconds left at the average rate so far; None before any progress."""
        return self._eta(self.elapsed_s)

    def _eta(self, elapsed: float) -> float | None:
        fraction = self.fraction
        if fraction <= 0.0:
            return None
        return elapsed * (1.0 - fraction) / fraction

    def line(self) -> str:
        """The bar's text as it would be drawn now (without ``\\r``)."""
        return self._line(self.elapsed_s)

    def _line(self, elapsed: float) -> str:
        filled = int(self.width * self.fraction)
        eta = self._eta(elapsed)
        eta_text = "--:--" if eta is None else format_duration(eta)
        text = f" {self.text}" if self.text else ""
        return (
            f"[{'#' * filled}{'.' * (self.width - filled)}] {100.0 * self.fraction:3.0f}%{text}"
            f"  {format_duration(elapsed)} elapsed, ETA {eta_text}"
        )

    def update(self, done: float, text: str | None = None) -> None:
        """Set the amount done (and, if given, the free text); redraw."""
        self.done = float(done)
        if text is not None:
            self.text = text
        self._draw()

    def advance(self, step: float = 1.0, text: str | None = None) -> None:
        """Add ``step`` to the amount done; redraw."""
        self.update(self.done + step, text)

    def close(self) -> None:
        """End the line so that the next output starts on its own line."""
        if self._closed:
            return
        self._closed = True
        if self.enabled and self._last_draw is not None:
            out = self._out()
            out.write("\n")
            out.flush()

    def __enter__(self) -> Progress:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def _out(self) -> TextIO:
        return self._stream if self._stream is not None else sys.stderr

    def _draw(self) -> None:
        if not self.enabled or self._closed:
            return
        now = self._clock()
        finished = self.fraction >= 1.0
        if self._last_draw is not None and not finished and now - self._last_draw < self.min_interval_s:
            return
        self._last_draw = now
        text = self._line(now - self._start)
        # Pad over the tail of a longer previous line, which \r alone would leave standing.
        padded = text + " " * max(0, self._last_len - len(text))
        self._last_len = len(text)
        out = self._out()
        out.write("\r" + padded)
        out.flush()
