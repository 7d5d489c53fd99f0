"""Client of the XELA uSkin server (xela_server 1.7.x, ``pip install qpflip[hardware]``).

A background thread holds a websocket-client connection, turns each message into a
:class:`~qpflip.control.tactile.TactileFrame` and keeps the latest one. ``XelaClient.latest`` is a
``TactileSource`` for :class:`~qpflip.backends.ur.backend.URBackend`.

Time base. A frame's ``t`` is ``clock()`` read on arrival, on the host; the server's own
``time`` (its wall clock) is never used. ``clock`` defaults to ``time.monotonic``. The
controller compares ``frame.t`` with the joint state's time (the UR controller's clock), so
pass an :class:`OffsetClock` synced to the robot: ``clock.sync(obs.t)`` after the first read.

Faults. Unreachable, refused or not a websocket server: :class:`XelaConnectionError` from the
constructor, within ``timeout``. Connected but no usable frame: :class:`XelaNoDataError`.
Later a malformed message (bad JSON, no such sensor, not 16 taxels, bad hex) is counted in
:meth:`XelaClient.stats` and dropped; a lost connection or a silent server is retried with
bounded exponential back-off. Meanwhile ``latest()`` keeps the last good frame: its age shows
the stream is stale (the safety guard trips on it).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import Counter, deque
from typing import Any
from urllib.parse import urlsplit

from qpflip.backends.xela.config import DEFAULT_URL, Clock, OffsetClock, XelaConfig, XelaStats
from qpflip.backends.xela.protocol import parse_message
from qpflip.errors import ConfigError, QpflipError, XelaConnectionError, XelaMessageError, XelaNoDataError
from qpflip.tactile_frame import TactileFrame

try:
    import websocket
except ImportError:  # the [hardware] extra is not installed
    websocket = None  # type: ignore[assignment]

log = logging.getLogger(__name__)

__all__ = [
    "DEFAULT_URL",
    "OffsetClock",
    "XelaClient",
    "XelaConfig",
    "XelaConnectionError",
    "XelaNoDataError",
    "XelaStats",
]


class XelaClient:
    """The latest frame of one XELA sensor, received in a background thread.

    Use it as a context manager, or call :meth:`close`.
    """

    def __init__(
        self,
        url: str = DEFAULT_URL,
        sensor: str | int = "1",
        timeout: float = 2.0,
        *,
        clock: Clock = time.monotonic,
        config: XelaConfig = XelaConfig(),
    ) -> None:
        """Connect, start the receiver thread and (by default) wait for a first frame.

        Args:
            url: ``ws://HOST:PORT`` of the XELA server (port 5000 by default on its side).
            sensor: The sensor number in xServ.ini ("1" for the first).
            timeout: Bound of each connection attempt (TCP and websocket handshake) [s].
            clock: Time base of the frames' ``t`` (see the module docstring); thread-safe.
            config: Receive, reconnect and rate timing.

        Raises:
            XelaConnectionError: no connection within ``timeout``.
            XelaNoDataError: no usable frame within ``config.first_frame_timeout``.
            ConfigError: a bad URL or timeout, or websocket-client is not installed.
        """
        if websocket is None:
            raise ConfigError("the XELA client needs websocket-client: pip install qpflip[hardware]")
        parts = urlsplit(url)
        if parts.scheme != "ws" or not parts.hostname:
            raise ConfigError(f"XELA server URL must be ws://HOST:PORT, got {url!r}")
        if not (math.isfinite(timeout) and timeout > 0):
            raise ConfigError(f"XELA connect timeout must be > 0 s, got {timeout}")
        self.url, self.sensor, self.timeout = url, str(sensor), float(timeout)
        self.config, self._clock = config, clock
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self._latest: TactileFrame | None = None
        self._times: deque[float] = deque()
        self._first_t: float | None = None
        self._last_seq: int | None = None
        self._counts: Counter[str] = Counter()
        self._rejects: Counter[str] = Counter()
        self._last_error: str | None = None
        self._model: str | None = None
        self._ws: Any = None
        ws = self._ws = self._connect()
        self._thread = threading.Thread(
            target=self._run, args=(ws,), daemon=True, name=f"xela-client-{parts.hostname}:{parts.port}"
        )
        self._thread.start()
        if config.first_frame_timeout is not None:
            try:
                self.wait_frame(config.first_frame_timeout)
            except XelaNoDataError:
                self.close()
                raise

    # -- what the controller reads -----------------------------------------------------------
    def latest(self) -> TactileFrame | None:
        """The newest valid frame, or None before the first one (a ``TactileSource``)."""
        with self._cond:
            return self._latest

    def age(self) -> float:
        """Seconds since the newest frame arrived, in the ``clock`` base; inf before the first."""
        frame = self.latest()
        return math.inf if frame is None else self._clock() - frame.t

    def rate(self) -> float:
        """Frames per second over the last ``config.rate_window`` (drops to 0 if frozen)."""
        now = self._clock()
        with self._cond:
            if self._first_t is None:
                return 0.0
            span = min(self.config.rate_window, now - self._first_t)
            n = sum(1 for t in self._times if t > now - self.config.rate_window)
        return n / span if n >= 2 and span > 0 else 0.0

    def wait_frame(self, timeout: float, newer_than: float = -math.inf) -> TactileFrame:
        """Block until a frame with ``t > newer_than`` exists; XelaNoDataError after ``timeout``."""

        def fresh() -> bool:
            return self._latest is not None and self._latest.t > newer_than

        with self._cond:
            if self._cond.wait_for(fresh, timeout) and self._latest is not None:
                return self._latest
        s = self.stats()
        raise XelaNoDataError(
            f"no new frame for sensor {self.sensor!r} from {self.url} within {timeout:.2f} s "
            f"({s.received} messages, {s.rejected} rejected {s.rejects}; last error: "
            f"{s.last_error}); check that the sensor is connected and numbered so in xServ.ini"
        )

    def stats(self) -> XelaStats:
        """A snapshot of the counters."""
        with self._cond:
            c = self._counts
            return XelaStats(
                connected=self._ws is not None,
                received=c["received"],
                frames=c["frames"],
                rejected=sum(self._rejects.values()),
                dropped=c["dropped"],
                reconnects=c["reconnects"],
                last_error=self._last_error,
                model=self._model,
                rejects=dict(self._rejects),
            )

    # -- life cycle -------------------------------------------------------------------------
    def close(self) -> None:
        """Stop the thread and close the connection, within about ``timeout`` + 1 s."""
        self._stop.set()
        if not self._thread.is_alive():
            return
        self._thread.join(self.config.recv_timeout + self.config.close_timeout + 0.5)
        if self._thread.is_alive():  # blocked in a send, or in a reconnect attempt
            with self._cond:
                ws = self._ws
            if ws is not None:
                ws.abort()
            self._thread.join(self.timeout + 0.5)
        if self._thread.is_alive():
            log.error("XELA client thread for %s did not stop", self.url)

    def __enter__(self) -> XelaClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- receiver thread --------------------------------------------------------------------
    def _connect(self) -> Any:
        """One bounded connection attempt; XelaConnectionError says what to check."""
        where = f"XELA server {self.url}"
        try:
            return websocket.create_connection(
                self.url, timeout=self.timeout, skip_utf8_validation=True, http_no_proxy=["*"]
            )
        except ConnectionRefusedError:
            msg = (
                f"{where} refused the connection: nothing listens there. Is xela_server "
                "running, on this port and address? (1.7.6 is reported to listen on the PC's "
                "LAN address only, not on 127.0.0.1)"
            )
        except (TimeoutError, websocket.WebSocketTimeoutException):
            msg = f"no answer from {where} within {self.timeout:.2f} s: check the address and network"
        except websocket.WebSocketBadStatusException as e:
            msg = f"{where} answered HTTP {e.status_code}: it is not a websocket server"
        except (OSError, websocket.WebSocketException) as e:
            msg = f"cannot connect to {where}: {type(e).__name__}: {e}"
        raise XelaConnectionError(msg)

    def _run(self, ws: Any) -> None:
        backoff = self.config.backoff_min
        while not self._stop.is_set():
            if ws is None:
                try:
                    ws = self._connect()
                except XelaConnectionError as e:
                    self._note(str(e))
                    self._stop.wait(backoff)
                    backoff = min(2 * backoff, self.config.backoff_max)
                    continue
                self._count("reconnects")
                log.info("reconnected to %s", self.url)
                backoff = self.config.backoff_min
            with self._cond:
                self._ws, self._last_seq = ws, None
            try:
                self._receive(ws)
            except Exception as e:
                self._note(f"connection to {self.url} lost: {type(e).__name__}: {e}", logging.WARNING)
            finally:
                with self._cond:
                    self._ws = None
                self._hang_up(ws)
                ws = None

    def _receive(self, ws: Any) -> None:
        """Handle messages until close(), a closed connection or a silent server."""
        ws.settimeout(self.config.recv_timeout)
        heard = time.monotonic()
        silence = self.config.silence_reconnect
        while not self._stop.is_set():
            try:
                opcode, payload = ws.recv_data()
            except websocket.WebSocketTimeoutException:
                if silence is not None and time.monotonic() - heard > silence:
                    self._note(f"{self.url} sent nothing for {silence:.2f} s: reconnecting", logging.WARNING)
                    return
                continue
            t = self._clock()
            heard = time.monotonic()
            if opcode == websocket.ABNF.OPCODE_CLOSE:
                self._note(f"{self.url} closed the connection", logging.WARNING)
                return
            self._handle(opcode, payload, t)

    def _handle(self, opcode: int, payload: bytes, t: float) -> None:
        """Turn one message into the latest frame, or count why not."""
        self._count("received")
        if opcode != websocket.ABNF.OPCODE_TEXT:
            self._reject("binary", f"binary message of {len(payload)} bytes (the server sends text)")
            return
        try:
            reading = parse_message(payload, self.sensor)
            if reading is None:  # welcome
                return
            frame = TactileFrame(t, reading.counts)  # counts are (16, 3) finite; t may not be
        except (XelaMessageError, QpflipError) as e:
            self._reject(getattr(e, "reason", "frame"), str(e))
            seq = getattr(e, "seq", None)
            if seq is not None:
                with self._cond:
                    self._advance(seq)
            return
        with self._cond:
            in_order = reading.seq is None or self._advance(reading.seq)
            if in_order:
                self._store(frame, reading.model)
        if not in_order:
            self._reject("order", f"message counter {reading.seq} did not increase")

    def _store(self, frame: TactileFrame, model: str | None) -> None:
        """Make ``frame`` the latest one and wake waiters (lock held)."""
        self._latest, self._model = frame, model
        self._counts["frames"] += 1
        if self._first_t is None:
            self._first_t = frame.t
        self._times.append(frame.t)
        while self._times[0] <= frame.t - self.config.rate_window:
            self._times.popleft()
        self._cond.notify_all()

    def _advance(self, seq: int) -> bool:
        """Count a gap in the server's counter; False if it went backwards (lock held)."""
        if self._last_seq is not None:
            if seq <= self._last_seq:
                return False
            self._counts["dropped"] += seq - self._last_seq - 1
        self._last_seq = seq
        return True

    def _reject(self, reason: str, text: str) -> None:
        with self._cond:
            self._rejects[reason] += 1
            n = self._rejects[reason]
            self._last_error = text
        if n == 1 or n % 1000 == 0:
            log.warning("XELA message rejected (%s, %d so far): %s", reason, n, text)

    def _count(self, name: str) -> None:
        with self._cond:
            self._counts[name] += 1

    def _note(self, text: str, level: int = logging.DEBUG) -> None:
        with self._cond:
            self._last_error = text
        log.log(level, "%s", text)

    def _hang_up(self, ws: Any) -> None:
        try:
            ws.close(timeout=self.config.close_timeout)
        except Exception:
            ws.shutdown()
