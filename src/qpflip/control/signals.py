"""Small time-domain detectors used by the stage machine (sec. III-C transitions).

- :class:`HoldTimer`: a condition held without a break for some time (press settled, mu = 0);
- :class:`Ema`: first-order low-pass of an irregularly sampled signal (|mu| in Up);
- :class:`LocalMinimum`: a confirmed local minimum of a filtered signal (the end of Up).
"""

from __future__ import annotations

import math


class HoldTimer:
    """True once a condition has held without a break for ``hold`` seconds."""

    __slots__ = ("_since", "hold")

    def __init__(self, hold: float) -> None:
        self.hold = hold
        self._since: float | None = None

    def reset(self) -> None:
        """Forget when the condition started holding."""
        self._since = None

    def update(self, t: float, condition: bool) -> bool:
        """Feed the condition at time t; True once it has held for ``hold`` seconds."""
        if not condition:
            self._since = None
            return False
        if self._since is None:
            self._since = t
        return t - self._since >= self.hold


class Ema:
    """First-order low-pass ``y += dt/(tau + dt) (x - y)``; the first sample initialises it."""

    __slots__ = ("_t", "tau", "value")

    def __init__(self, tau: float) -> None:
        self.tau = tau
        self.value = math.nan
        self._t = math.nan

    def update(self, t: float, x: float) -> float:
        """Filter sample x taken at time t and return the filtered value."""
        if math.isnan(self.value):
            self.value = x
        else:
            dt = t - self._t
            self.value += dt / (self.tau + dt) * (x - self.value)
        self._t = t
        return self.value


class LocalMinimum:
    """Confirms a local minimum: a fall of ``margin`` from the running maximum, then a rise of
    ``margin`` above the running minimum held for ``window`` seconds."""

    __slots__ = ("_descended", "_rise", "margin", "peak", "trough")

    def __init__(self, margin: float, window: float) -> None:
        self.margin = margin
        self.peak = -math.inf
        self.trough = math.inf
        self._descended = False
        self._rise = HoldTimer(window)

    def update(self, t: float, y: float) -> bool:
        """Feed sample y at time t; True once the minimum is confirmed."""
        if not self._descended:
            self.peak = max(self.peak, y)
            if y <= self.peak - self.margin:
                self._descended, self.trough = True, y
            return False
        self.trough = min(self.trough, y)
        return self._rise.update(t, y >= self.trough + self.margin)
