"""qpflip: tactile/visual page flipping and shaping as a per-cycle QP servo.

Implements Guo, Jiang, Liu, "Deformation Control of a Deformable Object Based on Visual and
Tactile Feedback" with the paper's end-effector PID servo replaced by a joint-velocity QP
under joint limits. The map of the package is ``docs/design.md``.

The public API is what ``__all__`` lists; everything else is reached through its subpackage
(``qpflip.servo``, ``qpflip.control``, ``qpflip.backends``, ``qpflip.sim``, ``qpflip.vision``).
"""

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from qpflip.config import RobotConfig, load_robot_config
    from qpflip.errors import (
        BackendError,
        ConfigError,
        NonFiniteInputError,
        QpflipError,
        SensorError,
        ShapeError,
        SolverError,
    )
    from qpflip.servo import (
        STOP,
        FingerRobot,
        PseudoInverseServo,
        QPServo,
        ServoDiagnostics,
        ServoStatus,
        TaskReferences,
        available_solvers,
    )

# The public names, each imported from its module on first use (PEP 562): ``import qpflip`` or a
# subpackage (``qpflip.vision``, the CLI) loads neither numpy nor Pinocchio until a name that
# needs them is used. ``from qpflip import QPServo`` works as before.
_LAZY = {
    "RobotConfig": "qpflip.config",
    "load_robot_config": "qpflip.config",
    "BackendError": "qpflip.errors",
    "ConfigError": "qpflip.errors",
    "NonFiniteInputError": "qpflip.errors",
    "QpflipError": "qpflip.errors",
    "SensorError": "qpflip.errors",
    "ShapeError": "qpflip.errors",
    "SolverError": "qpflip.errors",
    "STOP": "qpflip.servo",
    "FingerRobot": "qpflip.servo",
    "PseudoInverseServo": "qpflip.servo",
    "QPServo": "qpflip.servo",
    "ServoDiagnostics": "qpflip.servo",
    "ServoStatus": "qpflip.servo",
    "TaskReferences": "qpflip.servo",
    "available_solvers": "qpflip.servo",
}


_SUBMODULES = frozenset(
    (
        "app",
        "backends",
        "config",
        "control",
        "errors",
        "servo",
        "sim",
        "tables",
        "tactile_frame",
        "testing",
        "vision",
    )
)


def __getattr__(name: str) -> Any:
    import importlib

    module = _LAZY.get(name)
    if module is None:
        if name not in _SUBMODULES:
            raise AttributeError(f"module 'qpflip' has no attribute {name!r}")
        return importlib.import_module(f"qpflip.{name}")  # ``qpflip.servo`` after ``import qpflip``
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


__version__ = "0.1.0"

__all__ = [
    "STOP",
    "BackendError",
    "ConfigError",
    "FingerRobot",
    "NonFiniteInputError",
    "PseudoInverseServo",
    "QPServo",
    "QpflipError",
    "RobotConfig",
    "SensorError",
    "ServoDiagnostics",
    "ServoStatus",
    "ShapeError",
    "SolverError",
    "TaskReferences",
    "__version__",
    "available_solvers",
    "load_robot_config",
]
