"""What each port of the fake controller speaks: RTDE sessions, dashboard lines, script programs.

No sockets here: the server feeds bytes in and sends what comes out.

- RTDE (30004): ``V``/``v`` version handshake, output recipe (``O``, streamed at the requested
  frequency up to the controller's), input recipes (``I``, each input variable owned by one
  client: another gets ``IN_USE``), ``S``/``P``, input data packages to the robot's registers.
- Dashboard (29999): the text commands ur_rtde and operators use (see :func:`dashboard_answer`).
- Script (30003): a top-level ``def name(): ... end`` program is handed to the robot to run.
"""

from __future__ import annotations

import struct

from qpflip.backends.ur.status import RuntimeState, SafetyMode
from qpflip.testing import fake_ur_protocol as rtde
from qpflip.testing.fake_ur_config import FakeURConfig
from qpflip.testing.fake_ur_robot import FakeRobot


class RTDESession:
    """One RTDE client: its recipes and streaming state."""

    def __init__(self) -> None:
        self.reader = rtde.FrameReader()
        self.output: rtde.Recipe | None = None
        self.period = 0.0
        self.started = False
        self.next_send = 0.0
        self.frozen: bytes | None = None
        self.inputs: dict[int, rtde.Recipe] = {}

    def handle(
        self,
        msg_type: int,
        payload: bytes,
        robot: FakeRobot,
        cfg: FakeURConfig,
        owners: dict[str, object],
        accept_inputs: bool,
    ) -> bytes | None:
        """Process one client message; return the reply message, if any.

        ``owners`` maps input variable names to the session that set them up (shared by all
        sessions of the controller); ``accept_inputs`` False drops input packages (fault).
        """
        if msg_type == rtde.DATA_PACKAGE:
            recipe = self.inputs.get(payload[0]) if payload else None
            if recipe is None or len(payload) != recipe.layout.size:
                robot.event("bad_input_package", f"{len(payload)} bytes")
            elif accept_inputs:
                robot.on_inputs(recipe.unpack(payload))
            return None
        if msg_type == rtde.REQUEST_PROTOCOL_VERSION:
            (version,) = struct.unpack(">H", payload[:2])
            reply = struct.pack(">B", version in (1, 2))
        elif msg_type == rtde.GET_URCONTROL_VERSION:
            reply = struct.pack(">4I", *cfg.version)
        elif msg_type == rtde.SETUP_OUTPUTS:
            reply = self._setup_outputs(payload, robot, cfg)
        elif msg_type == rtde.SETUP_INPUTS:
            reply = self._setup_inputs(rtde.split_names(payload), robot, owners)
        elif msg_type in (rtde.START, rtde.PAUSE):
            self.started, self.next_send = msg_type == rtde.START, robot.t
            reply = b"\x01"
        else:
            robot.event("unknown_rtde_message", chr(msg_type))
            return None
        return rtde.frame(msg_type, reply)

    def _setup_outputs(self, payload: bytes, robot: FakeRobot, cfg: FakeURConfig) -> bytes:
        (freq,) = struct.unpack(">d", payload[:8])
        names = rtde.split_names(payload[8:])
        types = [rtde.output_type(n, (cfg.version[0], cfg.version[1])) for n in names]
        ok = bool(names) and "NOT_FOUND" not in types
        if ok:
            self.output = rtde.Recipe(1, tuple(names), tuple(types))
            self.period = 1.0 / min(max(freq, 1.0), cfg.frequency)
        robot.event(
            "rtde_outputs", f"{len(names)} variables at {freq:g} Hz" + ("" if ok else ": " + ",".join(types))
        )
        return bytes([1 if ok else 0]) + ",".join(types).encode()

    def _setup_inputs(self, names: list[str], robot: FakeRobot, owners: dict[str, object]) -> bytes:
        types = [("IN_USE" if owners.get(n, self) is not self else rtde.input_type(n)) for n in names]
        if not names or {"IN_USE", "NOT_FOUND"} & set(types):
            robot.event("rtde_inputs_refused", ",".join(types))
            return b"\x00" + ",".join(types).encode()
        recipe_id = len(self.inputs) + 1
        self.inputs[recipe_id] = rtde.Recipe(recipe_id, tuple(names), tuple(types))
        owners.update({n: self for n in names})
        return bytes([recipe_id]) + ",".join(types).encode()

    def due_package(self, robot: FakeRobot, freeze: bool) -> bytes | None:
        """The data package to stream now, or None (not started, or not due this tick).

        With ``freeze`` the last package is repeated: timestamp and state stop changing.
        """
        if not (self.started and self.output) or robot.t + 1e-9 < self.next_send:
            return None
        self.next_send += self.period
        if freeze and self.frozen is not None:
            payload = self.frozen
        else:
            r = self.output
            payload = r.pack([robot.value(n, rtde.default_value(t)) for n, t in zip(r.names, r.types)])
            self.frozen = payload if freeze else None
        return rtde.frame(rtde.DATA_PACKAGE, payload)


def dashboard_answer(cmd: str, robot: FakeRobot, cfg: FakeURConfig) -> str:
    """The dashboard server's one-line answer to ``cmd`` (and its effect on the robot)."""
    major, minor = cfg.version[:2]
    fixed = {
        "PolyscopeVersion": "URSoftware {}.{}.{}.{} (Jan 01 2024)".format(*cfg.version),
        "robotmode": f"Robotmode: {robot.robot_mode.name}",
        "safetymode": f"Safetymode: {robot.safety_mode.name}",
        "safetystatus": f"Safetystatus: {robot.safety_mode.name}",
        "programState": f"{robot.runtime_state.name} <unnamed>",
        "running": "Program running: " + str(robot.runtime_state == RuntimeState.PLAYING).lower(),
        "get robot model": "UR5",
        "close popup": "closing popup",
        "close safety popup": "closing safety popup",
        "power on": "Powering on",
        "brake release": "Brake releasing",
        "quit": "Disconnected",
    }
    if major == 5 and minor >= 6:  # commands added in PolyScope 5.6
        fixed["get serial number"] = "20235500001"
        fixed["is in remote control"] = str(cfg.remote_control).lower()
    if cmd in fixed:
        return fixed[cmd]
    if cmd == "stop":
        robot.stop_program("dashboard stop")
        return "Stopped"
    if cmd == "pause" and robot.runtime_state == RuntimeState.PLAYING:
        robot.runtime_state = RuntimeState.PAUSED
        return "Pausing program"
    if (
        cmd == "play"
        and robot.runtime_state == RuntimeState.PAUSED
        and robot.safety_mode == SafetyMode.NORMAL
    ):
        robot.runtime_state = RuntimeState.PLAYING
        return "Starting program"
    if cmd == "unlock protective stop":
        return (
            "Protective stop releasing"
            if robot.unlock_protective_stop()
            else "Robot is not in protective stop"
        )
    if cmd in ("play", "pause"):
        return f"Failed to execute: {cmd}"
    return f"could not understand: '{cmd}'"


def take_program(text: str) -> tuple[str | None, str]:
    """Split the first complete top-level ``def ...: ... end`` program off ``text``.

    Returns (program or None if not complete yet, the text left after it).
    """
    lines = text.splitlines(keepends=True)
    start = None
    for i, line in enumerate(lines):
        if line.startswith("def "):
            start = i
        elif line.rstrip() == "end" and start is not None:
            return "".join(lines[start : i + 1]), "".join(lines[i + 1 :])
    return None, text
