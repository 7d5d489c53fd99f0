"""Configuration, counters, errors and the clock mapping of the XELA client (``xela.py``)."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from qpflip.errors import ConfigError

Clock = Callable[[], float]
DEFAULT_URL = "ws://127.0.0.1:5000"


class OffsetClock:
    """``base() + offset``: host time mapped onto another clock, such as the UR controller's."""

    def __init__(self, base: Clock = time.monotonic, offset: float = 0.0) -> None:
        self._base, self.offset = base, offset

    def sync(self, remote_t: float) -> float:
        """Make now read ``remote_t`` (e.g. ``obs.t`` just read); return the new offset [s]."""
        self.offset = remote_t - self._base()
        return self.offset

    def __call__(self) -> float:
        return self._base() + self.offset


@dataclass(frozen=True, slots=True)
class XelaConfig:
    """Timing of :class:`XelaClient` (the address and connect timeout are its arguments).

    Attributes:
        recv_timeout: Longest wait in one receive [s]: how soon the thread sees close().
        silence_reconnect: Reconnect after this long without any message [s]; None: never.
        backoff_min: First wait before a reconnect attempt [s]; doubles up to ``backoff_max``.
        backoff_max: Longest wait between reconnect attempts [s].
        first_frame_timeout: The constructor waits this long for a first frame [s]; None: no wait.
        close_timeout: Longest wait for the server's answer to a websocket close [s].
        rate_window: Window of :meth:`XelaClient.rate` [s].
    """

    recv_timeout: float = 0.1
    silence_reconnect: float | None = 1.0
    backoff_min: float = 0.05
    backoff_max: float = 2.0
    first_frame_timeout: float | None = 1.0
    close_timeout: float = 0.3
    rate_window: float = 1.0

    def __post_init__(self) -> None:
        for name in (
            "recv_timeout",
            "backoff_min",
            "backoff_max",
            "close_timeout",
            "rate_window",
            "silence_reconnect",
            "first_frame_timeout",
        ):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v > 0):
                raise ConfigError(f"XelaConfig.{name} must be > 0 s, got {v}")
        if self.backoff_max < self.backoff_min:
            raise ConfigError("XelaConfig.backoff_max must be >= backoff_min")


@dataclass(frozen=True, slots=True)
class XelaStats:
    """Counters since the client started.

    Attributes:
        connected: A connection is open now.
        received: Websocket messages received (welcome messages included).
        frames: Frames made (messages accepted).
        rejected: Messages received but not used; ``rejects`` breaks them down by reason
            ("json", "sensor", "taxels", "values", "order", "binary").
        dropped: Gaps in the server's message counter: messages lost in transit, or so
            malformed that their counter could not be read (bad JSON, binary).
        reconnects: Connections opened after the first one.
        last_error: The latest connection problem or rejected message, or None.
        model: The sensor model the server reports, or None.
    """

    connected: bool
    received: int
    frames: int
    rejected: int
    dropped: int
    reconnects: int
    last_error: str | None
    model: str | None
    rejects: dict[str, int] = field(default_factory=dict)
