"""Task rows of the finger twist and their references (docs/design.md sec. 4, paper eq. 3-6).

The QP tracks a reference twist of the finger frame F, expressed in F (Pinocchio LOCAL):

    xi* = [v_x, v_y, v_z, w_x, w_y, w_z]* = [0, V_t, V_v, omega_x, 0, 0]

- ``v_y = V_t``      tangential (rubbing) motion, eq. (6) ``ds = dt V_t``;
- ``v_z = V_v``      normal motion, +z_F presses into the page, eq. (5)-(6) ``dh = dt V_v``;
- ``w_x = omega_x``  rotation in the page's cross-section plane, eq. (3)-(4) ``dalpha = dt omega_x``;
- ``v_x, w_y, w_z``  held at 0 so that the finger stays in the cross-section plane.

Sign rules (written once, here, and tested in ``tests/test_tasks.py``):

- pressing harder is ``V_v > 0`` (z_F points out of the pad into the object);
- the pad's left columns (p1..p8) sit at -y_F. A positive ``omega_x`` moves points at -y_F
  towards -z_F (out of the object), so it *unloads the left half*: ``P_dif = P_L - P_R > 0``
  is corrected by ``omega_x > 0``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from qpflip.errors import NonFiniteInputError

#: Names of the six task rows, in the order of the twist vector.
TASK_ROWS: tuple[str, ...] = ("v_x", "v_y", "v_z", "w_x", "w_y", "w_z")


@dataclass(frozen=True, slots=True)
class TaskReferences:
    """The three references the stage machine sends to the servo every cycle.

    Attributes:
        v_t: Tangential velocity V_t along +y_F [m/s] (eq. 6).
        v_v: Normal velocity V_v along +z_F, positive presses [m/s] (eq. 5).
        omega_x: Angular velocity about x_F [rad/s] (eq. 3-4).
    """

    v_t: float = 0.0
    v_v: float = 0.0
    omega_x: float = 0.0

    def is_finite(self) -> bool:
        """True when all three references are finite numbers."""
        return math.isfinite(self.v_t) and math.isfinite(self.v_v) and math.isfinite(self.omega_x)

    def twist(self, out: np.ndarray | None = None) -> np.ndarray:
        """Reference twist ``xi*`` of the finger frame in F, ``[0, V_t, V_v, omega_x, 0, 0]``.

        Args:
            out: Optional preallocated array of shape (6,) to write into (no allocation).

        Raises:
            NonFiniteInputError: if a reference is NaN or inf.
        """
        if not self.is_finite():
            raise NonFiniteInputError(
                f"task references must be finite, got V_t={self.v_t}, V_v={self.v_v}, "
                f"omega_x={self.omega_x}; check the PID inputs (tactile features) upstream"
            )
        xi = np.zeros(6) if out is None else out
        xi[0] = 0.0
        xi[1] = self.v_t
        xi[2] = self.v_v
        xi[3] = self.omega_x
        xi[4] = 0.0
        xi[5] = 0.0
        return xi


STOP = TaskReferences()
"""Zero references: hold the finger still (the servo still decelerates within its limits)."""
