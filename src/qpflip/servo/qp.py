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
:mod:`qpflip.servo.limits`. The cost is the sum of the :class:`~qpflip.servo.tasks.Task` objects'
rows (the finger twist, then damping and posture); the constraints are the
:class:`~qpflip.servo.limits.JointVelocityBox` (bounds) and the Cartesian constraints of the robot
file (:mod:`qpflip.servo.constraints`, inequality rows ``G qd <= h``). When no row can bind (no
Cartesian constraint configured, or all far away) the servo solves the box QP exactly as before;
otherwise the QP with rows. H and f are built in preallocated buffers without Python loops; the
solver object persists across cycles. The step's array work runs in the compiled kernel
``qpflip.servo._kernel`` where it was built (``compiled``; the same bits as the pure-Python path,
tests/test_servo_kernel.py; docs/design.md sec. 4). After the solve the command is projected
onto the box, so a solver's tolerance (OSQP's ADMM) can never leak into a limit violation.

Non-finite inputs (documented behaviour):

- ``q`` or ``qd_prev`` not finite -> :class:`NonFiniteInputError`; no command is produced, and the
  caller must stop the rig (the controller calls ``Backend.stop()``).
- a non-finite *reference* -> it is replaced by zero (hold still), the command decelerates within
  the limits, and ``diagnostics.status == "nonfinite_reference"``.
- a failed solve -> the box point closest to zero velocity (the hardest allowed deceleration),
  ``status == "solver_failed"``; ``"constraint_infeasible"`` if the QP had Cartesian rows (they
  did not intersect within the box), the violated rows reported in ``constraint_conflicts``.
- a Cartesian row no command in the box can meet -> the box's best effort along its normal,
  ``status == "constraint_conflict"``, reported in ``constraint_conflicts``.
- a command (of any of the above) from which the arm, braking at its joint caps, could take a
  point across its plane -> the box's hardest deceleration, ``status == "stopping"``
  (:class:`~qpflip.servo.stopping.StoppingCheck`; the rows it failed in ``binding`` as
  ``"<name>:stopping"``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np
import pinocchio as pin

from qpflip.config import NQ, RobotConfig
from qpflip.errors import ShapeError
from qpflip.servo.constraints import INACTIVE_H, ConstraintConflict, ConstraintStack, make_constraint
from qpflip.servo.limits import JointVelocityBox, _clip
from qpflip.servo.robot import FingerRobot
from qpflip.servo.solvers import QPSolver, SolveResult, make_solver
from qpflip.servo.stopping import StoppingCheck
from qpflip.servo.tasks import STATE_SIZE, STOP, FingerTwistTask, RegularisationTask, Task, TaskReferences


class ServoStatus(StrEnum):
    """How a servo step ended (compares equal to its string value)."""

    OK = "ok"
    NONFINITE_REFERENCE = "nonfinite_reference"  # a reference was NaN/inf: replaced by STOP
    SOLVER_FAILED = "solver_failed"  # the solver failed: hardest allowed deceleration
    CONFLICT = "conflict"  # the limit boxes did not intersect: resolved by priority
    CONSTRAINT_CONFLICT = "constraint_conflict"  # a Cartesian row could not be met within the box
    CONSTRAINT_INFEASIBLE = "constraint_infeasible"  # the rows did not intersect: hardest deceleration
    STOPPING = "stopping"  # the command's stopping path could reach a plane: hardest deceleration


@dataclass(slots=True)
class ServoDiagnostics:
    """What one servo step did. ``residual`` and ``binding`` are computed on request.

    Attributes:
        status: A :class:`ServoStatus` (``"ok"``, ``"nonfinite_reference"``, ``"solver_failed"``,
            ``"conflict"``, ``"constraint_conflict"``, ``"constraint_infeasible"`` or ``"stopping"``).
        solver: Solver name.
        solve_time: The solver call alone [s].
        step_time: The whole step: kinematics + limits + QP build + solve [s].
        iterations: Solver iterations (-1 if unknown).
        conflict: (6,) joints whose limit boxes did not intersect.
        constraint_conflicts: Cartesian rows that could not be met (which, by how much).
    """

    status: ServoStatus
    solver: str
    solve_time: float
    step_time: float
    iterations: int
    conflict: np.ndarray
    constraint_conflicts: tuple[ConstraintConflict, ...]
    _J: np.ndarray = field(repr=False)
    _refs: TaskReferences = field(repr=False)
    _qd: np.ndarray = field(repr=False)
    _q: np.ndarray = field(repr=False)
    _qd_prev: np.ndarray = field(repr=False)
    _bounds: np.ndarray = field(repr=False)  # (2, 6): this step's [lb; ub] (a copy)
    _box: JointVelocityBox = field(repr=False)
    _cartesian: tuple[str, ...] = field(repr=False, default=())

    @property
    def residual(self) -> np.ndarray:
        """(6,) task residual ``J qd - xi*`` in F: [v_x, v_y, v_z, w_x, w_y, w_z]."""
        r = self._refs  # the values of TaskReferences.twist (finite here), in one call
        return self._J.dot(self._qd) - np.array((0.0, r.v_t, r.v_v, r.omega_x, 0.0, 0.0))

    @property
    def binding(self) -> list[str]:
        """Per joint (six entries): ``""`` or ``"<lower|upper>:<velocity|acceleration|position|conflict>"``;
        then one entry per binding Cartesian constraint, ``"<name>:<plane|cone|conflict|stopping>"``."""
        lb, ub = self._bounds.tolist()
        joints = self._box.explain_lists(self._q.tolist(), self._qd.tolist(), lb, ub, self.conflict)
        return joints + list(self._cartesian) if self._cartesian else joints


try:  # the compiled kernel (servo/_kernel.c); optional: the pure-Python path gives the same bits
    from qpflip.servo import _kernel
except ImportError:  # pragma: no cover - exercised where the extension was not built
    _kernel = None  # type: ignore[assignment]

KERNEL_AVAILABLE: bool = _kernel is not None
"""Whether the servo step's compiled kernel was built (``pip install`` compiles it; optional)."""

_F64 = np.dtype(np.float64)
_empty = np.empty
_SHAPE = (NQ,)
_LOCAL = pin.LOCAL
_computeJointJacobians = pin.computeJointJacobians
_getFrameJacobian = pin.getFrameJacobian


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
        compiled: Use the compiled kernel for the step's array work (default: when it was built).
            ``False`` runs the pure-Python path, with daqp through its binding
            (``DaqpSolver(direct=False)``), which gives the same results bit for bit.

    Attributes:
        constraints: The Cartesian rows (:class:`~qpflip.servo.constraints.ConstraintStack`), or
            None when the robot file has none.
        stopping: The stopping check (:class:`~qpflip.servo.stopping.StoppingCheck`) with the rows,
            else None. Setting it to None leaves the rows alone (their one-period guarantee only:
            the benchmark's measure of its cost; docs/servo.md, "The stopping check").

    Raises:
        RuntimeError: ``compiled=True`` and the kernel was not built.
    """

    def __init__(
        self,
        config: RobotConfig,
        robot: FingerRobot | None = None,
        solver: str | None = None,
        *,
        compiled: bool | None = None,
    ) -> None:
        self.config = config
        self.robot = robot if robot is not None else FingerRobot(config)
        self.dt = config.period
        self.box = JointVelocityBox(config.limits, self.dt)
        # compiled=False: daqp through its binding too (the pure-Python path, the same bits)
        self.solver: QPSolver = make_solver(solver or config.servo.solver, NQ, compiled=compiled)
        # The cost as one least-squares stack of the tasks' rows: cost = 1/2 || M [qd; 1] ||^2 + const,
        #   M = [ W^(1/2) J     | -W^(1/2) xi             ]   (FingerTwistTask, 6 rows)
        #       [ c I           | -(rho K / c)(q_nom - q) ]   (RegularisationTask, 6 rows, c^2 = lambda + rho)
        # so that G = M'M holds H = G[:6, :6] and f = G[:6, 6] after one Gram product.
        twist = FingerTwistTask(config.servo.task_weights)
        self.tasks: tuple[Task, ...] = (twist, RegularisationTask(config))
        # One buffer holds M (Fortran order: its last column is contiguous, at the end of M) and,
        # right after it, the joint box's affine rows: one matrix-vector product per cycle on the
        # state s = [q; qd_prev; V_t; V_v; omega_x; 1] writes M's last column and the box rows.
        rows = sum(t.rows for t in self.tasks)
        size = rows * (NQ + 1)
        box_rows = self.box._affine.shape[0]
        self._buffer = np.zeros(size + box_rows)
        self._M = self._buffer[:size].reshape(NQ + 1, rows).T  # (rows, 7), Fortran order
        self._out = self._buffer[size - rows :]  # M[:, NQ] then the box rows, contiguous
        self.box.attach(self._buffer[size:])
        self._blocks, start = [], 0
        maps = []
        for task in self.tasks:
            block = self._M[start : start + task.rows]
            task.setup(block)
            self._blocks.append((task, block))
            maps.append(task.column_map())
            start += task.rows
        self._matrix_fills = [(t.fill_matrix, b) for t, b in self._blocks if t.uses_jacobian]
        box_map = np.zeros((box_rows, STATE_SIZE))  # the box's rows act on [q; qd_prev; 1]
        box_map[:, : 2 * NQ] = self.box._affine[:, : 2 * NQ]
        box_map[:, -1] = self.box._affine[:, -1]
        self._affine = np.vstack(maps + [box_map])
        self._state = np.zeros(STATE_SIZE)
        self._state[-1] = 1.0
        # H and f from the Gram product G = M'M (numpy's symmetric rank-k update, as before), then
        # copied to contiguous buffers: daqp copies strided arrays itself, more slowly. (A product
        # M' M[:, :6] would give them contiguous in one call, but its f is summed in another order:
        # not the same bits.)
        self._MT = self._M.T  # (7, rows), C order
        self._G = np.empty((NQ + 1, NQ + 1))
        self._G_H, self._G_f = self._G[:NQ, :NQ], self._G[:NQ, NQ]
        self._H = np.empty((NQ, NQ))
        self._f = np.empty(NQ)
        self._no_conflict = np.zeros(NQ, dtype=bool)
        self._no_conflict.setflags(write=False)
        if compiled and _kernel is None:
            raise RuntimeError(
                "qpflip.servo._kernel was not built: reinstall qpflip with a C compiler "
                "(pip install -e .), or pass compiled=None/False for the pure-Python path"
            )
        self.compiled = _kernel is not None and compiled is not False
        self._kernel = (
            _kernel.StepKernel(
                self._state,
                self._affine,
                self._out,
                self.box._clip_lo,
                self.box._clip_hi,
                self._buffer[:size],
                rows,
                twist.sqrt_w,
                self._G,
                self._H,
                self._f,
            )
            if self.compiled
            else None
        )
        # Cartesian constraints of the robot file: None when there are none (the box QP, always).
        self._last_result = SolveResult(np.zeros(NQ), True, 0.0)
        self._elastic_solver: QPSolver | None = None
        self.constraints: ConstraintStack | None = (
            ConstraintStack(
                [make_constraint(c, self.robot) for c in config.constraints],
                config.limits,
                self.dt,
                compiled=self.compiled,
            )
            if config.constraints
            else None
        )
        self.stopping: StoppingCheck | None = (
            StoppingCheck(self.constraints, config.limits, self.dt, compiled=self.compiled)
            if self.constraints is not None
            else None
        )

    def build(self, q: np.ndarray, J: np.ndarray, refs: TaskReferences) -> tuple[np.ndarray, np.ndarray]:
        """Cost ``(H, f)`` of the QP at ``q`` for Jacobian ``J`` and finite references (owned buffers).

        ``H = J'WJ + (lambda + rho) I`` and ``f = -J'W xi* - rho K (q_nom - q)``, from one Gram
        product of the least-squares stack; ``xi* = [0, V_t, V_v, omega_x, 0, 0]``
        (:meth:`TaskReferences.twist`) is written straight into the stack's last column (its
        zero rows stay zero). :meth:`step` builds the same stack with fewer calls.
        """
        for task, block in self._blocks:
            task.fill(block, q, J, refs)
        return self._gram()

    def _gram(self) -> tuple[np.ndarray, np.ndarray]:
        self._MT.dot(self._M, self._G)
        H, f = self._H, self._f
        H[...] = self._G_H
        f[...] = self._G_f
        return H, f

    def step(
        self, q: np.ndarray, qd_prev: np.ndarray, refs: TaskReferences, jacobian: np.ndarray | None = None
    ) -> tuple[np.ndarray, ServoDiagnostics]:
        """One cycle: kinematics, limit box, QP build and solve.

        Args:
            q: (6,) measured joint positions [rad].
            qd_prev: (6,) the previous velocity *command* [rad/s] (zeros at start from rest).
            refs: Task references (V_t, V_v, omega_x) from the stage machine.
            jacobian: F's LOCAL Jacobian at ``q`` if the caller already computed it this cycle
                with this servo's ``robot`` (``robot.kinematics(q)``), to skip a second kinematics
                pass (the Cartesian constraints read the same ``robot.data``).

        Returns:
            ``(qd, diagnostics)``: a new (6,) command that respects the velocity and acceleration
            caps and, integrated over one period, the position limits with margin and the
            Cartesian constraints (module doc; conflicts by the documented priority).

        Raises:
            ShapeError: wrong shapes. NonFiniteInputError: non-finite ``q`` or ``qd_prev``.
        """
        t0 = time.perf_counter_ns()
        if q.__class__ is not np.ndarray or q.dtype is not _F64 or q.shape != _SHAPE:
            q = _as_vector("q", q)
        if qd_prev.__class__ is not np.ndarray or qd_prev.dtype is not _F64 or qd_prev.shape != _SHAPE:
            qd_prev = _as_vector("qd_prev", qd_prev)
        status = ServoStatus.OK
        if not refs.is_finite():
            refs, status = STOP, ServoStatus.NONFINITE_REFERENCE
        kernel = self._kernel
        if kernel is not None:
            lb, ub, J = self._prepare_compiled(kernel, q, qd_prev, refs, jacobian)
        else:
            lb, ub, J = self._prepare(q, qd_prev, refs, jacobian)
        box = self.box
        H, f = self._H, self._f
        stack = self.constraints
        if stack is None or not stack.update(self.robot, J, q, lb, ub, qd_prev):
            result = self.solver.solve_box(H, f, lb, ub)  # the fast path: no row can bind
            if result.ok:  # project onto the box: no solver tolerance can leak into a violation
                # (into a new array: a solver's x may be its own memory, as ProxQP's results.x)
                x = result.x
                qd = _clip(x, lb, ub) if kernel is None else _kernel.clip(x, lb, ub, _empty(NQ))
                if status is ServoStatus.OK and box.any_conflict:
                    status = ServoStatus.CONFLICT
            else:  # the box point closest to rest: the hardest allowed deceleration
                qd = _clip(0.0, lb, ub)
                status = ServoStatus.SOLVER_FAILED
            cartesian: tuple[str, ...] = ()
            conflicts: tuple[ConstraintConflict, ...] = ()
        else:
            qd, status, cartesian, conflicts = self._solve_rows(stack, H, f, lb, ub, status)
            result = self._last_result
        if self.stopping is not None and stack is not None and not self._stoppable(stack, q, qd, J):
            qd = _clip(0.0, lb, ub)  # the previous command's next braking step (servo/stopping.py)
            if status is not ServoStatus.NONFINITE_REFERENCE:
                status = ServoStatus.STOPPING
            stopping = self.stopping.failed
            cartesian = tuple(stack.binding(qd)) + tuple(f"{name}:stopping" for name in stopping)
        step_time = (time.perf_counter_ns() - t0) * 1e-9
        diag = ServoDiagnostics(
            status,
            self.solver.name,
            result.solve_time,
            step_time,
            result.iterations,
            box.conflict.copy() if box.any_conflict else self._no_conflict,
            conflicts,
            J,
            refs,
            qd,
            q,
            qd_prev,
            box._bounds.copy(),
            box,
            cartesian,
        )
        return qd, diag

    def _stoppable(self, stack: ConstraintStack, q: np.ndarray, qd: np.ndarray, J: np.ndarray) -> bool:
        """Whether the arm can stop from ``qd`` at its joint caps with no point crossing its plane
        (:class:`~qpflip.servo.stopping.StoppingCheck`): from the rows' exact values when this
        cycle computed them, else the far test, else an exact pass now."""
        check = self.stopping
        assert check is not None  # (step's condition)
        if stack.fresh:
            return check.holds(self.robot, q, qd, stack.c_ref, stack.g_ref)
        kernel = check._kernel  # check.far, its compiled call inlined (every cycle the rows pass)
        if kernel.far(q, stack._q_ref, qd, stack.c_ref) if kernel is not None else check.far(q, qd):
            return True
        c, g = stack.exact_values(self.robot, J)
        return check.holds(self.robot, q, qd, c, g)

    def _jacobian(self, q: np.ndarray) -> np.ndarray:
        """F's LOCAL Jacobian at ``q`` (``robot.jacobian_unchecked`` without the frame placement,
        unused here); leaves ``robot.data`` at ``q`` for the Cartesian constraints."""
        robot = self.robot
        model, data = robot.model, robot.data
        _computeJointJacobians(model, data, q)
        return _getFrameJacobian(model, data, robot.finger_id, _LOCAL)

    def _prepare(
        self, q: np.ndarray, qd_prev: np.ndarray, refs: TaskReferences, jacobian: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The box ``(lb, ub)``, the Jacobian and the cost in ``H``, ``f``: the pure-Python path."""
        s = self._state
        s[:NQ] = q
        s[NQ : 2 * NQ] = qd_prev
        s[12] = refs.v_t
        s[13] = refs.v_v
        s[14] = refs.omega_x
        box = self.box
        if not math.isfinite(s.dot(s)):  # before the product (an inf times its zeros: a warning)
            box.compute(q, qd_prev)  # raises NonFiniteInputError, with the box's message
        self._affine.dot(s, self._out)  # M's last column and the joint box's rows, one product
        # box.finish(q, qd_prev), its fast path inlined: clip to the velocity caps, then the slack test.
        bounds = box._flat_bounds
        _clip(bounds, box._clip_lo, box._clip_hi, bounds)
        slack = box._slack
        if slack[slack.argmin()] >= 0.0 and not box.any_conflict:
            lb, ub = box.lb, box.ub
        else:
            lb, ub = box.finish(q, qd_prev)  # (clipping again changes nothing)
        J = self._jacobian(q) if jacobian is None else jacobian
        for fill, block in self._matrix_fills:
            fill(block, J)
        self._MT.dot(self._M, self._G)  # self._gram(), inlined
        self._H[...] = self._G_H
        self._f[...] = self._G_f
        return lb, ub, J

    def _prepare_compiled(
        self,
        kernel: _kernel.StepKernel,
        q: np.ndarray,
        qd_prev: np.ndarray,
        refs: TaskReferences,
        jacobian: np.ndarray | None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`_prepare` with its array work in the compiled kernel: the same operations in the
        same order (servo/_kernel.c), so the same bits (tests/test_servo_kernel.py)."""
        box = self.box
        v_t, v_v, omega_x = refs.v_t, refs.v_v, refs.omega_x
        code = kernel.prepare(q, qd_prev, v_t, v_v, omega_x, True)  # state, product, clip, slack test
        if code < 0:  # the state is not finite (or its square overflows): the box raises if not finite
            box.compute(q, qd_prev)
            code = kernel.prepare(q, qd_prev, v_t, v_v, omega_x, False)
        if code == 0 and not box.any_conflict:
            lb, ub = box.lb, box.ub
        else:
            lb, ub = box.finish(q, qd_prev)
        J = self._jacobian(q) if jacobian is None else jacobian
        kernel.fill(J)  # W^(1/2) J into the stack
        self._MT.dot(self._M, self._G)  # numpy's Gram product, as in the Python path (same bits)
        kernel.hf()  # H and f out of G
        return lb, ub, J

    ELASTIC_WEIGHT = 1e4
    """Weight of the squared row violations in the elastic QP, per (m/s)^2 and divided by
    ``(x + ELASTIC_ROOM)^2`` (x: the row's room to its margin, m): the row closest to its plane
    comes first (at x = 0: 1e10; 0.1 m away: ~1e6; the tasks weigh ~1e2)."""
    ELASTIC_ROOM = 1e-3

    def _elastic(
        self, stack: ConstraintStack, H: np.ndarray, f: np.ndarray, lb: np.ndarray, ub: np.ndarray
    ) -> np.ndarray:
        """``min 1/2 qd'H qd + f'qd + 1/2 s'Ws  s.t.  G qd - s <= h, s >= 0, G_p qd <= h_p,
        lb <= qd <= ub``: the box command closest to the rows at the margins that keeps the planes
        themselves (``G_p``, ``h_p``: :meth:`ConstraintStack.plane_rows`); without the planes' rows
        if they do not intersect either (then always feasible); the box point nearest rest if
        that fails."""
        m = stack.m
        if self._elastic_solver is None:
            # daqp whatever the servo's solver: the weights span ~14 decades, which an active-set
            # solver handles exactly and OSQP's ADMM did not (its 4000-iteration cap, then a crossing).
            self._elastic_solver = make_solver("daqp", NQ + m)
            self._eH = np.zeros((NQ + m, NQ + m))
            self._ef = np.zeros(NQ + m)
            self._eG = np.zeros((2 * m, NQ + m))  # [G, -I] (the margins, elastic); [G_p, 0] (the planes)
            self._eG[:m, NQ:] = -np.eye(m)
            self._eh = np.zeros(2 * m)
            self._elb = np.zeros(NQ + m)
            self._eub = np.full(NQ + m, 1e6)  # slack [m/s]: finite (ProxQP scales by the bounds)
        self._eH[:NQ, :NQ] = H
        diag = self.ELASTIC_WEIGHT / (stack.room + self.ELASTIC_ROOM) ** 2
        self._eH[range(NQ, NQ + m), range(NQ, NQ + m)] = diag
        self._ef[:NQ] = f
        self._eG[:m, :NQ] = stack.G
        self._eh[:m] = stack.h
        stack.plane_rows(lb, ub, self._eG[m:, :NQ], self._eh[m:])
        self._elb[:NQ], self._eub[:NQ] = lb, ub
        solve_time = self._last_result.solve_time
        res = self._elastic_solver.solve(self._eH, self._ef, self._eG, self._eh, self._elb, self._eub)
        if not res.ok:  # the planes' rows do not intersect in the box: all rows elastic
            solve_time += res.solve_time
            self._eG[m:] = 0.0
            self._eh[m:] = INACTIVE_H
            res = self._elastic_solver.solve(self._eH, self._ef, self._eG, self._eh, self._elb, self._eub)
        self._last_result = SolveResult(res.x, res.ok, solve_time + res.solve_time, res.iterations)
        if res.ok:
            qd = np.maximum(res.x[:NQ], lb)
        else:
            qd = np.maximum(0.0, lb)
        np.minimum(qd, ub, out=qd)
        return qd

    def _solve_rows(
        self,
        stack: ConstraintStack,
        H: np.ndarray,
        f: np.ndarray,
        lb: np.ndarray,
        ub: np.ndarray,
        status: ServoStatus,
    ) -> tuple[np.ndarray, ServoStatus, tuple[str, ...], tuple[ConstraintConflict, ...]]:
        """The QP with Cartesian rows; conflicts and infeasibility by the documented priority."""
        result = self._last_result = self.solver.solve(H, f, stack.G, stack.h, lb, ub)
        conflicts = stack.conflicts
        if result.ok:
            qd = np.maximum(result.x, lb)
            np.minimum(qd, ub, out=qd)
            # A first-order solver's tolerance (OSQP, ProxQP) must not erode a braking row: a
            # solution past a row by more than rounding goes to the elastic QP below.
            if np.max(stack.G @ qd - stack.h) > 1e-9 * (1.0 + float(np.max(np.abs(stack.h)))):
                result = SolveResult(result.x, False, result.solve_time, result.iterations)
        if result.ok:
            if status is ServoStatus.OK:
                if self.box.any_conflict:
                    status = ServoStatus.CONFLICT
                elif conflicts:
                    status = ServoStatus.CONSTRAINT_CONFLICT
        else:
            # The rows do not intersect within the box (or the solver failed, or was past a row): the
            # elastic QP, the
            # box command that violates them least (squared, weighted far above the tasks), then
            # the hardest allowed deceleration of every joint if that fails too.
            qd = self._elastic(stack, H, f, lb, ub)
            excess = stack.G @ qd - stack.h
            violated = stack.active & (excess > 0.0)
            conflicts = tuple(
                ConstraintConflict(stack.names[j], float(excess[j]), float(excess[j]) * self.dt)
                for j in np.flatnonzero(violated).tolist()
            )
            h = np.where(violated, stack.h + excess, stack.h)
            stack.h[:] = h
            if status is ServoStatus.OK:
                status = ServoStatus.CONSTRAINT_INFEASIBLE
        return qd, status, tuple(stack.binding(qd)), conflicts
