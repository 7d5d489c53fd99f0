r"""QPServo: the paper's three decoupled objectives as one small QP per cycle (docs/design.md sec. 4).

Decision variable: joint velocities :math:`\dot q \in \mathbb{R}^6`. With the finger Jacobian
``J`` (LOCAL, rows [v; w] in F), the task twist ``xi* = [0, V_t, V_v, omega_x, 0, 0]`` of
:mod:`qpflip.servo.tasks` (paper eq. 3-6), per-row weights ``W``, damping ``lambda``, posture weight
``rho`` and gain ``K``:

.. math::
    \min_{\dot q}\ \tfrac12 \| W^{1/2}(J\dot q - \xi^*) \|^2 + \tfrac{\lambda}{2}\|\dot q\|^2
        + \tfrac{\rho}{2}\|\dot q - K(q_{nom} - q)\|^2
    \quad \text{s.t.}\quad lb \le \dot q \le ub,

i.e. ``H = J' W J + (lambda + rho) I`` and ``f = -(J' W xi* + rho K (q_nom - q))``, with the box of
:mod:`qpflip.servo.limits`. H and f are built in preallocated buffers without Python loops; the solver
object persists across cycles. After the solve the command is projected onto the box, so a
solver's tolerance (OSQP's ADMM) can never leak into a limit violation.

Non-finite inputs (documented behaviour):

- ``q`` or ``qd_prev`` not finite -> :class:`NonFiniteInputError`; no command is produced, and the
  caller must stop the rig (the controller calls ``Backend.stop()``).
- a non-finite *reference* -> it is replaced by zero (hold still), the command decelerates within
  the limits, and ``diagnostics.status == "nonfinite_reference"``.
- a failed solve -> the box point closest to zero velocity (the hardest allowed deceleration),
  ``status == "solver_failed"``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from qpflip.config import NQ, RobotConfig
from qpflip.errors import ShapeError
from qpflip.servo.limits import JointVelocityBox
from qpflip.servo.robot import FingerRobot
from qpflip.servo.solvers import BoxQPSolver, make_solver
from qpflip.servo.tasks import STOP, TaskReferences


class ServoStatus(StrEnum):
    """How a servo step ended (compares equal to its string value)."""

    OK = "ok"
    NONFINITE_REFERENCE = "nonfinite_reference"  # a reference was NaN/inf: replaced by STOP
    SOLVER_FAILED = "solver_failed"  # the solver failed: hardest allowed deceleration
    CONFLICT = "conflict"  # the limit boxes did not intersect: resolved by priority


@dataclass(slots=True)
class ServoDiagnostics:
    """What one servo step did. ``residual`` and ``binding`` are computed on request.

    Attributes:
        status: A :class:`ServoStatus` (``"ok"``, ``"nonfinite_reference"``,
            ``"solver_failed"`` or ``"conflict"``).
        solver: Solver name.
        solve_time: The solver call alone [s].
        step_time: The whole step: kinematics + limits + QP build + solve [s].
        iterations: Solver iterations (-1 if unknown).
        conflict: (6,) joints whose limit boxes did not intersect.
    """

    status: ServoStatus
    solver: str
    solve_time: float
    step_time: float
    iterations: int
    conflict: np.ndarray
    _J: np.ndarray = field(repr=False)
    _refs: TaskReferences = field(repr=False)
    _qd: np.ndarray = field(repr=False)
    _q: np.ndarray = field(repr=False)
    _qd_prev: np.ndarray = field(repr=False)
    _lb: np.ndarray = field(repr=False)
    _ub: np.ndarray = field(repr=False)
    _box: JointVelocityBox = field(repr=False)

    @property
    def residual(self) -> np.ndarray:
        """(6,) task residual ``J qd - xi*`` in F: [v_x, v_y, v_z, w_x, w_y, w_z]."""
        return self._J @ self._qd - self._refs.twist()

    @property
    def binding(self) -> list[str]:
        """Per joint: ``""`` or ``"<lower|upper>:<velocity|acceleration|position|conflict>"``."""
        return self._box.explain(self._q, self._qd_prev, self._qd, self._lb, self._ub, self.conflict)


def _as_vector(name: str, x: np.ndarray) -> np.ndarray:
    if type(x) is not np.ndarray or x.dtype != np.float64:
        x = np.asarray(x, dtype=float)
    if x.shape != (NQ,):
        raise ShapeError(f"{name} must have shape ({NQ},), got {x.shape}")
    return x


class QPServo:
    """Per-cycle joint-velocity QP tracking the finger twist under joint limits.

    Args:
        config: Robot description (limits, weights, period, solver name).
        robot: Kinematics to use (built from ``config`` if omitted).
        solver: Solver name overriding ``config.servo.solver``.
    """

    def __init__(
        self, config: RobotConfig, robot: FingerRobot | None = None, solver: str | None = None
    ) -> None:
        self.config = config
        self.robot = robot if robot is not None else FingerRobot(config)
        self.dt = config.period
        self.box = JointVelocityBox(config.limits, self.dt)
        self.solver: BoxQPSolver = make_solver(solver or config.servo.solver, NQ)
        s = config.servo
        sqrt_w = np.sqrt(np.asarray(s.task_weights, dtype=float))
        self._sqrt_w_col = sqrt_w[:, None]
        self._neg_sqrt_w = (-sqrt_w).tolist()
        # The QP as one least-squares stack: cost = 1/2 || M [qd; 1] ||^2 + const with
        #   M = [ W^(1/2) J     | -W^(1/2) xi             ]   (6 task rows)
        #       [ c I           | -(rho K / c)(q_nom - q) ]   (6 regularisation rows, c^2 = lambda + rho)
        # so that G = M'M holds H = G[:6, :6] and f = G[:6, 6] after one Gram product.
        c = np.sqrt(s.damping + s.posture_weight)
        self._M = np.zeros((12, NQ + 1))
        self._M[6:, :NQ] = c * np.eye(NQ)
        self._Jw = self._M[:6, :NQ]
        self._xi_col = self._M[:6, NQ]
        self._posture_col = self._M[6:, NQ]
        self._posture_scale = s.posture_weight * s.posture_gain / c
        self._posture_offset = -self._posture_scale * np.asarray(config.q_nominal, dtype=float)
        self._G = np.empty((NQ + 1, NQ + 1))
        self._H = self._G[:NQ, :NQ]  # views: the solver wrappers that need contiguous data copy them
        self._f = self._G[:NQ, NQ]
        self._no_conflict = np.zeros(NQ, dtype=bool)
        self._no_conflict.setflags(write=False)

    def build(self, q: np.ndarray, J: np.ndarray, refs: TaskReferences) -> tuple[np.ndarray, np.ndarray]:
        """Cost ``(H, f)`` of the QP at ``q`` for Jacobian ``J`` and finite references (owned buffers).

        ``H = J'WJ + (lambda + rho) I`` and ``f = -J'W xi* - rho K (q_nom - q)``, from one Gram
        product; ``xi* = [0, V_t, V_v, omega_x, 0, 0]`` (:meth:`TaskReferences.twist`) is written
        straight into the stack's last column (its zero rows stay zero).
        """
        M, col, w = self._M, self._xi_col, self._neg_sqrt_w
        np.multiply(J, self._sqrt_w_col, out=self._Jw)
        col[1] = w[1] * refs.v_t
        col[2] = w[2] * refs.v_v
        col[3] = w[3] * refs.omega_x
        np.multiply(q, self._posture_scale, out=self._posture_col)
        self._posture_col += self._posture_offset
        M.T.dot(M, out=self._G)  # the Gram product of np.matmul (same values), less call overhead
        return self._H, self._f

    def step(
        self, q: np.ndarray, qd_prev: np.ndarray, refs: TaskReferences, jacobian: np.ndarray | None = None
    ) -> tuple[np.ndarray, ServoDiagnostics]:
        """One cycle: kinematics, limit box, QP build and solve.

        Args:
            q: (6,) measured joint positions [rad].
            qd_prev: (6,) the previous velocity *command* [rad/s] (zeros at start from rest).
            refs: Task references (V_t, V_v, omega_x) from the stage machine.
            jacobian: F's LOCAL Jacobian at ``q`` if the caller already computed it this cycle
                (``robot.kinematics(q)``), to skip a second kinematics pass.

        Returns:
            ``(qd, diagnostics)``: a new (6,) command that respects the velocity and acceleration
            caps and, integrated over one period, the position limits with margin (module doc).

        Raises:
            ShapeError: wrong shapes. NonFiniteInputError: non-finite ``q`` or ``qd_prev``.
        """
        t0 = time.perf_counter_ns()
        q = _as_vector("q", q)
        qd_prev = _as_vector("qd_prev", qd_prev)
        lb, ub = self.box.compute(q, qd_prev)  # raises NonFiniteInputError on NaN/inf state
        status = ServoStatus.OK
        if not refs.is_finite():
            refs, status = STOP, ServoStatus.NONFINITE_REFERENCE
        J = self.robot.jacobian_unchecked(q) if jacobian is None else jacobian
        H, f = self.build(q, J, refs)
        result = self.solver.solve(H, f, lb, ub)
        if result.ok:  # project onto the box: no solver tolerance can leak into a violation
            qd = np.maximum(result.x, lb)
            if status is ServoStatus.OK and self.box.any_conflict:
                status = ServoStatus.CONFLICT
        else:  # the box point closest to rest: the hardest allowed deceleration
            qd = np.maximum(0.0, lb)
            status = ServoStatus.SOLVER_FAILED
        np.minimum(qd, ub, out=qd)
        step_time = (time.perf_counter_ns() - t0) * 1e-9
        lb_copy, ub_copy = self.box.copy_bounds()
        diag = ServoDiagnostics(
            status=status,
            solver=self.solver.name,
            solve_time=result.solve_time,
            step_time=step_time,
            iterations=result.iterations,
            conflict=self.box.conflict.copy() if self.box.any_conflict else self._no_conflict,
            _J=J,
            _refs=refs,
            _qd=qd,
            _q=q,
            _qd_prev=qd_prev,
            _lb=lb_copy,
            _ub=ub_copy,
            _box=self.box,
        )
        return qd, diag
