"""A fake XELA server on 127.0.0.1 that broadcasts xela_server 1.7.x messages, with faults.

It listens on an ephemeral port chosen by the OS, on the loopback address only, and serves
every client from one thread (accept, handshake, broadcast at ``rate``, answer close and ping)::

    with FakeXela(values=lambda t: my_counts(t)) as fake:       # (16, 3) counts at t [s]
        with XelaClient(fake.url) as xela:
            ...
            fake.freeze()                        # stop sending; the connection stays open
            fake.inject(Fault.WRONG_TAXELS, 3)   # the next 3 messages are bad
            fake.drop_connections()              # close every client socket abruptly

The thread ends on :meth:`FakeXela.close` or after ``max_lifetime`` seconds, whichever comes
first. Messages are written by :func:`qpflip.backends.xela.protocol.encode_message`.
Not modelled: several sensors, the ``calibrated`` forces, the welcome message's other keys.
"""

from __future__ import annotations

import contextlib
import enum
import select
import socket
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from qpflip.backends.xela.protocol import encode_message, welcome_message
from qpflip.errors import ConfigError
from qpflip.tactile_frame import N_TAXELS, REST_COUNT
from qpflip.testing.fake_xela_ws import (
    OP_BINARY,
    OP_CLOSE,
    OP_PING,
    OP_PONG,
    OP_TEXT,
    FrameReader,
    encode_frame,
    handshake,
)

LOOPBACK = "127.0.0.1"
Values = Callable[[float], np.ndarray]


class Fault(enum.Enum):
    """What a faulty message looks like; each replaces one regular message (and its number)."""

    BAD_JSON = "bad_json"  # the regular message cut in half
    WRONG_TAXELS = "wrong_taxels"  # 15 taxels, and "taxels": 15
    BAD_VALUE = "bad_value"  # one count is not hex
    MISSING_SENSOR = "missing_sensor"  # the data under another sensor number
    BINARY = "binary"  # the regular message in a binary frame


@dataclass(frozen=True, slots=True)
class FakeXelaConfig:
    """Settings of :class:`FakeXela`.

    Attributes:
        rate: Broadcast rate [Hz].
        sensor: Sensor number the data is keyed by.
        model: Model string in each message.
        max_lifetime: The server stops by itself after this long [s].
        welcome: Send the welcome message to each new client.
        handshake_timeout: Longest wait for a client's upgrade request [s].
    """

    rate: float = 100.0
    sensor: str = "1"
    model: str = "uSPa44"
    max_lifetime: float = 30.0
    welcome: bool = True
    handshake_timeout: float = 1.0

    def __post_init__(self) -> None:
        if not (0 < self.rate <= 2000 and 0 < self.max_lifetime <= 3600 and self.handshake_timeout > 0):
            raise ConfigError("FakeXelaConfig needs 0 < rate <= 2000 Hz, 0 < max_lifetime <= 3600 s")


def rest_values(t: float) -> np.ndarray:
    """An unloaded pad: every count at the rest value 32768."""
    return np.full((N_TAXELS, 3), REST_COUNT)


class _Peer:
    """One connected client."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock, self.reader = sock, FrameReader()


class FakeXela:
    """A running fake XELA server (started by the constructor; a context manager)."""

    def __init__(self, config: FakeXelaConfig = FakeXelaConfig(), values: Values = rest_values) -> None:
        self.config = config
        self._values = values
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._frozen = self._drop = False
        self._faults: deque[Fault] = deque()
        self._peers: list[_Peer] = []
        self._seq = 0
        self.sent = 0
        """Messages broadcast (regular and faulty)."""
        self.connections = 0
        """Clients that completed the handshake."""
        self._listener = socket.create_server((LOOPBACK, 0))
        self._listener.setblocking(False)
        self.port: int = self._listener.getsockname()[1]
        self._thread = threading.Thread(target=self._serve, name=f"fake-xela-{self.port}", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        """``ws://127.0.0.1:PORT``."""
        return f"ws://{LOOPBACK}:{self.port}"

    @property
    def alive(self) -> bool:
        """The server thread is running."""
        return self._thread.is_alive()

    @property
    def clients(self) -> int:
        """Clients connected now."""
        with self._lock:
            return len(self._peers)

    # -- programming and faults ----------------------------------------------------------
    def set_values(self, values: Values) -> None:
        """Serve counts from ``values(t)`` from now on (t [s] since the server started)."""
        with self._lock:
            self._values = values

    def freeze(self) -> None:
        """Stop broadcasting (a frozen stream); connections stay open."""
        with self._lock:
            self._frozen = True

    def resume(self) -> None:
        """Broadcast again after :meth:`freeze`."""
        with self._lock:
            self._frozen = False

    def inject(self, fault: Fault, count: int = 1) -> None:
        """Replace the next ``count`` messages by faulty ones."""
        with self._lock:
            self._faults.extend([fault] * count)

    def skip(self, n: int) -> None:
        """Advance the message counter by ``n`` without sending (n messages lost in transit)."""
        with self._lock:
            self._seq += n

    def drop_connections(self) -> None:
        """Close every client socket, without a websocket close (a crash, a cable), on the
        server thread's next turn (within about 10 ms)."""
        with self._lock:
            self._drop = True

    # -- life cycle -----------------------------------------------------------------------
    def close(self, timeout: float = 2.0) -> None:
        """Stop the thread and close every socket."""
        self._stop.set()
        self._thread.join(timeout)

    def __enter__(self) -> FakeXela:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- server thread ----------------------------------------------------------------------
    def _serve(self) -> None:
        start = time.monotonic()
        period, deadline, due = 1.0 / self.config.rate, start + self.config.max_lifetime, start
        try:
            while not self._stop.is_set() and time.monotonic() < deadline:
                with self._lock:
                    if self._drop:
                        self._drop = False
                        self._close_peers()
                    socks = [p.sock for p in self._peers]
                wait = max(0.0, min(due - time.monotonic(), 0.05))
                readable, _, _ = select.select([self._listener, *socks], [], [], wait)
                if self._listener in readable:
                    self._accept()
                self._read([s for s in readable if s is not self._listener])
                now = time.monotonic()
                if now >= due:
                    self._tick(now - start)
                    due = max(due + period, now)
        finally:
            self._listener.close()
            with self._lock:
                self._close_peers()

    def _accept(self) -> None:
        try:
            sock, _ = self._listener.accept()
        except BlockingIOError:
            return
        sock.settimeout(self.config.handshake_timeout)
        try:
            rest = handshake(sock)
            if self.config.welcome:
                sock.sendall(encode_frame(welcome_message().encode()))
        except OSError:  # includes HandshakeError and timeouts
            _shut(sock)
            return
        peer = _Peer(sock)
        peer.reader.feed(rest)
        with self._lock:
            self._peers.append(peer)
            self.connections += 1

    def _read(self, readable: list[socket.socket]) -> None:
        """Answer the clients' close and ping frames; drop clients that went away."""
        with self._lock:
            peers = [p for p in self._peers if p.sock in readable]
        for peer in peers:
            try:
                data = peer.sock.recv(4096)
                frames = peer.reader.feed(data) if data else [(OP_CLOSE, b"")]
                for opcode, payload in frames:
                    if opcode == OP_PING:
                        peer.sock.sendall(encode_frame(payload, OP_PONG))
                    elif opcode == OP_CLOSE:
                        if data:
                            peer.sock.sendall(encode_frame(payload[:2], OP_CLOSE))
                        self._remove(peer)
                        break
            except OSError:
                self._remove(peer)

    def _tick(self, t: float) -> None:
        with self._lock:
            if self._frozen:
                return
            self._seq += 1
            seq, values = self._seq, self._values
            fault = self._faults.popleft() if self._faults else None
            peers = list(self._peers)
        frame = encode_frame(*self._message(seq, values(t), fault))
        for peer in peers:
            try:
                peer.sock.sendall(frame)
            except OSError:
                self._remove(peer)
        self.sent += 1

    def _message(self, seq: int, counts: np.ndarray, fault: Fault | None) -> tuple[bytes, int]:
        """The payload and opcode of message ``seq``: regular, or made faulty."""
        sensor, counts = self.config.sensor, np.asarray(counts, dtype=float)
        if fault is Fault.WRONG_TAXELS:
            counts = counts[:-1]
        if fault is Fault.MISSING_SENSOR:
            sensor = str(int(sensor) + 1) if sensor.isdigit() else "2"
        text = encode_message(seq, time.time(), {sensor: counts}, self.config.model)
        if fault is Fault.BAD_VALUE:
            head, _, tail = text.partition('"data": "')
            text = head + '"data": "ZZZZ' + tail[4:]
        if fault is Fault.BAD_JSON:
            text = text[: len(text) // 2]
        return text.encode(), (OP_BINARY if fault is Fault.BINARY else OP_TEXT)

    def _close_peers(self) -> None:
        """Close every client socket (lock held)."""
        for peer in self._peers:
            _shut(peer.sock)
        self._peers = []

    def _remove(self, peer: _Peer) -> None:
        with self._lock:
            if peer in self._peers:
                self._peers.remove(peer)
        _shut(peer.sock)


def _shut(sock: socket.socket) -> None:
    """Close a socket now, whatever its state."""
    with contextlib.suppress(OSError):
        sock.shutdown(socket.SHUT_RDWR)
    sock.close()
