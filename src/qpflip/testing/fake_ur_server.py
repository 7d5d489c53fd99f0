"""The fake UR controller's server process: dashboard, script and RTDE ports on 127.0.0.1.

Run as ``python -m qpflip.testing.fake_ur_server '<config json>'`` (``FakeUR`` does this). One
thread, one selector loop, ticking the :class:`FakeRobot` at the controller frequency. The
parent drives it through JSON lines on stdin (requests) and stdout (answers); the process exits
on ``quit``, on stdin EOF (parent gone), when its parent changes, or after ``max_lifetime``.
"""

from __future__ import annotations

import gc
import json
import os
import selectors
import socket
import sys
import time

from qpflip.testing.fake_ur_config import DASHBOARD_PORT, LOOPBACK, RTDE_PORT, SCRIPT_PORT, FakeURConfig
from qpflip.testing.fake_ur_robot import FakeRobot
from qpflip.testing.fake_ur_sessions import RTDESession, dashboard_answer, take_program

_MAX_OUTBUF = 4 << 20
EXIT_PORTS_IN_USE = 3
_FAULTS = ("protective_stop", "unlock", "drop", "freeze", "stall_inputs", "speed_scaling")


class _Conn:
    """A client connection: socket, buffers, and for RTDE its session."""

    def __init__(self, sock: socket.socket, kind: str) -> None:
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock, self.kind = sock, kind
        self.out = bytearray()
        self.inbuf = bytearray()
        self.rtde = RTDESession() if kind == "rtde" else None


class FakeURServer:
    """All sockets and the tick loop of one fake controller."""

    def __init__(self, config: FakeURConfig) -> None:
        self.cfg = config
        self.robot = FakeRobot(config)
        self.sel = selectors.DefaultSelector()
        self.listeners: dict[int, socket.socket] = {}
        self.conns: list[_Conn] = []
        self.input_owner: dict[str, object] = {}
        self.freeze = self.stall_inputs = False
        self.reopen_at: float | None = None
        self.running = True
        # Ticks run a whole tick or more after they were due (a late wake-up of this process):
        # their packages leave in a burst with the next one's, and a client that keeps only the
        # newest package sees one skipped. Reported in the state, so that a test can tell the
        # stream's own lateness from a client that falls behind.
        self.late_ticks = 0
        self._ctrl_buf = bytearray()
        self._ppid = os.getppid()

    # -- sockets -------------------------------------------------------------------------
    def listen(self) -> None:
        """Bind the three fixed ports on 127.0.0.1 (OSError naming the port if one is taken)."""
        for port in (DASHBOARD_PORT, SCRIPT_PORT, RTDE_PORT):
            s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                s.bind((LOOPBACK, port))
            except OSError as e:
                s.close()
                self._close_listeners()
                raise OSError(e.errno, f"{LOOPBACK}:{port}: {e.strerror}") from e
            s.listen(8)
            s.setblocking(False)
            self.listeners[port] = s
            self.sel.register(s, selectors.EVENT_READ, ("listen", port))

    def _close_listeners(self) -> None:
        for s in self.listeners.values():
            self.sel.unregister(s)
            s.close()
        self.listeners.clear()

    def _accept(self, port: int) -> None:
        sock, _ = self.listeners[port].accept()
        kind = {RTDE_PORT: "rtde", DASHBOARD_PORT: "dashboard", SCRIPT_PORT: "script"}[port]
        conn = _Conn(sock, kind)
        self.conns.append(conn)
        self.sel.register(sock, selectors.EVENT_READ, ("conn", conn))
        self.robot.event("client_connected", kind)
        if kind == "dashboard":
            self._send(conn, b"Connected: Universal Robots Dashboard Server\n")

    def _drop(self, conn: _Conn, why: str) -> None:
        if conn not in self.conns:
            return
        self.conns.remove(conn)
        self.sel.unregister(conn.sock)
        conn.sock.close()
        for name in [n for n, owner in self.input_owner.items() if owner is conn.rtde]:
            del self.input_owner[name]
        self.robot.event("client_disconnected", f"{conn.kind}: {why}")

    def _send(self, conn: _Conn, data: bytes) -> None:
        conn.out += data
        if len(conn.out) > _MAX_OUTBUF:
            self._drop(conn, "client does not read")
        else:
            self._flush(conn)

    def _flush(self, conn: _Conn) -> None:
        try:
            n = conn.sock.send(conn.out)
        except BlockingIOError:
            n = 0
        except OSError as e:
            self._drop(conn, str(e))
            return
        del conn.out[:n]
        events = selectors.EVENT_READ | (selectors.EVENT_WRITE if conn.out else 0)
        self.sel.modify(conn.sock, events, ("conn", conn))

    def _on_readable(self, conn: _Conn) -> None:
        try:
            data = conn.sock.recv(65536)
        except BlockingIOError:
            return
        except OSError as e:
            self._drop(conn, str(e))
            return
        if not data:
            self._drop(conn, "closed by client")
        elif conn.rtde is not None:
            for msg_type, payload in conn.rtde.reader.feed(data):
                reply = conn.rtde.handle(
                    msg_type, payload, self.robot, self.cfg, self.input_owner, not self.stall_inputs
                )
                if reply is not None:
                    self._send(conn, reply)
        elif conn.kind == "dashboard":
            conn.inbuf += data
            while b"\n" in conn.inbuf and conn in self.conns:
                line, _, rest = bytes(conn.inbuf).partition(b"\n")
                conn.inbuf = bytearray(rest)
                cmd = line.decode("ascii", "replace").strip()
                self.robot.event("dashboard", cmd)
                answer = dashboard_answer(cmd, self.robot, self.cfg)
                self._send(conn, answer.encode() + b"\n")
                if answer == "Disconnected":
                    self._drop(conn, "quit")
        else:
            conn.inbuf += data
            program, leftover = take_program(conn.inbuf.decode("utf-8", "replace"))
            if program is not None:
                self.robot.run_script(program)
                conn.inbuf = bytearray(leftover.encode())

    # -- control channel (parent) --------------------------------------------------------
    def _on_control(self) -> None:
        data = os.read(sys.stdin.fileno(), 65536)
        if not data:
            self.running = False  # parent gone
            return
        self._ctrl_buf += data
        while b"\n" in self._ctrl_buf:
            line, _, rest = bytes(self._ctrl_buf).partition(b"\n")
            self._ctrl_buf = bytearray(rest)
            try:
                answer = self._control(json.loads(line))
            except Exception as e:  # report, never die on a bad request
                answer = {"ok": False, "error": f"{type(e).__name__}: {e}"}
            os.write(sys.stdout.fileno(), json.dumps(answer).encode() + b"\n")

    def _control(self, req: dict[str, object]) -> dict[str, object]:
        op, value, r = req.get("op"), req.get("value"), self.robot
        if op == "state":
            state = {**r.snapshot(), "late_ticks": self.late_ticks}
            return {"ok": True, "state": state, "clients": [c.kind for c in self.conns]}
        if op == "events":
            since = int(req.get("since", 0))  # type: ignore[call-overload]
            return {"ok": True, "events": r.events[since:]}
        if op == "quit":
            self.running = False
            return {"ok": True}
        if op not in _FAULTS:
            return {"ok": False, "error": f"unknown op {op!r}"}
        r.event("fault_injected", f"{op} {'' if value is None else value}".strip())
        if op == "protective_stop":
            r.protective_stop(str(value or "injected"))
        elif op == "unlock":
            r.unlock_protective_stop()
        elif op == "drop":
            for conn in list(self.conns):
                self._drop(conn, "connection dropped (fault)")
            self._close_listeners()
            refuse_for = None if value is None else float(value)  # type: ignore[arg-type]
            self.reopen_at = None if refuse_for is None else time.monotonic() + refuse_for
        elif op == "freeze":
            self.freeze = bool(value)
        elif op == "stall_inputs":
            self.stall_inputs = bool(value)
        else:
            r.speed_scaling = float(value)  # type: ignore[arg-type]
        return {"ok": True}

    # -- main loop -----------------------------------------------------------------------
    def run(self) -> None:
        """Serve until quit, parent death or the end of the lifetime."""
        self.sel.register(sys.stdin.fileno(), selectors.EVENT_READ, ("control", None))
        t0 = next_tick = next_house = time.monotonic()
        while self.running:
            for key, mask in self.sel.select(max(0.0, next_tick - time.monotonic())):
                what, obj = key.data
                if what == "listen":
                    self._accept(obj)
                elif what == "control":
                    self._on_control()
                elif obj in self.conns:
                    if mask & selectors.EVENT_WRITE:
                        self._flush(obj)
                    if mask & selectors.EVENT_READ and obj in self.conns:
                        self._on_readable(obj)
            now = time.monotonic()
            for _ in range(10):  # catch up after a late wake-up, a bounded number of ticks
                if now < next_tick:
                    break
                if now - next_tick >= self.robot.dt:
                    self.late_ticks += 1
                self._tick()
                next_tick += self.robot.dt
            next_tick = max(next_tick, now - 0.05)  # far behind (suspended): do not burst
            if now >= next_house:
                next_house = now + 0.1
                self._housekeeping(now - t0)
        for conn in list(self.conns):
            self._drop(conn, "controller shut down")
        self._close_listeners()

    def _tick(self) -> None:
        self.robot.step()
        for conn in [c for c in self.conns if c.rtde is not None]:
            package = conn.rtde.due_package(self.robot, self.freeze)  # type: ignore[union-attr]
            if package is not None:
                self._send(conn, package)

    def _housekeeping(self, age: float) -> None:
        if age > self.cfg.max_lifetime:
            self.robot.event("lifetime_exceeded", f"{age:.1f} s")
            self.running = False
        if os.getppid() != self._ppid:
            self.running = False
        if self.reopen_at is not None and time.monotonic() >= self.reopen_at:
            self.reopen_at = None
            self.listen()


def main(argv: list[str] | None = None) -> int:
    """Entry point of the server process."""
    args = sys.argv[1:] if argv is None else argv
    config = FakeURConfig.from_dict(json.loads(args[0]) if args else {})
    return serve(FakeURServer(config), config)


def serve(server: FakeURServer, config: FakeURConfig) -> int:
    """Bind ``server``'s ports, announce readiness (or the port error) as one JSON line on stdout
    for the parent process, then run it until told to stop.

    Returns:
        0 after a clean stop, ``EXIT_PORTS_IN_USE`` when a port could not be bound.
    """
    try:
        server.listen()
    except OSError as e:
        os.write(
            sys.stdout.fileno(),
            json.dumps({"ready": False, "error": "ports_in_use", "message": str(e)}).encode() + b"\n",
        )
        return EXIT_PORTS_IN_USE
    # What the imports left is the process's whole long-lived heap: collect it once and keep later
    # passes off it. A full pass over it stops the tick loop for 30-55 ms (it holds the GIL), as
    # long as the client's stale-data bound (50 ms); the ticks' own garbage is young and short-lived.
    gc.collect()
    gc.freeze()
    os.write(
        sys.stdout.fileno(),
        json.dumps({"ready": True, "pid": os.getpid(), "frequency": config.frequency}).encode() + b"\n",
    )
    server.run()
    return 0


if __name__ == "__main__":
    sys.exit(main())
