"""The QP servo: kinematics, task rows, joint-limit boxes, solvers and the per-cycle QP
(docs/design.md sec. 4).

Usable on its own: it imports nothing from the control logic, the backends or the simulator.
"""

from qpflip.servo.baseline import PseudoInverseServo
from qpflip.servo.constraints import (
    ConstraintConflict,
    ConstraintStack,
    HalfSpaceConstraint,
    ScalarConstraint,
    TiltConeConstraint,
    make_constraint,
)
from qpflip.servo.limits import BoundConstraint, JointVelocityBox, braking_velocity
from qpflip.servo.qp import QPServo, ServoDiagnostics, ServoStatus
from qpflip.servo.robot import FingerRobot
from qpflip.servo.solvers import BoxQPSolver, QPSolver, SolveResult, available_solvers, make_solver
from qpflip.servo.tasks import STOP, FingerTwistTask, RegularisationTask, Task, TaskReferences

__all__ = [
    "STOP",
    "BoundConstraint",
    "BoxQPSolver",
    "ConstraintConflict",
    "ConstraintStack",
    "FingerRobot",
    "FingerTwistTask",
    "HalfSpaceConstraint",
    "JointVelocityBox",
    "PseudoInverseServo",
    "QPServo",
    "QPSolver",
    "RegularisationTask",
    "ScalarConstraint",
    "ServoDiagnostics",
    "ServoStatus",
    "SolveResult",
    "Task",
    "TaskReferences",
    "TiltConeConstraint",
    "available_solvers",
    "braking_velocity",
    "make_constraint",
    "make_solver",
]
