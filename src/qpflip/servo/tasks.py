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
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from qpflip.config import NQ, RobotConfig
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


class Task(ABC):
    """Weighted least-squares rows of the QP cost (after Pink's and mink's ``Task``).

    A task owns ``rows`` rows of the servo's stack ``M`` so that its cost is
    ``1/2 || M_task [qd; 1] ||^2``: the first 6 columns are the weighted task matrix ``A``, the
    last is ``-b`` (the weighted reference). The servo allocates the stack once, lets every task
    write its constant entries (:meth:`setup`) and, every cycle, its changing ones (:meth:`fill`),
    then forms ``H`` and ``f`` with one Gram product (docs/servo.md, "Cost").

    The servo's step splits :meth:`fill` in two: the last column, an affine function of the state
    ``s = [q; qd_prev; V_t; V_v; omega_x; 1]`` given by :meth:`column_map` (computed with the
    joint box in one matrix-vector product), and the Jacobian part, :meth:`fill_matrix`.
    """

    rows: int = 0
    uses_jacobian: bool = True
    """Whether :meth:`fill_matrix` writes anything (the servo skips the call otherwise)."""

    @abstractmethod
    def setup(self, block: np.ndarray) -> None:
        """Write the entries that never change into ``block`` (``rows`` x 7, zeros on entry)."""

    @abstractmethod
    def fill(self, block: np.ndarray, q: np.ndarray, J: np.ndarray, refs: TaskReferences) -> None:
        """Write this cycle's entries: ``q`` (6,), F's LOCAL Jacobian ``J`` (6, 6), finite ``refs``."""

    def column_map(self) -> np.ndarray:
        """(rows, 16) matrix ``C`` with ``block[:, 6] = C @ [q; qd_prev; V_t; V_v; omega_x; 1]``:
        the last column :meth:`fill` writes, as an affine function of the state (needed by
        :class:`~qpflip.servo.qp.QPServo`; a task whose column is not affine cannot be used there)."""
        raise NotImplementedError(f"{type(self).__name__} has no affine column map")

    def fill_matrix(self, block: np.ndarray, J: np.ndarray) -> None:
        """Write this cycle's entries of the first six columns (those :meth:`fill` writes there);
        ``block`` is the one :meth:`setup` received."""
        raise NotImplementedError(f"{type(self).__name__} has no fill_matrix")


STATE_SIZE = 2 * NQ + 4
"""Length of the state vector ``[q; qd_prev; V_t; V_v; omega_x; 1]`` of :meth:`Task.column_map`."""


class FingerTwistTask(Task):
    """The six finger-twist rows ``W^(1/2) (J qd - xi*)`` (paper eq. 3-6, :meth:`TaskReferences.twist`).

    Args:
        weights: (6,) row weights ``W`` (``[servo] task_weights``).
    """

    rows = 6

    def __init__(self, weights: np.ndarray) -> None:
        sqrt_w = np.sqrt(np.asarray(weights, dtype=float))
        self.sqrt_w = np.ascontiguousarray(sqrt_w)  # (6,) W^(1/2): the compiled kernel's copy of the rows
        self._sqrt_w_col = sqrt_w[:, None]
        # W^(1/2) as a full (6, 6) array and a contiguous scratch: a ufunc writing into a strided
        # view of the stack is ~2x slower than into contiguous memory plus one strided copy.
        self._sqrt_w_full = np.repeat(self._sqrt_w_col, NQ, axis=1)
        self._scratch = np.empty((NQ, NQ))
        self._neg_sqrt_w = (-sqrt_w).tolist()

    def setup(self, block: np.ndarray) -> None:
        self._Jw = block[:, :NQ]
        self._col = block[:, NQ]

    def fill(self, block: np.ndarray, q: np.ndarray, J: np.ndarray, refs: TaskReferences) -> None:
        # xi* = [0, V_t, V_v, omega_x, 0, 0] straight into the last column (its zero rows stay zero).
        col, w = self._col, self._neg_sqrt_w
        np.multiply(J, self._sqrt_w_col, out=self._Jw)
        col[1] = w[1] * refs.v_t
        col[2] = w[2] * refs.v_v
        col[3] = w[3] * refs.omega_x

    def column_map(self) -> np.ndarray:
        C = np.zeros((self.rows, STATE_SIZE))
        for row in (1, 2, 3):  # -W^(1/2) xi*: V_t, V_v, omega_x are state entries 12, 13, 14
            C[row, 2 * NQ + row - 1] = self._neg_sqrt_w[row]
        return C

    def fill_matrix(self, block: np.ndarray, J: np.ndarray) -> None:
        # The same products as :meth:`fill` (one rounding each), into the view setup kept.
        self._Jw[...] = np.multiply(J, self._sqrt_w_full, self._scratch)


class RegularisationTask(Task):
    """Damping and posture, ``lambda/2 ||qd||^2 + rho/2 ||qd - K (q_nom - q)||^2``, as six rows
    ``c qd - (rho K / c)(q_nom - q)`` with ``c^2 = lambda + rho`` (equal up to a constant).

    Args:
        config: Robot description (``[servo] damping, posture_weight, posture_gain``, ``q_nominal``).
    """

    rows = NQ
    uses_jacobian = False

    def __init__(self, config: RobotConfig) -> None:
        s = config.servo
        self._c = float(np.sqrt(s.damping + s.posture_weight))
        self._scale = s.posture_weight * s.posture_gain / self._c
        self._offset = -self._scale * np.asarray(config.q_nominal, dtype=float)

    def setup(self, block: np.ndarray) -> None:
        block[:, :NQ] = self._c * np.eye(NQ)
        self._col = block[:, NQ]

    def fill(self, block: np.ndarray, q: np.ndarray, J: np.ndarray, refs: TaskReferences) -> None:
        np.multiply(q, self._scale, out=self._col)
        self._col += self._offset

    def column_map(self) -> np.ndarray:
        C = np.zeros((self.rows, STATE_SIZE))
        C[:, :NQ] = self._scale * np.eye(NQ)  # (rho K / c) q - (rho K / c) q_nom
        C[:, -1] = self._offset
        return C

    def fill_matrix(self, block: np.ndarray, J: np.ndarray) -> None:
        return None  # c I, written once by setup
