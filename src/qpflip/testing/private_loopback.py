"""A private loopback network for one process: its own 127.0.0.1 and its own ports.

ur_rtde connects to the fixed ports 29999, 30003 and 30004, so on one network two fake UR
controllers cannot run at once, and a test of the real clients cannot run beside another. A Linux
network namespace has its own loopback interface, with the same address 127.0.0.1 and a port
space of its own: a process that enters one can start a fake UR on those ports while another
process, in another namespace, does the same. Nothing in a new namespace reaches any other
address; the only interface is ``lo``.

Entering one needs ``CAP_SYS_ADMIN`` (root, as on the project's CI machines): unprivileged user
namespaces would do too, but only in a single-threaded process, which a pytest-xdist worker is
not. :func:`private_loopback_available` tells, without changing the caller. The namespace is the
calling thread's (Linux keeps one per thread): threads and processes it starts afterwards share it,
threads that already ran keep the old one. See CONTRIBUTING.md, "Tests".
"""

from __future__ import annotations

import ctypes
import fcntl
import os
import socket
import struct
import subprocess
import sys

__all__ = ["enter_private_loopback", "private_loopback_available"]

_CLONE_NEWNET = 0x40000000  # <sched.h>
_SIOCGIFFLAGS, _SIOCSIFFLAGS = 0x8913, 0x8914  # <linux/sockios.h>
_IFF_UP = 0x1  # <net/if.h>
_IFREQ = struct.Struct("16sh22x")  # struct ifreq on Linux: the name, then ifr_flags in a 24-byte union


def enter_private_loopback() -> None:
    """Move the calling thread into a new network namespace and bring its loopback up.

    Afterwards 127.0.0.1 is this namespace's own: servers bound there are invisible to the rest of
    the machine and theirs to it, and nothing else is reachable.

    Raises:
        OSError: Not Linux, or the process may not create a network namespace (it needs
            ``CAP_SYS_ADMIN``); the caller is left where it was. Check first with
            :func:`private_loopback_available`.
    """
    if not sys.platform.startswith("linux"):
        raise OSError(f"a private loopback needs Linux network namespaces; this is {sys.platform}")
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.unshare(_CLONE_NEWNET) != 0:
        errno = ctypes.get_errno()
        raise OSError(
            errno,
            f"unshare(CLONE_NEWNET) failed: {os.strerror(errno)}; a private loopback needs "
            "CAP_SYS_ADMIN (run as root), otherwise run the port tests on the one network",
        )
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:  # lo starts down in a new namespace
        request = _IFREQ.pack(b"lo", 0)
        _, flags = _IFREQ.unpack(fcntl.ioctl(sock, _SIOCGIFFLAGS, request))
        fcntl.ioctl(sock, _SIOCSIFFLAGS, _IFREQ.pack(b"lo", flags | _IFF_UP))


_PROBE = """
from qpflip.testing.private_loopback import enter_private_loopback
import socket
enter_private_loopback()
with socket.socket() as server:
    server.bind(("127.0.0.1", 0))
    server.listen()
    socket.create_connection(server.getsockname(), timeout=2.0).close()
"""


def private_loopback_available(timeout: float = 20.0) -> bool:
    """Whether :func:`enter_private_loopback` works here: tried in a child process (which enters
    a namespace, binds 127.0.0.1 and connects to itself), so the caller's own network is
    untouched.

    Args:
        timeout: Seconds to wait for the child.

    Returns:
        True if the child could do all of it.
    """
    if not sys.platform.startswith("linux"):
        return False
    try:
        done = subprocess.run(
            [sys.executable, "-c", _PROBE], capture_output=True, timeout=timeout, check=False
        )
    except (OSError, subprocess.TimeoutExpired):
        return False
    return done.returncode == 0
