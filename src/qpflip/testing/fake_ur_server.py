"""The fake UR controller's server process: dashboard, script and RTDE ports on 127.0.0.1.

Run as ``python -m qpflip.testing.fake_ur_server '<config json>'`` (``FakeUR`` does this). One
thread, one selector loop, ticking the :class:`FakeRobot` at the controller frequency. The
parent drives it through JSON lines on stdin (requests) and stdout (answers); the process exits
on ``quit``, on stdin EOF (parent gone), when its parent changes, or after ``max_lifetime``.
"""

from __future__ import annotations

import json
import os
import selectors
import socket
import struct
import sys
import time

from . import fake_ur_protocol as rtde
from .fake_ur_robot import FakeRobot, FakeURConfig
from ..backends.ur_status import RuntimeState, SafetyMode

LOOPBACK = "127.0.0.1"
DASHBOARD_PORT, SCRIPT_PORT, RTDE_PORT = 29999, 30003, 30004
_MAX_OUTBUF = 4 << 20
EXIT_PORTS_IN_USE = 3


class _Conn:
    """A client connection with an output buffer."""

    def __init__(self, sock: socket.socket, kind: str) -> None:
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock, self.kind = sock, kind
        self.out = bytearray()
        self.inbuf = bytearray()


class _RTDESession(_Conn):
    def __init__(self, sock: socket.socket) -> None:
        super().__init__(sock, "rtde")
        self.reader = rtde.FrameReader()
        self.output: rtde.Recipe | None = None
        self.period = 0.0
        self.started = False
        self.next_send = 0.0
        self.frozen: bytes | None = None
        self.inputs: dict[int, rtde.Recipe] = {}


class FakeURServer:
    """All sockets and the tick loop of one fake controller."""

    def __init__(self, config: FakeURConfig) -> None:
        self.cfg = config
        self.robot = FakeRobot(config)
        self.sel = selectors.DefaultSelector()
        self.listeners: dict[int, socket.socket] = {}
        self.conns: list[_Conn] = []
        self.input_owner: dict[str, _RTDESession] = {}
        self.freeze = self.stall_inputs = False
        self.reopen_at: float | None = None
        self.running = True
        self._ctrl_buf = bytearray()
        self._ppid = os.getppid()

    # -- sockets -------------------------------------------------------------------------
    def listen(self) -> None:
        """Bind the three fixed ports on 127.0.0.1 (OSError if one is taken)."""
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
        conn: _Conn = _RTDESession(sock) if port == RTDE_PORT else _Conn(
            sock, "dashboard" if port == DASHBOARD_PORT else "script")
        self.conns.append(conn)
        self.sel.register(sock, selectors.EVENT_READ, ("conn", conn))
        self.robot.event("client_connected", conn.kind)
        if conn.kind == "dashboard":
            self._send(conn, b"Connected: Universal Robots Dashboard Server\n")

    def _drop(self, conn: _Conn, why: str) -> None:
        if conn not in self.conns:
            return
        self.conns.remove(conn)
        self.sel.unregister(conn.sock)
        conn.sock.close()
        for name in [n for n, owner in self.input_owner.items() if owner is conn]:
            del self.input_owner[name]
        self.robot.event("client_disconnected", f"{conn.kind}: {why}")

    def _send(self, conn: _Conn, data: bytes) -> None:
        conn.out += data
        if len(conn.out) > _MAX_OUTBUF:
            self._drop(conn, "client does not read")
            return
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
            return
        if isinstance(conn, _RTDESession):
            for msg_type, payload in conn.reader.feed(data):
                self._on_rtde(conn, msg_type, payload)
        else:
            conn.inbuf += data
            (self._on_dashboard if conn.kind == "dashboard" else self._on_script)(conn)

    # -- RTDE ----------------------------------------------------------------------------
    def _on_rtde(self, s: _RTDESession, msg_type: int, payload: bytes) -> None:
        if msg_type == rtde.DATA_PACKAGE:
            recipe = s.inputs.get(payload[0]) if payload else None
            if recipe is None or len(payload) != recipe.layout.size:
                self.robot.event("bad_input_package", f"{len(payload)} bytes")
            elif not self.stall_inputs:
                self.robot.on_inputs(recipe.unpack(payload))
            return
        if msg_type == rtde.REQUEST_PROTOCOL_VERSION:
            (version,) = struct.unpack(">H", payload[:2])
            reply = struct.pack(">B", version in (1, 2))
        elif msg_type == rtde.GET_URCONTROL_VERSION:
            reply = struct.pack(">4I", *self.cfg.version)
        elif msg_type == rtde.SETUP_OUTPUTS:
            reply = self._setup_outputs(s, payload)
        elif msg_type == rtde.SETUP_INPUTS:
            reply = self._setup_inputs(s, rtde.split_names(payload))
        elif msg_type == rtde.START:
            s.started, s.next_send = True, self.robot.t
            reply = b"\x01"
        elif msg_type == rtde.PAUSE:
            s.started = False
            reply = b"\x01"
        else:
            self.robot.event("unknown_rtde_message", chr(msg_type))
            return
        self._send(s, rtde.frame(msg_type, reply))

    def _setup_outputs(self, s: _RTDESession, payload: bytes) -> bytes:
        (freq,) = struct.unpack(">d", payload[:8])
        names = rtde.split_names(payload[8:])
        version = (self.cfg.version[0], self.cfg.version[1])
        types = [rtde.output_type(n, version) for n in names]
        ok = "NOT_FOUND" not in types and names
        if ok:
            s.output = rtde.Recipe(1, tuple(names), tuple(types))
            s.period = 1.0 / min(max(freq, 1.0), self.cfg.frequency)
        self.robot.event("rtde_outputs", f"{len(names)} variables at {freq:g} Hz"
                         + ("" if ok else ": " + ",".join(types)))
        return bytes([1 if ok else 0]) + ",".join(types).encode()

    def _setup_inputs(self, s: _RTDESession, names: list[str]) -> bytes:
        types = []
        for n in names:
            owner = self.input_owner.get(n)
            types.append("IN_USE" if owner not in (None, s) else rtde.input_type(n))
        if not names or {"IN_USE", "NOT_FOUND"} & set(types):
            self.robot.event("rtde_inputs_refused", ",".join(types))
            return b"\x00" + ",".join(types).encode()
        recipe_id = len(s.inputs) + 1
        s.inputs[recipe_id] = rtde.Recipe(recipe_id, tuple(names), tuple(types))
        self.input_owner.update({n: s for n in names})
        return bytes([recipe_id]) + ",".join(types).encode()

    def _stream(self) -> None:
        for s in [c for c in self.conns if isinstance(c, _RTDESession)]:
            if not (s.started and s.output) or self.robot.t + 1e-9 < s.next_send:
                continue
            s.next_send += s.period
            if self.freeze and s.frozen is not None:
                payload = s.frozen
            else:
                r = s.output
                payload = r.pack([self.robot.value(n, rtde.default_value(t))
                                  for n, t in zip(r.names, r.types)])
                s.frozen = payload if self.freeze else None
            self._send(s, rtde.frame(rtde.DATA_PACKAGE, payload))

    # -- dashboard and script ------------------------------------------------------------
    def _on_dashboard(self, conn: _Conn) -> None:
        while b"\n" in conn.inbuf:
            line, _, rest = bytes(conn.inbuf).partition(b"\n")
            conn.inbuf = bytearray(rest)
            cmd = line.decode("ascii", "replace").strip()
            self.robot.event("dashboard", cmd)
            answer = self._dashboard_answer(cmd)
            self._send(conn, answer.encode() + b"\n")
            if answer == "Disconnected":
                self._drop(conn, "quit")
                return

    def _dashboard_answer(self, cmd: str) -> str:
        r, (major, minor) = self.robot, self.cfg.version[:2]
        modern = major >= 5 and (major, minor) >= (5, 6)
        fixed = {
            "PolyscopeVersion": "URSoftware {}.{}.{}.{} (Jan 01 2024)".format(*self.cfg.version),
            "robotmode": f"Robotmode: {r.robot_mode.name}",
            "safetymode": f"Safetymode: {r.safety_mode.name}",
            "safetystatus": f"Safetystatus: {r.safety_mode.name}",
            "programState": f"{r.runtime_state.name} <unnamed>",
            "running": f"Program running: {str(r.runtime_state == RuntimeState.PLAYING).lower()}",
            "get robot model": "UR5", "close popup": "closing popup",
            "close safety popup": "closing safety popup", "power on": "Powering on",
            "brake release": "Brake releasing", "quit": "Disconnected",
        }
        if modern:
            fixed["get serial number"] = "20235500001"
            fixed["is in remote control"] = str(self.cfg.remote_control).lower()
        if cmd in fixed:
            return fixed[cmd]
        if cmd == "stop":
            r.stop_program("dashboard stop")
            return "Stopped"
        if cmd == "pause" and r.runtime_state == RuntimeState.PLAYING:
            r.runtime_state = RuntimeState.PAUSED
            return "Pausing program"
        if cmd == "play" and r.runtime_state == RuntimeState.PAUSED \
                and r.safety_mode == SafetyMode.NORMAL:
            r.runtime_state = RuntimeState.PLAYING
            return "Starting program"
        if cmd == "unlock protective stop":
            return "Protective stop releasing" if r.unlock_protective_stop() \
                else "Robot is not in protective stop"
        if cmd in ("play", "pause"):
            return f"Failed to execute: {cmd}"
        return f"could not understand: '{cmd}'"

    def _on_script(self, conn: _Conn) -> None:
        text = conn.inbuf.decode("utf-8", "replace")
        lines = text.splitlines(keepends=True)
        start = None
        for i, line in enumerate(lines):
            if line.startswith("def "):
                start = i
            elif line.rstrip() == "end" and start is not None:
                self.robot.run_script("".join(lines[start:i + 1]))
                conn.inbuf = bytearray("".join(lines[i + 1:]).encode())
                return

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
        op, r = req.get("op"), self.robot
        if op == "state":
            return {"ok": True, "state": r.snapshot(), "clients": [c.kind for c in self.conns]}
        if op == "events":
            return {"ok": True, "events": r.events[int(req.get("since", 0)):]}  # type: ignore[arg-type]
        if op not in ("protective_stop", "unlock", "drop", "freeze", "stall_inputs",
                      "speed_scaling", "quit"):
            return {"ok": False, "error": f"unknown op {op!r}"}
        r.event("fault_injected" if op != "quit" else "quit", f"{op} {req.get('value', '')}")
        if op == "protective_stop":
            r.protective_stop(str(req.get("value", "injected")))
        elif op == "unlock":
            r.unlock_protective_stop()
        elif op == "drop":
            for conn in list(self.conns):
                self._drop(conn, "connection dropped (fault)")
            self._close_listeners()
            refuse = req.get("value")
            self.reopen_at = None if refuse is None else time.monotonic() + float(refuse)  # type: ignore[arg-type]
        elif op == "freeze":
            self.freeze = bool(req.get("value", True))
        elif op == "stall_inputs":
            self.stall_inputs = bool(req.get("value", True))
        elif op == "speed_scaling":
            r.speed_scaling = float(req["value"])  # type: ignore[arg-type]
        else:
            self.running = False
        return {"ok": True}

    # -- main loop -----------------------------------------------------------------------
    def run(self) -> None:
        """Serve until quit, parent death or the end of the lifetime."""
        self.sel.register(sys.stdin.fileno(), selectors.EVENT_READ, ("control", None))
        t0 = time.monotonic()
        next_tick = t0
        next_house = t0
        while self.running:
            for key, mask in self.sel.select(max(0.0, next_tick - time.monotonic())):
                what, obj = key.data
                if what == "listen":
                    self._accept(obj)
                elif what == "control":
                    self._on_control()
                elif mask & selectors.EVENT_WRITE and obj in self.conns:
                    self._flush(obj)
                if what == "conn" and mask & selectors.EVENT_READ and obj in self.conns:
                    self._on_readable(obj)
            now = time.monotonic()
            for _ in range(10):
                if now < next_tick:
                    break
                self.robot.step()
                self._stream()
                next_tick += self.robot.dt
            next_tick = max(next_tick, now - 0.05)  # far behind (suspended): do not burst
            if now >= next_house:
                next_house = now + 0.1
                self._housekeeping(now - t0)
        for conn in list(self.conns):
            self._drop(conn, "controller shut down")
        self._close_listeners()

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
    server = FakeURServer(config)
    try:
        server.listen()
    except OSError as e:
        os.write(sys.stdout.fileno(), json.dumps(
            {"ready": False, "error": "ports_in_use", "message": str(e)}).encode() + b"\n")
        return EXIT_PORTS_IN_USE
    os.write(sys.stdout.fileno(), json.dumps(
        {"ready": True, "pid": os.getpid(), "frequency": config.frequency}).encode() + b"\n")
    server.run()
    return 0


if __name__ == "__main__":
    sys.exit(main())
