"""A loopback MJPEG-over-HTTP camera stream (``multipart/x-mixed-replace``), with faults.

It serves ``http://127.0.0.1:PORT/stream.mjpg`` (port chosen by the OS, loopback only) to any
number of clients, e.g. ``cv2.VideoCapture(url, cv2.CAP_FFMPEG)``. A producer thread calls
``frames()`` at ``fps`` (a BGR image, JPEG bytes, or None for "no new frame"), encodes once and
every client gets the newest JPEG. ``frames()`` may also return ``(jpeg_bytes, tag)``: the tag
(e.g. the frame number stamped into the pixels, :mod:`qpflip.backends.camera.stamp`) goes into
:attr:`MjpegServer.timing` with the time the frame was produced and first written to a client::

    with MjpegServer(lambda: render_frame()) as server:
        cam = OpenCVCamera(server.url).start()
        server.freeze()                 # stop sending; connections stay open
        server.drop_connections(None)   # close every client and refuse new ones

Every thread ends on :meth:`close` or after ``max_lifetime`` seconds.
"""

from __future__ import annotations

import contextlib
import socket
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import numpy as np

from qpflip.errors import ConfigError

LOOPBACK = "127.0.0.1"
BOUNDARY = "frame"
Frames = Callable[[], "np.ndarray | bytes | tuple[bytes, int] | None"]


@dataclass(slots=True)
class SentFrame:
    """When one produced frame was produced and first written to a client (``time.monotonic``).

    Attributes:
        seq: The server's frame number (1, 2, ...).
        tag: The tag ``frames()`` returned with it, or None.
        produced: When the encoded frame was handed to the client threads [s].
        sent: When its last byte was first written to a client [s], or None (never sent: a newer
            frame replaced it first, or no client was connected).
    """

    seq: int
    tag: int | None
    produced: float
    sent: float | None = None


@dataclass(frozen=True, slots=True)
class MjpegConfig:
    """Settings of :class:`MjpegServer`.

    Attributes:
        fps: Frames per second the producer asks for.
        quality: JPEG quality (0-100).
        path: The stream's path.
        max_lifetime: Everything stops by itself after this long [s].
    """

    fps: float = 30.0
    quality: int = 90
    path: str = "/stream.mjpg"
    max_lifetime: float = 60.0

    def __post_init__(self) -> None:
        if not (0 < self.fps <= 240 and 0 <= self.quality <= 100 and 0 < self.max_lifetime <= 7200):
            raise ConfigError(
                "MjpegConfig needs 0 < fps <= 240, 0 <= quality <= 100, 0 < max_lifetime <= 7200 s"
            )


class _Server(ThreadingHTTPServer):
    daemon_threads = True
    allow_reuse_address = True
    owner: MjpegServer


class _Handler(BaseHTTPRequestHandler):
    server: _Server

    def log_message(self, format: str, *args: object) -> None:
        pass

    def do_GET(self) -> None:
        owner = self.server.owner
        if owner.refusing:
            self.close_connection = True
            with contextlib.suppress(OSError):
                self.connection.shutdown(socket.SHUT_RDWR)
            return
        if self.path.split("?", 1)[0] != owner.config.path:
            self.send_error(404, f"the stream is at {owner.config.path}")
            return
        self.send_response(200)
        self.send_header("Content-Type", f"multipart/x-mixed-replace; boundary={BOUNDARY}")
        self.send_header("Cache-Control", "no-cache")
        self.send_header("Connection", "close")
        self.end_headers()
        owner._serve_client(self.connection, self.wfile)


class MjpegServer:
    """A running MJPEG stream on 127.0.0.1 (started by the constructor; a context manager)."""

    def __init__(self, frames: Frames, config: MjpegConfig = MjpegConfig()) -> None:
        self.config = config
        self._frames = frames
        self._cond = threading.Condition()
        self._jpeg: bytes | None = None
        self._seq = 0
        self._stop = threading.Event()
        self._frozen = False
        self.refusing = False
        self._refuse_until: float | None = None
        self._clients: set[socket.socket] = set()
        self.sent = 0
        """JPEG parts written to clients."""
        self.produced = 0
        """Frames encoded."""
        self.connections = 0
        """Clients that got the stream header."""
        self.errors: list[str] = []
        self.timing: deque[SentFrame] = deque(maxlen=max(1024, int(config.fps * config.max_lifetime) + 1))
        """One :class:`SentFrame` per produced frame (the newest ones)."""
        self._current: SentFrame | None = None
        self._http = _Server((LOOPBACK, 0), _Handler)
        self._http.owner = self
        self.port: int = self._http.server_address[1]
        self._t0 = time.monotonic()
        self._threads = [
            threading.Thread(target=self._http.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True),
            threading.Thread(target=self._produce, daemon=True, name=f"mjpeg-producer-{self.port}"),
        ]
        for t in self._threads:
            t.start()

    @property
    def url(self) -> str:
        """``http://127.0.0.1:PORT/stream.mjpg``."""
        return f"http://{LOOPBACK}:{self.port}{self.config.path}"

    # -- faults --------------------------------------------------------------------------
    def freeze(self, on: bool = True) -> None:
        """Stop (or resume) sending new frames; connections stay open."""
        self._frozen = on

    def drop_connections(self, refuse_for: float | None = 0.0) -> None:
        """Close every client connection; refuse new ones for ``refuse_for`` s (None: until close)."""
        self.refusing = refuse_for is None or refuse_for > 0
        self._refuse_until = None if refuse_for is None else time.monotonic() + refuse_for
        with self._cond:
            clients = list(self._clients)
            self._cond.notify_all()
        for sock in clients:
            with contextlib.suppress(OSError):
                sock.shutdown(socket.SHUT_RDWR)

    # -- life cycle ----------------------------------------------------------------------
    def close(self) -> None:
        """Stop serving and end every thread (idempotent)."""
        if self._stop.is_set():
            return
        self._stop.set()
        self.drop_connections(None)
        self._http.shutdown()
        self._http.server_close()
        for t in self._threads:
            t.join(2.0)

    def __enter__(self) -> MjpegServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- threads -------------------------------------------------------------------------
    def _expired(self) -> bool:
        return time.monotonic() - self._t0 > self.config.max_lifetime

    def _produce(self) -> None:
        import cv2

        period = 1.0 / self.config.fps
        next_t = time.monotonic()
        while not self._stop.is_set():
            if self._expired():
                threading.Thread(target=self.close, daemon=True).start()
                return
            if self._refuse_until is not None and time.monotonic() >= self._refuse_until:
                self.refusing, self._refuse_until = False, None
            if not self._frozen:
                try:
                    frame = self._frames()
                except Exception as exc:
                    self.errors.append(f"{type(exc).__name__}: {exc}")
                    frame = None
                tag: int | None = None
                if isinstance(frame, tuple):
                    frame, tag = frame
                if isinstance(frame, np.ndarray):
                    ok, buf = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, self.config.quality])
                    frame = buf.tobytes() if ok else None
                if frame is not None:
                    with self._cond:
                        self._jpeg, self._seq = frame, self._seq + 1
                        self._current = SentFrame(self._seq, tag, time.monotonic())
                        self.timing.append(self._current)
                        self.produced += 1
                        self._cond.notify_all()
            next_t = max(next_t + period, time.monotonic() - period)
            self._stop.wait(max(0.0, next_t - time.monotonic()))

    def _serve_client(self, sock: socket.socket, wfile) -> None:
        with self._cond:
            self._clients.add(sock)
        self.connections += 1
        seen = 0
        try:
            while not self._stop.is_set() and not self.refusing:
                with self._cond:
                    while self._seq == seen and not self._stop.is_set() and not self.refusing:
                        self._cond.wait(0.1)
                    jpeg, seen, record = self._jpeg, self._seq, self._current
                if jpeg is None or self._stop.is_set() or self.refusing:
                    continue
                head = f"--{BOUNDARY}\r\nContent-Type: image/jpeg\r\nContent-Length: {len(jpeg)}\r\n\r\n"
                wfile.write(head.encode() + jpeg + b"\r\n")
                wfile.flush()
                if record is not None and record.sent is None:
                    record.sent = time.monotonic()
                self.sent += 1
        except OSError:
            pass  # the client went away, or the connection was dropped
        finally:
            with self._cond:
                self._clients.discard(sock)
