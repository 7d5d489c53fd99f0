"""Typed exceptions, one hierarchy under :class:`QpflipError`. Every error says what was wrong and
what to do about it.
"""

from __future__ import annotations

from typing import Any


class QpflipError(Exception):
    """Base class of every error raised by qpflip."""


class ConfigError(QpflipError, ValueError):
    """A configuration file or record holds a missing, malformed or inconsistent value."""


class RobotModelError(ConfigError):
    """The robot description cannot be loaded (missing URDF, unknown frame, bad limits)."""


class SolverError(QpflipError):
    """A QP solver is unknown, not installed, or failed."""


class UnknownSolverError(SolverError, ValueError):
    """The requested solver name is not available; the message lists the available ones."""


class NonFiniteInputError(QpflipError, ValueError):
    """An input (joint state, reference, sensor value) contains NaN or inf."""


class ShapeError(QpflipError, ValueError):
    """An array has the wrong shape or dtype."""


class SensorError(QpflipError):
    """A sensor frame is malformed, stale or missing."""


class BackendError(QpflipError):
    """A backend (simulator or hardware) cannot be reached or refused a command."""


# Hardware faults (UR controller over ur_rtde, XELA server over websocket; docs/hardware.md)


class URConnectionError(BackendError):
    """The controller cannot be reached, refused the connection or is not ready for remote use.

    Raised before anything was sent that could move the robot.
    """


class ControllerVersionError(URConnectionError):
    """The controller runs a software version qpflip does not support."""


class RobotFault(BackendError):
    """The rig must stop: the reason is in the message and in ``reason``.

    Attributes:
        reason: Short human-readable cause.
        status: The status sample that showed the fault, if one was read.
    """

    def __init__(self, reason: str, status: Any = None) -> None:
        super().__init__(reason)
        self.reason = reason
        self.status = status


class ProtectiveStopError(RobotFault):
    """The safety system made a protective stop (limit, collision, pendant); unlock it there."""


class SafetyStopError(RobotFault):
    """Emergency stop, safeguard stop, violation or fault: the safety system stopped the arm."""


class RobotModeError(RobotFault):
    """The arm is not in RUNNING mode (powered off, idle, booting, backdrive)."""


class ProgramStoppedError(RobotFault):
    """The ur_rtde control script no longer runs (RTDE watchdog, pendant stop, script error)."""


class ConnectionLostError(RobotFault):
    """The RTDE connection to the controller is gone."""


class StaleDataError(RobotFault):
    """The controller's timestamp stopped advancing: the streamed state is frozen."""


class CommandRejectedError(RobotFault):
    """A command was malformed or unsafe (shape, NaN, speed), or ur_rtde refused to send it."""


class XelaConnectionError(SensorError):
    """The XELA server cannot be reached, refused the connection or is not a websocket server."""


class XelaNoDataError(SensorError):
    """Connected, but no usable frame for the sensor arrived in time."""


class CameraError(SensorError):
    """A camera source failed: it cannot be opened, or it stopped delivering frames."""


class CameraOpenError(CameraError):
    """A camera source cannot be opened (no device, unreadable file or folder, unreachable URL,
    a bad ``--camera`` spec); nothing has been read from it."""


class XelaMessageError(SensorError):
    """A message from the XELA server was rejected; no frame is made from it.

    Attributes:
        seq: The message's counter when it could be read (so a rejected message is not
            also counted as a gap), else None.
    """

    reason = "malformed"

    def __init__(self, message: str, seq: int | None = None) -> None:
        super().__init__(message)
        self.seq = seq


class BadJSONError(XelaMessageError):
    """Not a JSON object (truncated, binary, not UTF-8)."""

    reason = "json"


class MissingSensorError(XelaMessageError):
    """The message has no entry for the requested sensor."""

    reason = "sensor"


class TaxelCountError(XelaMessageError):
    """The sensor does not report 16 taxels x 3 axes (not a 4x4 pad, or a cut message)."""

    reason = "taxels"


class BadValueError(XelaMessageError):
    """A count is not a 16-bit hex (or integer) value."""

    reason = "values"
