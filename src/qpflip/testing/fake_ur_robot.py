"""The fake controller's robot and its emulation of the ur_rtde control script.

No sockets here: :class:`FakeRobot` is stepped once per controller tick (8 ms on 3.x, 2 ms on
5.x) by the server. It reproduces what the real controller does with the script that
``RTDEControlInterface`` uploads:

- the script polls ``input_int_register_<off>`` once per tick (``sync()``). A real-time command
  (speedJ 9, servoJ 11, ...) is processed and the script answers *ready* (1) on
  ``output_int_register_<off>``; any other command is processed once, then answered *done* (2),
  and 0 (the client's "clear command") brings *ready* back. stopScript (255) ends the program.
- speedJ integrates the commanded joint velocities with the leading-axis acceleration limit;
  speedStop/stopJ decelerate to rest before answering *done*; servoJ tracks a joint target.
- setWatchdog arms the RTDE watchdog on ``input_int_register_<off>``: when no input package
  carrying it arrives within 1/min_frequency, the program is stopped (action "stop").
- leaving the joint position box or the joint speed limit raises a protective stop
  (``safety_mode`` PROTECTIVE_STOP, program PAUSED, robot halted), like the safety system.

Not modelled: moveJ/moveL, force mode, jogging and the other commands (answered *done*, logged as
``unsupported_cmd``); servoJ's gain and lookahead (the target is reached over the time
argument); dynamics, TCP pose, currents and forces (streamed as zeros).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

from qpflip.backends.ur.status import RobotMode, RuntimeState, SafetyMode, SafetyStatusBit
from qpflip.testing.fake_ur_config import FakeURConfig

CMD_SPEEDJ = 9
CMD_SERVOJ = 11
CMD_SPEED_STOP = 15
CMD_SERVO_STOP = 16
CMD_PROTECTIVE_STOP = 31
CMD_STOPL = 33
CMD_STOPJ = 34
CMD_SET_WATCHDOG = 35
CMD_STOP_SCRIPT = 255
#: Commands the 1.6.5 script treats as real-time (processed every tick, answered *ready*).
REALTIME_CMDS = frozenset({6, 9, 10, 11, 24, 25, 26, 27, 38, 58, 66, 67, 68, 69, 70, 71})
_DECELERATING = {
    CMD_SPEED_STOP: "speed_stop",
    CMD_SERVO_STOP: "servo_stop",
    CMD_STOPL: "stopl",
    CMD_STOPJ: "stopj",
}
READY, DONE = 1, 2
_SERVO_ACCELERATION = 40.0  # rad/s^2, servoJ tracking is limited only by the drives
_MAX_EVENTS = 5000


@dataclass
class _Motion:
    """What the arm is doing: idle, speed, servo, stop (answers done at rest) or halt."""

    kind: str = "idle"
    target: list[float] = field(default_factory=lambda: [0.0] * 6)
    acceleration: float = 0.0
    servo_time: float = 0.008


class FakeRobot:
    """Joint state, safety state, RTDE registers and the emulated control script."""

    def __init__(self, config: FakeURConfig) -> None:
        self.cfg = config
        self.dt = 1.0 / config.frequency
        self.t = 0.0
        self.q = list(config.q0)
        self.qd = [0.0] * 6
        self.robot_mode = RobotMode.RUNNING
        self.safety_mode = SafetyMode.NORMAL
        self.runtime_state = RuntimeState.STOPPED
        self.speed_scaling = config.speed_scaling
        self.registers: dict[str, object] = {}
        self.events: list[dict[str, object]] = []
        self.offset = 0
        self._executing = False
        self._pending_done = False
        self._motion = _Motion()
        self.watchdog_hz: float | None = None
        self._last_kick = 0.0

    # -- inputs ----------------------------------------------------------------------------
    def event(self, kind: str, detail: str = "") -> None:
        """Record something that happened (bounded log, read by the tests)."""
        if len(self.events) < _MAX_EVENTS:
            self.events.append({"t": round(self.t, 6), "kind": kind, "detail": detail})

    def on_inputs(self, values: dict[str, object]) -> None:
        """Apply one received input data package."""
        self.registers.update(values)
        if f"input_int_register_{self.offset}" in values:
            self._last_kick = self.t

    def _in_int(self, i: int) -> int:
        value = self.registers.get(f"input_int_register_{self.offset + i}", 0)
        return int(value)  # type: ignore[call-overload]

    def _in_double(self, i: int) -> float:
        value = self.registers.get(f"input_double_register_{self.offset + i}", 0.0)
        return float(value)  # type: ignore[arg-type]

    def _set_out_int(self, i: int, value: int) -> None:
        self.registers[f"output_int_register_{self.offset + i}"] = value

    # -- program life cycle ----------------------------------------------------------------
    def run_script(self, text: str) -> None:
        """A program arrived on the script port: start it if it is ur_rtde's control script."""
        name = re.search(r"^def\s+(\w+)\s*\(", text, re.M)
        if name is None or name.group(1) != "rtde_control":
            self.event("script_ignored", name.group(1) if name else "no top-level def")
            return
        off = re.search(r"global\s+reg_offset_int\s*=\s*(\d+)", text)
        self.offset = int(off.group(1)) if off else 0
        if self.safety_mode != SafetyMode.NORMAL:
            self.event("script_refused", self.safety_mode.name)
            return
        self.runtime_state = RuntimeState.PLAYING
        self._executing = self._pending_done = False
        self._motion = _Motion("halt", acceleration=self.cfg.program_stop_deceleration)
        self.watchdog_hz = None
        self._set_out_int(0, READY)
        self._set_out_int(2, -2)  # async progress: "no operation"
        self.event("script_started", f"register offset {self.offset}")

    def stop_program(self, reason: str) -> None:
        """End the program (stopScript, watchdog, dashboard stop): decelerate to rest."""
        if self.runtime_state == RuntimeState.STOPPED:
            return
        self.runtime_state = RuntimeState.STOPPED
        self.watchdog_hz = None
        self._pending_done = False
        self._motion = _Motion("halt", acceleration=self.cfg.program_stop_deceleration)
        self.event("program_stopped", reason)

    def protective_stop(self, reason: str) -> None:
        """Safety system protective stop: halt now, pause the program."""
        if self.safety_mode == SafetyMode.PROTECTIVE_STOP:
            return
        self.safety_mode = SafetyMode.PROTECTIVE_STOP
        self.qd = [0.0] * 6
        self._motion = _Motion()
        self._pending_done = False
        if self.runtime_state == RuntimeState.PLAYING:
            self.runtime_state = RuntimeState.PAUSED
        self.event("protective_stop", reason)

    def unlock_protective_stop(self) -> bool:
        """Dashboard "unlock protective stop"; the program stays paused."""
        if self.safety_mode != SafetyMode.PROTECTIVE_STOP:
            return False
        self.safety_mode = SafetyMode.NORMAL
        self.event("protective_stop_unlocked")
        return True

    # -- one tick ----------------------------------------------------------------------------
    def step(self) -> None:
        """Advance one controller tick: watchdog, script, motion, limits."""
        if self.runtime_state == RuntimeState.PLAYING:
            if self.watchdog_hz and self.t - self._last_kick > 1.0 / self.watchdog_hz:
                self.event(
                    "watchdog_fired",
                    f"no input for {self.t - self._last_kick:.3f} s (min {self.watchdog_hz:g} Hz)",
                )
                self.stop_program("watchdog")
            elif not self._pending_done:
                self._script_tick()
        self._integrate()
        self.t += self.dt

    def _script_tick(self) -> None:
        cmd = self._in_int(0)
        if cmd in REALTIME_CMDS:
            self._process(cmd)
            self._set_out_int(0, READY)
        elif cmd == 0:
            self._executing = False
            self._set_out_int(0, READY)
        elif not self._executing:
            self._executing = True
            self._process(cmd)

    def _process(self, cmd: int) -> None:
        if cmd == CMD_SPEEDJ:
            target = [self._in_double(i) for i in range(6)]
            if self._motion.kind != "speed":
                self.event("speedj_started", f"a={self._in_double(6):g}")
            self._motion = _Motion("speed", target, self._in_double(6))
        elif cmd == CMD_SERVOJ:
            target = [self._in_double(i) for i in range(6)]
            if self._motion.kind != "servo":
                self.event("servoj_started", f"t={self._in_double(8):g}")
            self._motion = _Motion("servo", target, _SERVO_ACCELERATION, max(self._in_double(8), self.dt))
        elif cmd in _DECELERATING:
            self.event(_DECELERATING[cmd], f"a={self._in_double(0):g}")
            self._motion = _Motion("stop", acceleration=max(self._in_double(0), 1e-3))
            self._pending_done = True
        elif cmd == CMD_SET_WATCHDOG:
            self.watchdog_hz = self._in_double(0) or None
            self._last_kick = self.t
            self.event("set_watchdog", f"{self._in_double(0):g} Hz")
            self._set_out_int(0, DONE)
        elif cmd == CMD_PROTECTIVE_STOP:
            self.protective_stop("triggerProtectiveStop")
        elif cmd == CMD_STOP_SCRIPT:
            self.event("stop_script")
            self.stop_program("stopScript")
        else:
            self.event("unsupported_cmd", str(cmd))
            if cmd not in REALTIME_CMDS:
                self._set_out_int(0, DONE)

    def _integrate(self) -> None:
        m = self._motion
        if m.kind == "speed":
            target = [v * self.speed_scaling for v in m.target]
        elif m.kind == "servo":
            target = [(qt - q) / m.servo_time for qt, q in zip(m.target, self.q)]
        else:
            target = [0.0] * 6
        if not all(math.isfinite(v) for v in target):
            self.event("script_error", "non-finite target")
            self.stop_program("runtime error")
            return
        if m.kind in ("speed", "servo") and max(abs(v) for v in target) > self.cfg.qd_max:
            self.protective_stop(f"joint speed limit {self.cfg.qd_max:g} rad/s")
            return
        delta = [tv - v for tv, v in zip(target, self.qd)]
        lead = max(abs(d) for d in delta)
        step = max(m.acceleration, 1e-9) * self.dt
        if lead > step:  # leading axis reaches the target at the acceleration limit
            delta = [d * step / lead for d in delta]
        self.qd = [v + d for v, d in zip(self.qd, delta)]
        self.q = [q + v * self.dt for q, v in zip(self.q, self.qd)]
        for i, (q, lo, hi) in enumerate(zip(self.q, self.cfg.q_min, self.cfg.q_max)):
            if not lo <= q <= hi:
                self.q[i] = min(max(q, lo), hi)
                self.protective_stop(f"joint {i} position limit [{lo:g}, {hi:g}] rad")
                return
        if m.kind == "stop" and lead <= step:
            self.qd = [0.0] * 6
            self._motion = _Motion()
            if self._pending_done:
                self._pending_done = False
                self._set_out_int(0, DONE)

    # -- outputs -----------------------------------------------------------------------------
    def safety_status_bits(self) -> int:
        """RTDE ``safety_status_bits`` for the current safety mode."""
        bit = {
            SafetyMode.NORMAL: SafetyStatusBit.NORMAL_MODE,
            SafetyMode.REDUCED: SafetyStatusBit.REDUCED_MODE,
            SafetyMode.PROTECTIVE_STOP: SafetyStatusBit.PROTECTIVE_STOPPED,
            SafetyMode.SAFEGUARD_STOP: SafetyStatusBit.SAFEGUARD_STOPPED,
            SafetyMode.FAULT: SafetyStatusBit.FAULT,
            SafetyMode.VIOLATION: SafetyStatusBit.VIOLATION,
        }.get(self.safety_mode)
        return 0 if bit is None else 1 << int(bit)

    def value(self, name: str, default: object) -> object:
        """Current value of an RTDE output variable (``default`` for those not modelled)."""
        if name in ("actual_q", "target_q"):
            return tuple(self.q)
        if name in ("actual_qd", "target_qd"):
            return tuple(self.qd)
        scalars: dict[str, object] = {
            "timestamp": self.t,
            "robot_mode": int(self.robot_mode),
            "safety_mode": int(self.safety_mode),
            "safety_status": int(self.safety_mode),
            "runtime_state": int(self.runtime_state),
            "speed_scaling": self.speed_scaling,
            "target_speed_fraction": self.speed_scaling,
            "robot_status_bits": 1 | (2 if self.runtime_state == RuntimeState.PLAYING else 0),
            "safety_status_bits": self.safety_status_bits(),
        }
        if name in scalars:
            return scalars[name]
        return self.registers.get(name, default)

    def snapshot(self) -> dict[str, object]:
        """State summary for the test's control channel."""
        return {
            "t": self.t,
            "q": list(self.q),
            "qd": list(self.qd),
            "robot_mode": self.robot_mode.name,
            "safety_mode": self.safety_mode.name,
            "runtime_state": self.runtime_state.name,
            "motion": self._motion.kind,
            "speed_scaling": self.speed_scaling,
            "watchdog_hz": self.watchdog_hz,
            "register_offset": self.offset,
        }
