"""Bounded pre-connection check of a UR controller, before ur_rtde is let near it.

ur_rtde 1.6.5 connects its RTDE and script sockets without a timeout (an unreachable host
blocks for the kernel's TCP timeout, minutes) and its constructors hold the GIL. So qpflip first
opens the same ports itself with a timeout, asks the RTDE server for its version (``V`` then
``v``) and the dashboard whether the robot is in remote control. Any failure is a
:class:`URConnectionError` with what to check; nothing that moves the robot has been sent.
"""

from __future__ import annotations

import socket
import struct
from dataclasses import dataclass

from qpflip.errors import ControllerVersionError, URConnectionError

DASHBOARD_PORT = 29999
SCRIPT_PORT = 30003
RTDE_PORT = 30004
_SERVICE = {DASHBOARD_PORT: "dashboard", SCRIPT_PORT: "script", RTDE_PORT: "RTDE"}
_HEADER = struct.Struct(">HB")
_RTDE_PROTOCOL_VERSION = 2


@dataclass(frozen=True, slots=True)
class ControllerVersion:
    """URControl software version, as reported over RTDE."""

    major: int
    minor: int
    bugfix: int
    build: int

    @property
    def frequency(self) -> float:
        """RTDE frequency ur_rtde 1.6.5 picks: 125 Hz up to 3.x (CB3), 500 Hz above (e-Series)."""
        return 125.0 if self.major <= 3 else 500.0

    def __str__(self) -> str:
        return f"{self.major}.{self.minor}.{self.bugfix}.{self.build}"


def check_supported(version: ControllerVersion) -> None:
    """Raise ControllerVersionError unless CB3 3.4+ or e-Series 5.x."""
    if (version.major == 3 and version.minor >= 4) or version.major == 5:
        return
    raise ControllerVersionError(
        f"controller software {version} is not supported: qpflip drives CB3 (3.4 or later, "
        "125 Hz) and e-Series (5.x, 500 Hz) controllers through ur_rtde 1.6.5"
    )


def probe_controller(host: str, timeout: float = 2.0, control: bool = True) -> ControllerVersion:
    """Check that ``host`` is a usable UR controller; return its version.

    Args:
        host: Robot IP address.
        timeout: Bound on each connect and each answer [s].
        control: Also check the script port and remote control (needed to move the robot).
    """
    version = _rtde_version(host, timeout)
    check_supported(version)
    with _connect(host, DASHBOARD_PORT, timeout) as dash:
        _readline(dash, host, DASHBOARD_PORT)  # "Connected: Universal Robots Dashboard Server"
        if control and (version.major, version.minor) >= (5, 6):
            dash.sendall(b"is in remote control\n")
            if "true" not in _readline(dash, host, DASHBOARD_PORT).lower():
                raise URConnectionError(
                    f"{host} is in local control: switch the teach pendant to Remote Control "
                    "(see docs/hardware.md); nothing was sent"
                )
    if control:
        _connect(host, SCRIPT_PORT, timeout).close()
    return version


def _connect(host: str, port: int, timeout: float) -> socket.socket:
    where = f"{host}:{port} ({_SERVICE[port]})"
    try:
        sock = socket.create_connection((host, port), timeout=timeout)
    except ConnectionRefusedError:
        raise URConnectionError(
            f"{where} refused the connection: no UR controller serves there (wrong IP, robot "
            "still booting, or another device); nothing was sent"
        ) from None
    except TimeoutError:
        raise URConnectionError(
            f"no answer from {where} within {timeout:g} s: host unreachable (check the cable, "
            "the robot's IP and this PC's subnet, see docs/hardware.md); nothing was sent"
        ) from None
    except OSError as e:
        raise URConnectionError(f"cannot connect to {where}: {e}; nothing was sent") from None
    sock.settimeout(timeout)
    return sock


def _recv_exact(sock: socket.socket, n: int, host: str, port: int) -> bytes:
    data = bytearray()
    try:
        while len(data) < n:
            chunk = sock.recv(n - len(data))
            if not chunk:
                raise URConnectionError(f"{host}:{port} closed the connection during the check")
            data += chunk
    except TimeoutError:
        raise URConnectionError(
            f"{host}:{port} accepted the connection but did not answer within "
            f"{sock.gettimeout():g} s: not a UR controller, or it is hung"
        ) from None
    return bytes(data)


def _readline(sock: socket.socket, host: str, port: int) -> str:
    line = bytearray()
    while not line.endswith(b"\n") and len(line) < 4096:
        line += _recv_exact(sock, 1, host, port)
    return line.decode("ascii", "replace").strip()


def _rtde_request(sock: socket.socket, host: str, msg_type: int, payload: bytes) -> bytes:
    sock.sendall(_HEADER.pack(_HEADER.size + len(payload), msg_type) + payload)
    while True:
        size, got = _HEADER.unpack(_recv_exact(sock, _HEADER.size, host, RTDE_PORT))
        body = _recv_exact(sock, max(size - _HEADER.size, 0), host, RTDE_PORT)
        if got == msg_type:
            return body
        if got != ord("M"):  # text messages may come first; anything else is not RTDE
            raise URConnectionError(f"{host}:{RTDE_PORT} does not speak RTDE (answered {got})")


def _rtde_version(host: str, timeout: float) -> ControllerVersion:
    with _connect(host, RTDE_PORT, timeout) as sock:
        accepted = _rtde_request(sock, host, ord("V"), struct.pack(">H", _RTDE_PROTOCOL_VERSION))
        if accepted[:1] != b"\x01":
            raise URConnectionError(f"{host} refused RTDE protocol version 2 (controller older than 3.4?)")
        body = _rtde_request(sock, host, ord("v"), b"")
        if len(body) < 16:
            raise URConnectionError(f"{host}:{RTDE_PORT} sent a malformed version ({body!r})")
        return ControllerVersion(*struct.unpack(">4I", body[:16]))
