"""qpflip: tactile/visual page flipping and shaping as a per-cycle QP servo.

Implements Guo, Jiang, Liu, "Deformation Control of a Deformable Object Based on Visual and
Tactile Feedback" with the paper's end-effector PID servo replaced by a joint-velocity QP
under joint limits. The map of the package is ``docs/design.md``.

The public API is what ``__all__`` lists; everything else is reached through its subpackage
(``qpflip.servo``, ``qpflip.control``, ``qpflip.backends``, ``qpflip.sim``, ``qpflip.vision``).
"""

from typing import TYPE_CHECKING

from qpflip._exports import lazy_exports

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


__getattr__, __dir__ = lazy_exports(__name__, _LAZY, _SUBMODULES)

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
