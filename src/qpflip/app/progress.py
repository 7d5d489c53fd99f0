"""A one-line progress bar on stderr for long commands (no dependency, no global state)."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class ProgressBar:
    """Call with ``(done, total)``; redraws at most every ``interval`` seconds, then a final line."""

    def __init__(
        self, label: str, stream: TextIO | None = None, interval: float = 0.2, width: int = 30
    ) -> None:
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.interval = interval
        self.width = width
        self._t0 = time.monotonic()
        self._last = -1.0

    def __call__(self, done: int, total: int) -> None:
        now = time.monotonic()
        if done < total and now - self._last < self.interval:
            return
        self._last = now
        frac = done / total if total else 1.0
        bar = "#" * int(frac * self.width)
        elapsed = now - self._t0
        eta = elapsed / frac - elapsed if frac > 0 else float("nan")
        end = "\n" if done >= total else "\r"
        self.stream.write(
            f"{self.label} [{bar:<{self.width}}] {done}/{total} {elapsed:5.1f}s eta {eta:5.1f}s{end}"
        )
        self.stream.flush()
