"""qpflip.testing.private_loopback: a process's own 127.0.0.1, which the suite uses to run the two
halves of the fixed-port tests at once (tests/conftest.py)."""

from __future__ import annotations

import socket
import subprocess
import sys

import pytest

from qpflip.testing.private_loopback import enter_private_loopback, private_loopback_available

AVAILABLE = private_loopback_available()
needs_namespaces = pytest.mark.skipif(
    not AVAILABLE, reason="no network namespaces here (needs root on Linux)"
)

_CHILD = """
import socket, sys
from qpflip.testing.private_loopback import enter_private_loopback
enter_private_loopback()
server = socket.socket()
server.bind(("127.0.0.1", int(sys.argv[1])))
server.listen()
with socket.create_connection(server.getsockname(), timeout=2.0):
    pass
print("bound", flush=True)
sys.stdin.readline()
"""


@needs_namespaces
def test_a_port_bound_in_a_private_loopback_stays_free_outside() -> None:
    with socket.socket() as probe:  # a port free on the machine's loopback now
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    child = subprocess.Popen(
        [sys.executable, "-c", _CHILD, str(port)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    try:
        assert child.stdout is not None and child.stdout.readline().strip() == "bound"
        with pytest.raises(ConnectionRefusedError):  # nobody listens there on this network
            socket.create_connection(("127.0.0.1", port), timeout=2.0).close()
        with socket.socket() as same:  # and the port is still free here: the port spaces are apart
            same.bind(("127.0.0.1", port))
    finally:
        child.communicate("\n", timeout=10)
    assert child.returncode == 0


_REFUSED = """
import ctypes, errno
from unittest import mock
from qpflip.testing import private_loopback
libc = ctypes.CDLL(None, use_errno=True)
with mock.patch.object(private_loopback.ctypes, "CDLL") as cdll:
    def refuse(flags):
        ctypes.set_errno(errno.EPERM)
        return -1
    cdll.return_value.unshare = refuse
    try:
        private_loopback.enter_private_loopback()
    except OSError as err:
        print(err.errno, err.strerror)
"""


def test_a_refused_namespace_is_a_clear_oserror() -> None:
    out = subprocess.run([sys.executable, "-c", _REFUSED], capture_output=True, text=True, check=True).stdout
    assert out.startswith("1 unshare(CLONE_NEWNET) failed: Operation not permitted")
    assert "CAP_SYS_ADMIN" in out


def test_the_probe_agrees_with_a_real_attempt() -> None:
    attempt = subprocess.run(
        [sys.executable, "-c", "import qpflip.testing.private_loopback as p; p.enter_private_loopback()"],
        capture_output=True,
        check=False,
    )
    assert (attempt.returncode == 0) == AVAILABLE


def test_not_linux_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(sys, "platform", "darwin")
    with pytest.raises(OSError, match="needs Linux network namespaces"):
        enter_private_loopback()
    assert not private_loopback_available()
