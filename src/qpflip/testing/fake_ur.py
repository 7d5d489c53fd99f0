"""A loopback fake UR controller that the real ur_rtde 1.6.5 client can drive.

ur_rtde connects to fixed ports (29999 dashboard, 30003 script, 30004 RTDE), so the fake binds
exactly those, on 127.0.0.1 only, in a separate process (ur_rtde's constructors hold the GIL:
a fake served from threads of the client's process would deadlock). Use it as a context
manager; it always ends its process::

    with FakeUR(FakeURConfig(version=(3, 15, 7, 0))) as fake:
        backend = URBackend(URConfig(host="127.0.0.1"))
        ...
        fake.protective_stop()          # inject a fault
        assert "protective_stop" in fake.event_kinds()

What the fake emulates is listed in ``fake_ur_robot`` (robot, control script),
``fake_ur_sessions`` (what each port speaks) and ``fake_ur_server`` (process, sockets, faults).
"""

from __future__ import annotations

import json
import os
import selectors
import subprocess
import sys
import tempfile
import time

from qpflip.errors import QpflipError
from qpflip.testing.fake_ur_config import DASHBOARD_PORT, LOOPBACK, RTDE_PORT, SCRIPT_PORT, FakeURConfig
from qpflip.testing.fake_ur_server import EXIT_PORTS_IN_USE

__all__ = ["LOOPBACK", "FakeUR", "FakeURConfig", "FakeURError", "PortsInUseError"]


class FakeURError(QpflipError):
    """The fake controller could not be started or did not answer."""


class PortsInUseError(FakeURError):
    """One of the fixed UR ports is already bound on this machine."""


class FakeUR:
    """Handle on a fake UR controller process (start, inject faults, inspect, stop)."""

    ports = (DASHBOARD_PORT, SCRIPT_PORT, RTDE_PORT)
    server_module = "qpflip.testing.fake_ur_server"
    """The process's module (``python -m``); the rig rehearsal runs its own (``rig_server``)."""

    def _server_args(self) -> list[str]:
        """Command-line arguments of the server process after the module."""
        return [json.dumps(self.config.to_dict())]

    def __init__(self, config: FakeURConfig | None = None, *, answer_timeout: float = 5.0) -> None:
        self.config = config or FakeURConfig()
        self.answer_timeout = answer_timeout
        self._proc: subprocess.Popen[bytes] | None = None
        self._buf = bytearray()
        self._log = tempfile.TemporaryFile()  # noqa: SIM115 (lives as long as the fake; read by its error messages)

    # -- life cycle ----------------------------------------------------------------------
    def start(self) -> FakeUR:
        """Start the process and wait until it listens; PortsInUseError if a port is taken."""
        if self._proc is not None:
            raise FakeURError("FakeUR already started")
        self._proc = subprocess.Popen(
            [sys.executable, "-m", self.server_module, *self._server_args()],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=self._log,
            bufsize=0,
        )
        try:
            hello = self._read_line(self.answer_timeout + 10.0)
        except FakeURError:
            self.close()
            raise
        if not hello.get("ready"):
            self.close()
            if self._proc.returncode == EXIT_PORTS_IN_USE:
                raise PortsInUseError(
                    f"fake UR controller cannot bind {hello.get('message')}: ur_rtde 1.6.5 "
                    f"connects to the fixed ports {self.ports} on {LOOPBACK}; stop whatever "
                    "holds the port (another test run, a URSim) and retry"
                )
            raise FakeURError(f"fake UR controller failed to start: {hello}")
        return self

    def close(self, timeout: float = 3.0) -> None:
        """Stop the process (quit, then terminate, then kill); idempotent."""
        proc = self._proc
        if proc is None or proc.returncode is not None:
            return
        try:
            if proc.poll() is None and proc.stdin is not None:
                proc.stdin.write(b'{"op": "quit"}\n')
                proc.stdin.close()
        except OSError:
            pass
        for action in (None, proc.terminate, proc.kill):
            if action is not None:
                action()
            try:
                proc.wait(timeout)
                break
            except subprocess.TimeoutExpired:
                continue
        if proc.stdout is not None:
            proc.stdout.close()

    def __enter__(self) -> FakeUR:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def alive(self) -> bool:
        """True while the process runs."""
        return self._proc is not None and self._proc.poll() is None

    @property
    def pid(self) -> int | None:
        """Process id of the fake controller (None before start)."""
        return None if self._proc is None else self._proc.pid

    def wait(self, timeout: float) -> int | None:
        """Wait up to ``timeout`` s for the process to end by itself; its exit code or None."""
        if self._proc is None:
            return None
        try:
            return self._proc.wait(timeout)
        except subprocess.TimeoutExpired:
            return None

    @property
    def returncode(self) -> int | None:
        """Exit code of the process, None while it runs (or before start)."""
        return None if self._proc is None else self._proc.poll()

    def log(self) -> str:
        """What the process wrote on stderr (for failure reports)."""
        self._log.seek(0)
        return self._log.read().decode("utf-8", "replace")

    # -- inspection ----------------------------------------------------------------------
    def state(self) -> dict[str, object]:
        """Robot state: q, qd, robot/safety mode, runtime state, motion, watchdog, and
        ``late_ticks``: how many ticks the server ran a tick or more after they were due (their
        packages left in a burst; a client keeping the newest package skips one each)."""
        return self._request({"op": "state"})["state"]  # type: ignore[return-value]

    def events(self, since: int = 0) -> list[dict[str, object]]:
        """What happened on the controller, in order: {"t", "kind", "detail"}."""
        answer = self._request({"op": "events", "since": since})
        return answer["events"]  # type: ignore[return-value]

    def event_kinds(self) -> list[str]:
        """Just the kinds of :meth:`events`, in order."""
        return [str(e["kind"]) for e in self.events()]

    def wait_for_event(self, kind: str, timeout: float = 2.0) -> dict[str, object]:
        """The first event of ``kind``, waiting up to ``timeout`` s (FakeURError if none)."""
        deadline = time.monotonic() + timeout
        while True:
            found = [e for e in self.events() if e["kind"] == kind]
            if found:
                return found[0]
            if time.monotonic() > deadline:
                raise FakeURError(f"no {kind!r} event within {timeout:g} s")
            time.sleep(0.02)

    # -- fault injection -----------------------------------------------------------------
    def protective_stop(self, reason: str = "injected") -> None:
        """Trigger a protective stop (robot halts, program pauses)."""
        self._request({"op": "protective_stop", "value": reason})

    def unlock_protective_stop(self) -> None:
        """Clear a protective stop (the program stays paused)."""
        self._request({"op": "unlock"})

    def drop_connection(self, refuse_for: float | None = None) -> None:
        """Close every client connection and refuse new ones (for ``refuse_for`` s, None = ever)."""
        self._request({"op": "drop", "value": refuse_for})

    def freeze_data(self, on: bool = True) -> None:
        """Keep streaming, but repeat the last data package (timestamps and state stop)."""
        self._request({"op": "freeze", "value": on})

    def stall_inputs(self, on: bool = True) -> None:
        """Ignore the client's input packages (commands and watchdog kicks stop arriving)."""
        self._request({"op": "stall_inputs", "value": on})

    def set_speed_scaling(self, value: float) -> None:
        """Move the speed slider (0, 1]."""
        self._request({"op": "speed_scaling", "value": value})

    # -- control channel -----------------------------------------------------------------
    def _request(self, req: dict[str, object]) -> dict[str, object]:
        if not self.alive or self._proc is None or self._proc.stdin is None:
            raise FakeURError(f"fake UR controller is not running (exit code {self.returncode})")
        self._proc.stdin.write(json.dumps(req).encode() + b"\n")
        answer = self._read_line(self.answer_timeout)
        if not answer.get("ok"):
            raise FakeURError(f"fake UR controller refused {req}: {answer.get('error')}")
        return answer

    def _read_line(self, timeout: float) -> dict[str, object]:
        assert self._proc is not None and self._proc.stdout is not None
        fd = self._proc.stdout.fileno()
        deadline = time.monotonic() + timeout
        with selectors.DefaultSelector() as sel:
            sel.register(fd, selectors.EVENT_READ)
            while b"\n" not in self._buf:
                left = deadline - time.monotonic()
                if left <= 0 or not sel.select(left):
                    raise FakeURError(
                        f"fake UR controller did not answer within {timeout:g} s; log:\n{self.log()[-2000:]}"
                    )
                chunk = os.read(fd, 65536)
                if not chunk:
                    self._proc.wait(1.0)
                    return {"ready": False, "error": "exited", "log": self.log()[-2000:]}
                self._buf += chunk
        line, _, rest = bytes(self._buf).partition(b"\n")
        self._buf = bytearray(rest)
        return json.loads(line)
