"""Typed exceptions. Every error says what was wrong and what to do about it."""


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
