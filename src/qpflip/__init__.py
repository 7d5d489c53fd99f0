"""qpflip: tactile/visual page flipping and shaping as a per-cycle QP servo.

Implements Guo, Jiang, Liu, "Deformation Control of a Deformable Object Based on Visual and
Tactile Feedback" with the paper's end-effector PID servo replaced by a joint-velocity QP
under joint limits. The map of the package is ``docs/design.md``.

The public API is what ``__all__`` lists; everything else is reached through its subpackage
(``qpflip.servo``, ``qpflip.control``, ``qpflip.backends``, ``qpflip.sim``, ``qpflip.vision``).
"""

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
