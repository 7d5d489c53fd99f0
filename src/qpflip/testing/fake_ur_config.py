"""Configuration of the fake UR controller, and the fixed addresses it serves on."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from qpflip.errors import ConfigError

#: The only address the fake ever binds.
LOOPBACK = "127.0.0.1"
#: ur_rtde 1.6.5 connects to these fixed ports (dashboard, script, RTDE).
DASHBOARD_PORT, SCRIPT_PORT, RTDE_PORT = 29999, 30003, 30004


@dataclass(frozen=True)
class FakeURConfig:
    """Configuration of the fake controller.

    Attributes:
        version: URControl version (major, minor, bugfix, build); 3.x streams at 125 Hz,
            5.x at 500 Hz (ur_rtde picks its frequency from the major version).
        q0: Initial joint positions [rad].
        q_min, q_max: Joint position box [rad]; leaving it is a protective stop.
        qd_max: Joint speed limit [rad/s]; commanding more is a protective stop.
        speed_scaling: Initial speed slider / scaling in (0, 1].
        program_stop_deceleration: Deceleration when the program ends or is stopped [rad/s^2].
        remote_control: Dashboard answer to "is in remote control".
        max_lifetime: The process exits by itself after this many seconds.
    """

    version: tuple[int, int, int, int] = (5, 11, 1, 108318)
    q0: tuple[float, ...] = (0.0, -1.5708, 1.5708, -1.5708, -1.5708, 0.0)
    q_min: tuple[float, ...] = (-2 * math.pi,) * 6
    q_max: tuple[float, ...] = (2 * math.pi,) * 6
    qd_max: float = 3.14
    speed_scaling: float = 1.0
    program_stop_deceleration: float = 4.0
    remote_control: bool = True
    max_lifetime: float = 60.0

    def __post_init__(self) -> None:
        for name in ("q0", "q_min", "q_max"):
            if len(getattr(self, name)) != 6:
                raise ConfigError(f"FakeURConfig.{name} needs 6 values")
        if any(lo >= hi for lo, hi in zip(self.q_min, self.q_max)):
            raise ConfigError("FakeURConfig: every q_min must be below q_max")
        if not 0.0 < self.speed_scaling <= 1.0:
            raise ConfigError("FakeURConfig.speed_scaling must be in (0, 1]")
        if self.max_lifetime <= 0:
            raise ConfigError("FakeURConfig.max_lifetime must be positive")

    @property
    def frequency(self) -> float:
        """Controller frequency [Hz] (125 for CB3 3.x, 500 for e-Series 5.x and later)."""
        return 125.0 if self.version[0] <= 3 else 500.0

    def to_dict(self) -> dict[str, object]:
        """JSON-ready form (passed to the server process)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, object]) -> FakeURConfig:
        """Inverse of :meth:`to_dict`."""
        fields = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
        return cls(**fields)  # type: ignore[arg-type]
