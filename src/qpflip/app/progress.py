"""Progress of long commands on stderr (no dependency, no global state).

On a terminal: a live bar, redrawn in place. Otherwise (a redirected log, CI): a plain line every
``plain_interval`` seconds and a last line, so a log file gets a few readable lines instead of
carriage-return frames. ``quiet``: nothing. The ETA appears only once there is something to
extrapolate from (some progress and some time), and is smoothed so that it does not jump.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from typing import TextIO

ETA_MIN_FRACTION = 0.02
"""No ETA before this fraction of the work is done ..."""
ETA_MIN_ELAPSED = 1.0
"""... and this much time has passed [s]."""


def _duration(seconds: float) -> str:
    if seconds < 60:
        return f"{seconds:.0f} s"
    minutes, secs = divmod(round(seconds), 60)
    return f"{minutes} min {secs:02d} s" if minutes < 60 else f"{minutes // 60} h {minutes % 60:02d} min"


class ProgressBar:
    """Call with ``(done, total)``; the call with ``done >= total`` (or :meth:`close`) ends it.

    Args:
        label: Shown first on every line.
        stream: Where to write (default ``sys.stderr``).
        live: A redrawn bar (default: when ``stream`` is a terminal) or plain lines.
        quiet: Write nothing.
        interval: Seconds between redraws of the live bar.
        plain_interval: Seconds between plain lines.
        upper_bound: ``total`` is a bound the work may stop short of (a longest simulated time):
            the ETA is shown as "at most".
        clock: The time source (tests pass a fake one).
    """

    def __init__(
        self,
        label: str,
        stream: TextIO | None = None,
        *,
        live: bool | None = None,
        quiet: bool = False,
        interval: float = 0.2,
        plain_interval: float = 5.0,
        width: int = 30,
        upper_bound: bool = False,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        isatty = getattr(self.stream, "isatty", None)
        self.live = bool(isatty and isatty()) if live is None else live
        self.quiet = quiet
        self.interval = interval if self.live else plain_interval
        self.width = width
        self.upper_bound = upper_bound
        self._clock = clock
        self._t0 = clock()
        self._last = self._t0
        self._eta: float | None = None
        self._closed = False
        self._done, self._total = 0, 0

    def eta(self, done: float, total: float, now: float) -> float | None:
        """Seconds left, smoothed; None until :data:`ETA_MIN_FRACTION` and :data:`ETA_MIN_ELAPSED`."""
        elapsed = now - self._t0
        frac = done / total if total > 0 else 1.0
        if frac < ETA_MIN_FRACTION or elapsed < ETA_MIN_ELAPSED or frac >= 1.0:
            return 0.0 if frac >= 1.0 else None
        raw = elapsed * (1.0 - frac) / frac
        if self._eta is None or not math.isfinite(self._eta):
            self._eta = raw
        else:  # count the previous estimate down, then blend in the new one
            self._eta = 0.7 * max(self._eta - (now - self._last), 0.0) + 0.3 * raw
        return self._eta

    def __call__(self, done: int, total: int) -> None:
        if self._closed:
            return
        self._done, self._total = done, total
        now = self._clock()
        finished = done >= total
        if not finished and now - self._last < self.interval:
            return
        eta = self.eta(done, total, now)
        self._last = now
        if finished:
            self._closed = True
        if self.quiet:
            return
        elapsed = now - self._t0
        frac = min(done / total, 1.0) if total > 0 else 1.0
        if finished:
            text = f"{self.label}: finished in {_duration(elapsed)}"
        else:
            left = "eta --" if eta is None else f"eta {'<= ' if self.upper_bound else ''}{_duration(eta)}"
            text = f"{self.label}: {100 * frac:3.0f} % ({done}/{total}), {_duration(elapsed)}, {left}"
        if self.live:
            bar = "#" * int(frac * self.width)
            line = f"{self.label} [{bar:<{self.width}}] " + text.split(": ", 1)[1]
            self.stream.write(f"\r{line:<79}" + ("\n" if finished else ""))
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def close(self) -> None:
        """End the progress: the last line ("finished in ...") if not written yet."""
        if not self._closed:
            total = max(self._total, 1)
            self(total, total)
