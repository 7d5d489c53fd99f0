"""The QP servo: kinematics, task rows, joint-limit boxes, solvers and the per-cycle QP
(docs/design.md sec. 4).

Usable on its own: it imports nothing from the control logic, the backends or the simulator.
"""

from qpflip.servo.baseline import PseudoInverseServo
from qpflip.servo.limits import JointVelocityBox, braking_velocity
from qpflip.servo.qp import QPServo, ServoDiagnostics, ServoStatus
from qpflip.servo.robot import FingerRobot
from qpflip.servo.solvers import BoxQPSolver, SolveResult, available_solvers, make_solver
from qpflip.servo.tasks import STOP, TaskReferences

__all__ = [
    "STOP",
    "BoxQPSolver",
    "FingerRobot",
    "JointVelocityBox",
    "PseudoInverseServo",
    "QPServo",
    "ServoDiagnostics",
    "ServoStatus",
    "SolveResult",
    "TaskReferences",
    "available_solvers",
    "braking_velocity",
    "make_solver",
]
