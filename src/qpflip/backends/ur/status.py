"""What a UR controller reports about itself, and the typed faults qpflip derives from it.

The codes are those of the RTDE interface (``robot_mode``, ``safety_mode``, ``runtime_state``,
``safety_status_bits``). :func:`classify` turns one :class:`URStatus` sample into the fault that
must stop the servo, or None; it is pure, so the policy is tested without a robot.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

from qpflip.errors import (
    ProgramStoppedError,
    ProtectiveStopError,
    RobotFault,
    RobotModeError,
    SafetyStopError,
)


class RobotMode(IntEnum):
    """RTDE ``robot_mode``."""

    NO_CONTROLLER = -1
    DISCONNECTED = 0
    CONFIRM_SAFETY = 1
    BOOTING = 2
    POWER_OFF = 3
    POWER_ON = 4
    IDLE = 5
    BACKDRIVE = 6
    RUNNING = 7
    UPDATING_FIRMWARE = 8


class SafetyMode(IntEnum):
    """RTDE ``safety_mode``."""

    NORMAL = 1
    REDUCED = 2
    PROTECTIVE_STOP = 3
    RECOVERY = 4
    SAFEGUARD_STOP = 5
    SYSTEM_EMERGENCY_STOP = 6
    ROBOT_EMERGENCY_STOP = 7
    VIOLATION = 8
    FAULT = 9
    VALIDATE_JOINT_ID = 10
    UNDEFINED_SAFETY_MODE = 11
    AUTOMATIC_MODE_SAFEGUARD_STOP = 12
    SYSTEM_THREE_POSITION_ENABLING_STOP = 13


class RuntimeState(IntEnum):
    """RTDE ``runtime_state`` (state of the program on the controller)."""

    STOPPING = 0
    STOPPED = 1
    PLAYING = 2
    PAUSING = 3
    PAUSED = 4
    RESUMING = 5


class SafetyStatusBit(IntEnum):
    """Bit index in RTDE ``safety_status_bits``."""

    NORMAL_MODE = 0
    REDUCED_MODE = 1
    PROTECTIVE_STOPPED = 2
    RECOVERY_MODE = 3
    SAFEGUARD_STOPPED = 4
    SYSTEM_EMERGENCY_STOPPED = 5
    ROBOT_EMERGENCY_STOPPED = 6
    EMERGENCY_STOPPED = 7
    VIOLATION = 8
    FAULT = 9
    STOPPED_DUE_TO_SAFETY = 10


def _name(enum: type[IntEnum], value: int) -> str:
    try:
        return enum(value).name
    except ValueError:
        return f"unknown({value})"


@dataclass(frozen=True, slots=True)
class URStatus:
    """One sample of the controller's status, polled every cycle.

    Attributes:
        t: Controller timestamp [s] (time since the controller booted).
        robot_mode: RTDE ``robot_mode`` (:class:`RobotMode` value).
        safety_mode: RTDE ``safety_mode`` (:class:`SafetyMode` value).
        runtime_state: RTDE ``runtime_state`` (:class:`RuntimeState` value).
        safety_status_bits: RTDE ``safety_status_bits``.
        speed_scaling: Trajectory speed scaling in [0, 1] (speed slider and safety limits).
        target_speed_fraction: Speed slider position in [0, 1].
    """

    t: float
    robot_mode: int
    safety_mode: int
    runtime_state: int
    safety_status_bits: int
    speed_scaling: float
    target_speed_fraction: float

    @property
    def protective_stopped(self) -> bool:
        """Protective stop bit of ``safety_status_bits``."""
        return bool(self.safety_status_bits >> SafetyStatusBit.PROTECTIVE_STOPPED & 1)

    def describe(self) -> str:
        """One line for logs: modes by name."""
        return (
            f"robot_mode={_name(RobotMode, self.robot_mode)} "
            f"safety_mode={_name(SafetyMode, self.safety_mode)} "
            f"runtime_state={_name(RuntimeState, self.runtime_state)} "
            f"speed_scaling={self.speed_scaling:.2f}"
        )


def classify(status: URStatus, program_expected: bool) -> RobotFault | None:
    """The fault a status sample shows, or None when the servo may go on.

    Args:
        status: The sample.
        program_expected: True when the ur_rtde control script must be running (live mode).
    """
    if status.protective_stopped or status.safety_mode == SafetyMode.PROTECTIVE_STOP:
        return ProtectiveStopError("protective stop: " + status.describe(), status)
    if status.safety_mode not in (SafetyMode.NORMAL, SafetyMode.REDUCED):
        return SafetyStopError(
            f"safety stop ({_name(SafetyMode, status.safety_mode)}): " + status.describe(), status
        )
    if status.robot_mode != RobotMode.RUNNING:
        return RobotModeError(
            f"robot not running ({_name(RobotMode, status.robot_mode)}): " + status.describe(), status
        )
    if program_expected and status.runtime_state != RuntimeState.PLAYING:
        return ProgramStoppedError(
            "control script not running (stopped by the RTDE watchdog, the pendant or a script "
            "error): " + status.describe(),
            status,
        )
    return None
