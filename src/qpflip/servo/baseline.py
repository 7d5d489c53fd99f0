r"""The paper's own servo, for comparison: PID outputs sent straight to the finger, no limits.

The paper (Fig. 3.4) maps the three PID outputs (omega_x, V_v, V_t; eq. 3-6) to an end-effector
motion and lets the robot controller execute it. Here the same :class:`~qpflip.servo.tasks.TaskReferences`
twist is mapped to joint velocities through a damped pseudo-inverse,

.. math:: \dot q = J^\top (J J^\top + \lambda^2 I)^{-1} \xi^*,

with no joint position, velocity or acceleration limit. It is what the QP replaces, and the
closed-loop tests show it breaking a joint limit where :class:`~qpflip.servo.qp.QPServo` stops at it.
"""

from __future__ import annotations

import numpy as np

from qpflip.config import RobotConfig
from qpflip.servo.robot import FingerRobot
from qpflip.servo.tasks import TaskReferences


class PseudoInverseServo:
    """Damped pseudo-inverse resolved-rate servo (the paper's servo, unconstrained).

    Args:
        config: Robot description.
        robot: Kinematics (built from ``config`` if omitted).
        damping: lambda of the damped pseudo-inverse [same units as J].
    """

    def __init__(self, config: RobotConfig, robot: FingerRobot | None = None, damping: float = 1e-3) -> None:
        self.config = config
        self.robot = robot if robot is not None else FingerRobot(config)
        self.damping_sq = damping**2
        self._xi = np.zeros(6)
        self._eye = np.eye(6)

    def step(self, q: np.ndarray, refs: TaskReferences) -> np.ndarray:
        """Joint velocities that realise the reference twist (eq. 3-6), ignoring every limit."""
        _, J = self.robot.kinematics(q)
        xi = refs.twist(self._xi)
        return J.T @ np.linalg.solve(J @ J.T + self.damping_sq * self._eye, xi)
