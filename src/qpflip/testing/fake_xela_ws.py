"""The server side of RFC 6455 that the fake XELA server needs: the opening handshake and
unfragmented frames (sent unmasked; client frames unmasked on receipt). Standard library only.
"""

from __future__ import annotations

import base64
import hashlib
import socket
import struct
from dataclasses import dataclass, field

GUID = b"258EAFA5-E914-47DA-95CA-C5AB0DC85B11"
OP_TEXT, OP_BINARY, OP_CLOSE, OP_PING, OP_PONG = 0x1, 0x2, 0x8, 0x9, 0xA
MAX_REQUEST = 8192


class HandshakeError(ConnectionError):
    """The client's opening request is not a websocket upgrade."""


def accept_key(key: bytes) -> str:
    """Sec-WebSocket-Accept for a client's Sec-WebSocket-Key (RFC 6455 sec. 4.2.2)."""
    return base64.b64encode(hashlib.sha1(key.strip() + GUID).digest()).decode()


def handshake(sock: socket.socket) -> bytes:
    """Read the HTTP upgrade request and answer 101; return bytes read past the request."""
    data = b""
    while b"\r\n\r\n" not in data:
        chunk = sock.recv(1024)
        if not chunk or len(data) > MAX_REQUEST:
            raise HandshakeError("connection closed or request too long before the handshake")
        data += chunk
    head, rest = data.split(b"\r\n\r\n", 1)
    headers = dict(line.split(b":", 1) for line in head.split(b"\r\n")[1:] if b":" in line)
    key = {k.strip().lower(): v.strip() for k, v in headers.items()}.get(b"sec-websocket-key")
    if not key:
        sock.sendall(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n")
        raise HandshakeError("no Sec-WebSocket-Key: not a websocket client")
    sock.sendall(
        (
            "HTTP/1.1 101 Switching Protocols\r\nUpgrade: websocket\r\n"
            f"Connection: Upgrade\r\nSec-WebSocket-Accept: {accept_key(key)}\r\n\r\n"
        ).encode()
    )
    return rest


def encode_frame(payload: bytes, opcode: int = OP_TEXT) -> bytes:
    """One final, unmasked server frame."""
    n = len(payload)
    if n < 126:
        header = struct.pack("!BB", 0x80 | opcode, n)
    elif n < 1 << 16:
        header = struct.pack("!BBH", 0x80 | opcode, 126, n)
    else:
        header = struct.pack("!BBQ", 0x80 | opcode, 127, n)
    return header + payload


@dataclass
class FrameReader:
    """Splits the client's byte stream into (opcode, unmasked payload) frames."""

    buffer: bytearray = field(default_factory=bytearray)

    def feed(self, data: bytes) -> list[tuple[int, bytes]]:
        """Add bytes; return the frames now complete (a partial one waits for more)."""
        self.buffer += data
        frames = []
        while (frame := self._next()) is not None:
            frames.append(frame)
        return frames

    def _next(self) -> tuple[int, bytes] | None:
        buf = self.buffer
        if len(buf) < 2:
            return None
        opcode, masked, n = buf[0] & 0x0F, buf[1] & 0x80, buf[1] & 0x7F
        pos = 2
        if n in (126, 127):
            size = 2 if n == 126 else 8
            if len(buf) < pos + size:
                return None
            n = int.from_bytes(buf[pos : pos + size], "big")
            pos += size
        mask = b""
        if masked:
            mask = bytes(buf[pos : pos + 4])
            pos += 4
        if len(buf) < pos + n:
            return None
        payload = bytes(buf[pos : pos + n])
        if masked:
            payload = bytes(b ^ mask[i % 4] for i, b in enumerate(payload))
        del buf[: pos + n]
        return opcode, payload
