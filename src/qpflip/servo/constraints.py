r"""Cartesian constraints of the servo's QP: half-spaces on robot points, a tilt cone of the finger.

A constraint is a scalar function of the joints that must stay non-negative,
:math:`c(q) \ge 0`, enforced as one linear inequality row ``G qd <= h`` of the QP (after Pink's
``Limit`` and mink's ``Limit.compute_qp_inequalities``; written for this servo's braking rule):

- :class:`HalfSpaceConstraint`: ``c(q) = n . p(q) - d`` for a point ``p`` of the robot (the pad
  centre or a corner, the flange, a joint origin) and a plane ``n . p = d``;
- :class:`TiltConeConstraint`: ``c(q) = u . z_F(q) - cos(theta)``, the finger axis within
  ``theta`` of the direction ``u``.

Discrete-time rule (docs/servo.md, "Cartesian constraints"). With ``g = dc/dq`` and the box
``lb <= qd <= ub`` of :mod:`qpflip.servo.limits`, the step ``delta = qd dt`` changes c by

.. math:: c(q + \delta) \ge c(q) + g\,\delta - e_2, \qquad
          e_2 = \tfrac12\, |\delta|_{max}^\top \Lambda\, |\delta|_{max}

(Taylor with remainder; ``Lambda`` bounds the second derivatives of c, ``|delta|_max = dt
max(|lb|, |ub|)`` the step the box allows). The row is

.. math:: -g\,\dot q \;\le\; h = \min\big(b_c(c - m - e_2),\ v_c\big)

with ``b_c`` the discrete braking bound of :func:`~qpflip.servo.limits.braking_velocity` for the
deceleration ``a_eff`` in ``[a_c / 2, a_c]`` (``a_c``: ``deceleration``) that the joint caps can
deliver along the row this cycle, less the drift of the current velocity toward it
(docs/servo.md, "Deliverable deceleration"), ``v_c`` the approach-speed cap (``speed``) and ``m``
the margin. Since ``b_c(x) dt <= x``, a command on the row gives ``c(q + delta) >= m``: exact
kinematics, not the linearisation, so the point never crosses the plane under a feasible row.

Activation test (the fast path; docs/servo.md, "Activation test", with the proof). All rows are
evaluated exactly at some ``q_ref`` (one vectorised pass for the half-spaces, from the servo's own
kinematics pass): ``c_ref``, ``g_ref``. With ``|d^2 c/dq_i dq_j| <= Lambda_ij`` everywhere, for
``|q - q_ref| <= delta`` the room is ``x >= X - |g_ref| delta - |Lambda|_F delta^2 / 2``
(``X = c_ref - m - e2_max``) and the rate toward the boundary over the box is at most
``(|g_ref| + delta |Lambda rows|) . s``, ``s = max(-lb, ub)``. The stack stores ``delta`` and
weights ``w`` such that ``w . s <= 1`` bounds that rate by the braking bound of the lowest room;
while ``|q - q_ref|^2 <= delta^2`` and ``w . s <= 1`` (two dot products) no row can bind: no
kinematics, and the servo solves the box QP of before. Exact (a sufficient condition), not a
heuristic; when it fails every row is evaluated again, and the rows that may bind get their row
from those exact values (equal to each constraint's own :meth:`~ScalarConstraint.evaluate` to
rounding; the same commands, bit for bit, on the seven books' episodes).

Conflicts (priority: joint caps, joint positions, then these rows). A row that no command in the
box can meet is reported (:class:`ConstraintConflict`: which, by how much) and replaced by the
box's best effort along the normal: the hardest allowed deceleration toward the allowed side.
When the rows do not intersect, the servo's elastic QP lets the margins give way but keeps the
planes themselves (:meth:`ConstraintStack.plane_rows`). Whatever the rows gave, the servo then
keeps the command only if the arm can still stop from it without a crossing
(:mod:`qpflip.servo.stopping`): the per-row braking bound alone cannot see two rows, or a row
and a joint limit, that need the same joints.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from qpflip.config import NQ, ConstraintConfig, LimitsConfig
from qpflip.errors import ConfigError
from qpflip.servo.robot import FingerRobot

try:  # the compiled kernel (servo/_kernel.c); optional, see servo/qp.py
    from qpflip.servo._kernel import RowKernel as _RowKernel
    from qpflip.servo._kernel import activation_holds as _activation_holds
except ImportError:  # pragma: no cover - where the extension was not built
    _activation_holds = None  # type: ignore[assignment]
    _RowKernel = None  # type: ignore[assignment,misc]

_LWA = pin.LOCAL_WORLD_ALIGNED
INACTIVE_H = 1.0
"""``h`` of an unused row (its ``G`` row is zero: ``0 <= 1`` never binds)."""


@dataclass(frozen=True, slots=True)
class ConstraintConflict:
    """A Cartesian row that no command in the joint box could meet this cycle.

    Attributes:
        name: The constraint.
        shortfall: How much more the rate toward the boundary is than the row allows, at best
            [m/s for planes, 1/s for cones].
        depth: ``shortfall * dt``: how far past the braking bound the step may take it [m or cos].
    """

    name: str
    shortfall: float
    depth: float


class ScalarConstraint(ABC):
    """``c(q) >= 0`` as one QP row (module docstring).

    Attributes:
        config: The robot file's table.
        name: Name in diagnostics.
        margin: ``m`` in the units of c.
        deceleration: ``a_c`` of the braking bound (units of c per s^2).
        speed: ``v_c``, the approach-rate cap (units of c per s).
        lipschitz: (6,) bounds of ``|dc/dq_i|`` over all configurations.
        curvature: (6, 6) bounds of ``|d^2 c / dq_i dq_j|`` over all configurations.
    """

    def __init__(self, config: ConstraintConfig, margin: float) -> None:
        self.config = config
        self.name = config.name
        self.margin = float(margin)
        self.deceleration = float(config.deceleration)
        self.speed = float(config.speed)
        self.lipschitz = np.zeros(NQ)
        self.curvature = np.zeros((NQ, NQ))

    @abstractmethod
    def evaluate(self, robot: FingerRobot, J_finger: np.ndarray) -> tuple[float, np.ndarray]:
        """``(c(q), dc/dq)`` at the q of the robot's last ``computeJointJacobians``.

        Args:
            robot: Kinematics whose ``data`` holds the joint placements and Jacobians at q.
            J_finger: F's LOCAL Jacobian at q (the servo's).
        """

    @abstractmethod
    def value(self, robot: FingerRobot, q: np.ndarray) -> float:
        """``c(q)`` by exact forward kinematics (own pass; for checks and stress tests)."""


def _chain_bounds(robot: FingerRobot, frame_id: int, point: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``L_i >= |p - o_i|`` over all q for the point ``point`` (in its joint's frame), and the
    curvature bounds ``Lambda_ij = L_max(i, j)`` (revolute joints in series; docs/servo.md)."""
    model = robot.model
    joint = model.frames[frame_id].parentJoint
    # Distance from joint k's origin to the point, whatever the joint angles: the triangle
    # inequality along the chain k -> joint -> point.
    lengths = np.zeros(NQ)
    tail = float(np.linalg.norm(point))
    k = joint
    while k > 0:
        lengths[k - 1] = tail
        tail += float(np.linalg.norm(model.jointPlacements[k].translation))
        k = model.parents[k]
    idx = np.arange(NQ)
    later = np.maximum.outer(idx, idx)
    curvature = lengths[later]  # d2p/dq_i dq_j = w_a x (w_b x (p - o_b)), b the later joint
    return lengths, curvature


class HalfSpaceConstraint(ScalarConstraint):
    """``n . p(q) >= d`` for a point ``p`` of the robot (``kind = "halfspace"``)."""

    def __init__(self, config: ConstraintConfig, robot: FingerRobot) -> None:
        super().__init__(config, config.margin)
        fid = robot.constraint_frames.get(config.name)
        if fid is None:
            raise ConfigError(
                f"constraint {config.name!r}: the kinematics has no frame for it (build the FingerRobot "
                "from the same robot config as the servo)"
            )
        self.frame_id = fid
        self.normal = np.asarray(config.normal, dtype=float)
        self.offset = float(config.offset)
        frame = robot.model.frames[fid]
        self.lipschitz, self.curvature = _chain_bounds(robot, fid, frame.placement.translation)

    def evaluate(self, robot: FingerRobot, J_finger: np.ndarray) -> tuple[float, np.ndarray]:
        model, data, fid = robot.model, robot.data, self.frame_id
        p = pin.updateFramePlacement(model, data, fid).translation
        J = pin.getFrameJacobian(model, data, fid, _LWA)
        return float(self.normal.dot(p)) - self.offset, self.normal.dot(J[:3])

    def value(self, robot: FingerRobot, q: np.ndarray) -> float:
        pin.forwardKinematics(robot.model, robot.data, q)
        p = pin.updateFramePlacement(robot.model, robot.data, self.frame_id).translation
        return float(self.normal.dot(p)) - self.offset


class TiltConeConstraint(ScalarConstraint):
    """``u . z_F(q) >= cos(theta)``: the finger axis within ``theta`` of ``u`` (``kind = "tilt_cone"``).

    The margin (an angle) becomes ``cos(theta - margin) - cos(theta)`` in c's units.
    """

    def __init__(self, config: ConstraintConfig, robot: FingerRobot) -> None:
        theta = float(config.offset)
        super().__init__(config, math.cos(theta - config.margin) - math.cos(theta))
        self.axis = np.asarray(config.normal, dtype=float)
        self.cos_theta = math.cos(theta)
        self.frame_id = robot.finger_id
        # z_F is a unit vector: |d z / dq_i| = |w_i x z| <= 1, second derivatives too.
        self.lipschitz = np.ones(NQ)
        self.curvature = np.ones((NQ, NQ))

    def evaluate(self, robot: FingerRobot, J_finger: np.ndarray) -> tuple[float, np.ndarray]:
        R = pin.updateFramePlacement(robot.model, robot.data, self.frame_id).rotation
        z = R[:, 2]
        # d(u . z)/dt = u . (w x z) = (z x u) . w, with w = R J_local[3:] qd (world axes).
        return float(self.axis.dot(z)) - self.cos_theta, (np.cross(z, self.axis) @ R) @ J_finger[3:]

    def value(self, robot: FingerRobot, q: np.ndarray) -> float:
        pin.forwardKinematics(robot.model, robot.data, q)
        R = pin.updateFramePlacement(robot.model, robot.data, self.frame_id).rotation
        return float(self.axis.dot(R[:, 2])) - self.cos_theta


def make_constraint(config: ConstraintConfig, robot: FingerRobot) -> ScalarConstraint:
    """The constraint object of one robot-file table.

    Raises:
        ConfigError: unknown kind, or no frame for the point in ``robot``.
    """
    if config.kind == "halfspace":
        return HalfSpaceConstraint(config, robot)
    if config.kind == "tilt_cone":
        return TiltConeConstraint(config, robot)
    raise ConfigError(f"constraint {config.name!r}: unknown kind {config.kind!r}")


def _row_dot(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``sum_i A[:, i] * B[..., i]`` per row of the (m, 6) ``A``, ``B`` (6,) or (m, 6), summed in
    the joints' order from the first product: a fixed order, which the compiled kernel
    (``RowKernel.screen``) repeats bit for bit (a BLAS dot product sums in its own order)."""
    acc = A[:, 0] * B[..., 0]
    for i in range(1, NQ):
        acc += A[:, i] * B[..., i]
    return acc


def _braking(x: float, a: float, dt: float) -> float:
    """:func:`~qpflip.servo.limits.braking_velocity` for one float (same operations)."""
    if x < 0.0:
        return x / dt
    a_dt = a * dt
    return max(0.5 * (math.sqrt(8.0 * a * x) - a_dt), min(x / dt, a_dt))


class _HalfSpaceRows:
    """``c`` and ``g = dc/dq`` of several half-spaces from one kinematics pass, vectorised.

    For a point at ``l`` in the frame of joint ``k`` (``p = R_k l + t_k``) and the plane
    ``n . p = d``: ``c = n' [R_k | t_k] [l; 1] - d`` and, with Pinocchio's WORLD joint Jacobian
    (``data.J`` after ``computeJointJacobians``: column i is joint i's twist at the world origin),
    ``g_i = n . v_i + (p x n) . w_i`` over the joints that support ``k``. Both ``c + d`` and
    ``p x n = -[n]x p`` are linear in the entries of the placements ``oMi[k]``: one product. Equal
    to :meth:`HalfSpaceConstraint.evaluate` up to rounding (``tests/test_constraints.py``).
    """

    def __init__(self, robot: FingerRobot, rows: list[HalfSpaceConstraint]) -> None:
        model = robot.model
        parents = [int(model.frames[c.frame_id].parentJoint) for c in rows]
        self.joints = sorted(set(parents))
        m, k = len(rows), len(self.joints)
        self.m = m
        # y = A z, z the (k, 4, 4) placements: y = [p_j x n_j (m x 3, row-major); c_j + d_j (m)],
        # written into rows 3..6 of Y = [n'; (p x n)'; (c + d)'] (7, m), so that g = Y[:6]' J.
        A = np.zeros((4 * m, 16 * k))
        self.mask = np.zeros((m, NQ))
        self.Y = np.zeros((7, m))
        for j, (c, joint) in enumerate(zip(rows, parents, strict=True)):
            n = c.normal
            lt = np.append(model.frames[c.frame_id].placement.translation, 1.0)
            col = 16 * self.joints.index(joint)
            neg_skew = -np.array([[0.0, -n[2], n[1]], [n[2], 0.0, -n[0]], [-n[1], n[0], 0.0]])
            for a in range(3):  # p_a = sum_b H[a, b] lt_b, H the 4 x 4 placement (row-major in z)
                A[3 * m + j, col + 4 * a : col + 4 * a + 4] = n[a] * lt
                for r in range(3):
                    A[r * m + j, col + 4 * a : col + 4 * a + 4] = neg_skew[r, a] * lt
            self.Y[:3, j] = n
            for i in model.supports[joint].tolist():
                if i > 0:
                    self.mask[j, i - 1] = 1.0
        self.A = A
        self.full_support = bool(self.mask.all())
        self.offset = np.array([c.offset for c in rows])
        self.z = np.zeros((k, 4, 4))
        self._z_flat = self.z.reshape(-1)
        self._z_views = [(self.z[i], joint) for i, joint in enumerate(self.joints)]
        self._y = self.Y[3:].reshape(-1)  # contiguous: the product's output
        self._wrench_T = self.Y[:6].T  # (m, 6) rows [n, p x n]

    def evaluate(self, robot: FingerRobot) -> tuple[np.ndarray, np.ndarray]:
        """``(c, g)``, (m,) and (m, 6), at the q of the robot's last ``computeJointJacobians``."""
        data = robot.data
        oMi = data.oMi
        for view, joint in self._z_views:
            view[...] = oMi[joint].homogeneous
        self.A.dot(self._z_flat, self._y)
        g = self._wrench_T.dot(data.J)
        if not self.full_support:
            g *= self.mask
        return self.Y[6] - self.offset, g


class ConstraintStack:
    """The inequality rows ``G qd <= h`` of a set of scalar constraints, in owned buffers.

    Args:
        constraints: The constraints (one row each, in this order).
        limits: Joint limits (for the static worst-case step of the screening).
        dt: Control period [s].
        compiled: Run the activation test in the compiled kernel when it was built (the same
            test and result; :mod:`qpflip.servo.qp`).

    Attributes:
        G, h: (m, 6) and (m,) rows of the last :meth:`update`; unused rows are ``0 <= 1``.
        active: (m,) rows that could bind at the last update.
        conflicts: Conflicts of the last update (empty tuple if none).
        any_active: Whether some row could bind at the last update (else the box QP is exact).
        evaluations: How many updates evaluated the rows exactly (the others passed the
            activation test of the module docstring without any kinematics).
        c_ref, g_ref: (m,) and (m, 6) every row's exact value and gradient at :attr:`q_ref`.
        fresh: Whether the last :meth:`update` evaluated the rows exactly (then ``q_ref`` is its q).
    """

    _SAFETY = 1.0 - 1e-9  # a hair inside the braking bound against rounding, as limits.py
    DRIFT_FRACTIONS = np.array([0.8, 0.6, 0.4, 0.25, 0.12, 0.05])[:, None]
    """Activation test: the candidate fractions of each row's room that the drift of q may use;
    the largest that leaves every row a rate budget of ``HEADROOM`` x the current rate is taken."""
    HEADROOM = 1.1
    BRAKING_SHARE = 0.5
    """Share of the deceleration the joint caps deliver along a row, less the drift of the
    current velocity toward it, that the row's braking may use (docs/servo.md)."""
    DECEL_FLOOR = 0.5
    """A row never brakes with less than this share of its configured deceleration."""
    DRIFT_STEP = 1e-3
    """[s] The finite-difference step of the drift ``qd' (d^2 c / dq^2) qd`` along ``qd_prev``."""
    _RATE_MARGIN = 1.0 + 1e-6  # on the reach bound r: covers rounding and the braking SAFETY

    def __init__(
        self,
        constraints: list[ScalarConstraint],
        limits: LimitsConfig,
        dt: float,
        *,
        compiled: bool = False,
    ) -> None:
        self.compiled = compiled and _activation_holds is not None
        self.constraints = list(constraints)
        self.names = [c.name for c in self.constraints]
        m = len(self.constraints)
        self.m, self.dt = m, float(dt)
        self.G = np.zeros((m, NQ))
        self.h = np.full(m, INACTIVE_H)
        self.active = np.zeros(m, dtype=bool)
        self.conflicts: tuple[ConstraintConflict, ...] = ()
        self.any_active = False
        self.evaluations = 0
        self.room = np.zeros(m)  # x = c - m - e2 of each row at the last update (>= 0 clipped)
        self._Lambda = [c.curvature for c in self.constraints]
        self._Lambda_stack = np.array(self._Lambda).reshape(m, NQ, NQ)
        self._margin = [c.margin for c in self.constraints]
        self._decel = [c.deceleration for c in self.constraints]
        self._speed_l = [c.speed for c in self.constraints]
        self._speed = np.array(self._speed_l)
        self._capped = bool(np.isfinite(self._speed).any())
        # e2_max: the static worst case of e2, every joint at its velocity cap (the box never exceeds it).
        step_max = np.asarray(limits.velocity_max, dtype=float) * self.dt
        self._e2_max = np.array([0.5 * step_max @ lam @ step_max for lam in self._Lambda])
        self._x_offset = np.array(self._margin) + self._e2_max  # x >= c - (m + e2_max)
        # Braking (docs/servo.md, "Deliverable deceleration"): each cycle a row brakes with
        # a_eff in [DECEL_FLOOR a_c, a_c], what the joint caps can deliver along it; the screen and
        # the activation test use the floor, so a row they pass cannot bind with any a_eff.
        self._decel_max = np.array(self._decel, dtype=float)
        self._decel_floor = self.DECEL_FLOOR * self._decel_max
        self._decel_now = self._decel_max.copy()  # a_eff of the last _update_near (the kernel reads it)
        self._eight_a = 8.0 * self._decel_floor
        self._a_dt = self._decel_floor * self.dt
        self._a_joint = np.asarray(limits.acceleration_max, dtype=float)
        self._qd_joint = np.asarray(limits.velocity_max, dtype=float)
        self._q_lo = np.asarray(limits.q_min, dtype=float) + limits.position_margin
        self._q_hi = np.asarray(limits.q_max, dtype=float) - limits.position_margin
        a_dt_joint = self._a_joint * self.dt
        self._held_reach = (2.0 * self._qd_joint + a_dt_joint) ** 2 / (8.0 * self._a_joint)
        self._A_needed = self._decel_max / self.BRAKING_SHARE  # A at which a_eff = a_c
        self._q_lo_l, self._q_hi_l, self._reach_l = (
            self._q_lo.tolist(),
            self._q_hi.tolist(),
            self._held_reach.tolist(),
        )
        self._Lambda_l = self._Lambda_stack.tolist()
        self._A_needed_l = self._A_needed.tolist()
        self._A_buf = np.zeros(m)  # the compiled kernel's A (RowKernel.brake)
        self._qd_prev: np.ndarray | None = None
        self._drift_robot: FingerRobot | None = None
        self._Lambda_norm = np.array([np.linalg.norm(lam) for lam in self._Lambda])  # Frobenius >= spectral
        # Row norms of Lambda: |g_i(q) - g_i(q_ref)| <= (Lambda |q - q_ref|)_i <= |Lambda_i| |q - q_ref|.
        self._Lambda_rows = np.array([np.linalg.norm(lam, axis=1) for lam in self._Lambda]).reshape(m, NQ)
        self._speed_finite = np.isfinite(self._speed)
        # The activation test: |q - q_ref|^2 <= delta2 and weights . max(-lb, ub) <= 1 (delta2 < 0: none).
        self._q_ref = np.zeros(NQ)
        self.c_ref = np.zeros(m)  # the exact values at _q_ref (the stopping check's far test)
        self.g_ref = np.zeros((m, NQ))
        self.fresh = False  # whether the last update evaluated the rows exactly (at q_ref)
        self._dq = np.zeros(NQ)
        self._s = np.zeros(NQ)
        self._delta2 = -1.0
        self._weights = np.zeros(NQ)
        self._halfspaces = [j for j, c in enumerate(self.constraints) if isinstance(c, HalfSpaceConstraint)]
        self._others = [j for j, c in enumerate(self.constraints) if not isinstance(c, HalfSpaceConstraint)]
        self._rows: _HalfSpaceRows | None = None
        self._rows_model: object = None
        self._c = np.zeros(m)
        self._g = np.zeros((m, NQ))
        self._near_values = (self._c, self._g, np.zeros(m))  # (c, g, e2) of the last _update_near
        # _evaluate's test and _update_near's loop, compiled: the same bits (servo/_kernel.c).
        self._row_kernel = (
            _RowKernel(
                margin=np.array(self._margin, dtype=float),
                decel=self._decel_now,
                speed=np.array(self._speed_l, dtype=float),
                G=self.G,
                h=self.h,
                room=self.room,
                dt=self.dt,
                safety=self._SAFETY,
                x_offset=self._x_offset,
                eight_a=self._eight_a,
                a_dt=self._a_dt,
                lambda_norm=self._Lambda_norm,
                lambda_rows=self._Lambda_rows,
                fractions=np.ascontiguousarray(self.DRIFT_FRACTIONS[:, 0]),
                weights=self._weights,
                capped=self._capped,
                headroom=self.HEADROOM,
                rate_margin=self._RATE_MARGIN,
            )
            if self.compiled and m > 0
            else None
        )
        if self._row_kernel is not None:  # _deliverable_deceleration, compiled
            self._row_kernel.brake_setup(
                self._a_joint,
                self._q_lo,
                self._q_hi,
                self._held_reach,
                np.ascontiguousarray(self._Lambda_stack),
                self._A_needed,
                self._decel_floor,
                self._decel_max,
                self._A_buf,
                self._decel_now,
                self.BRAKING_SHARE,
            )

    def update(
        self,
        robot: FingerRobot,
        J_finger: np.ndarray,
        q: np.ndarray,
        lb: np.ndarray,
        ub: np.ndarray,
        qd_prev: np.ndarray | None = None,
    ) -> bool:
        """Rows for this cycle from the joint box ``[lb, ub]``; True if some row could bind.

        Args:
            robot: Kinematics whose ``data`` was updated at ``q`` (``computeJointJacobians``).
            J_finger: F's LOCAL Jacobian at ``q``.
            q: (6,) joint positions [rad].
            lb, ub: This cycle's joint velocity box (after joint conflicts were resolved).
            qd_prev: (6,) the previous command [rad/s], for the drift of the braking rows'
                deliverable deceleration (None: no drift term).

        Returns:
            ``any_active``. Conflicting rows are in :attr:`conflicts`.
        """
        self._qd_prev = qd_prev
        self.fresh = False
        if self.compiled:  # the same test in one compiled call (servo/_kernel.c)
            if _activation_holds(q, self._q_ref, self._delta2, self._weights, lb, ub):
                return False
            return self._evaluate(robot, J_finger, q, lb, ub)
        dq = np.subtract(q, self._q_ref, self._dq)
        if dq.dot(dq) <= self._delta2:
            s = np.maximum(np.negative(lb, out=self._s), ub, out=self._s)  # max |qd_i| over the box
            if self._weights.dot(s) <= 1.0:
                return False  # the activation test holds: no row can bind (and none is active)
        return self._evaluate(robot, J_finger, q, lb, ub)

    @property
    def q_ref(self) -> np.ndarray:
        """(6,) where the rows were last evaluated exactly (:attr:`c_ref`, :attr:`g_ref` there)."""
        return self._q_ref

    def exact_values(self, robot: FingerRobot, J_finger: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(c, g)`` of every row, (m,) and (m, 6), at the q of the robot's last
        ``computeJointJacobians`` (the half-spaces in one vectorised pass)."""
        c, g = self._c, self._g
        if self._halfspaces:
            if self._rows is None or self._rows_model is not robot.model:
                rows = [self.constraints[j] for j in self._halfspaces]
                self._rows = _HalfSpaceRows(robot, rows)  # type: ignore[arg-type]
                self._rows_model = robot.model
            c_h, g_h = self._rows.evaluate(robot)
            if not self._others:
                return c_h, g_h
            c[self._halfspaces], g[self._halfspaces] = c_h, g_h
        for j in self._others:
            c[j], g[j] = self.constraints[j].evaluate(robot, J_finger)
        return c, g

    def _evaluate(
        self, robot: FingerRobot, J_finger: np.ndarray, q: np.ndarray, lb: np.ndarray, ub: np.ndarray
    ) -> bool:
        """Every row exactly at q: the rows that may bind go to the QP; if none may, a new activation
        test (docs/servo.md, "Activation test")."""
        self.evaluations += 1
        self._clear()
        c, g = self.exact_values(robot, J_finger)
        self._q_ref[:] = q
        self.c_ref[:] = c
        self.g_ref[:] = g
        self.fresh = True
        if self._row_kernel is not None:  # the same test, compiled (servo/_kernel.c)
            near, self._delta2 = self._row_kernel.screen(c, g, lb, ub)
            if not near:
                return False
            self._deliverable_deceleration(robot, q, c, g, near)
            return self._update_near(c, g, lb, ub, near)
        X = c - self._x_offset  # x >= X for any box (e2 <= e2_max)
        np.maximum(X, 0.0, out=self.room)
        g_abs = np.abs(g)
        s = np.maximum(np.negative(lb), ub)  # max |qd_i| over the box
        rate = _row_dot(g_abs, s)  # the fastest approach toward each row in the box
        w = (2.0 * self._RATE_MARGIN) * rate + self._a_dt
        slack = self._eight_a * X - w * w  # < 0: b_c(X) < rate, the row may bind (or X < 0)
        if self._capped:
            slack = np.minimum(slack, self._speed - self._RATE_MARGIN * rate)
        if slack[slack.argmin()] < 0.0 or not slack[slack.argmin()] >= 0.0:
            self._delta2 = -1.0  # some row may bind: evaluate again next cycle
            near = (~(slack >= 0.0)).nonzero()[0].tolist()
            self._deliverable_deceleration(robot, q, c, g, near)
            return self._update_near(c, g, lb, ub, near)
        g_sq = _row_dot(g, g)
        g_norm = np.sqrt(g_sq)
        lam = self._Lambda_norm
        # Per candidate fraction (rows of the (k, m) arrays): delta such that the drift uses at most
        # fraction * X (c(q) >= c_ref - |g| delta - |Lambda| delta^2 / 2), the room left x_low, the
        # braking budget b_c(x_low) and what the rate may need at this box.
        drop = (2.0 * X) * self.DRIFT_FRACTIONS  # (k, m): twice the allowed fall of c
        delta = (0.999 * drop / (g_norm + np.sqrt(g_sq + lam * drop))).min(1)
        d = delta[:, None]
        x_low = X - (g_norm + (0.5 * lam) * d) * d
        budget = np.sqrt(self._eight_a * x_low)
        budget -= self._a_dt
        budget *= 0.5 / self._RATE_MARGIN
        if self._capped:
            budget = np.minimum(budget, self._speed / self._RATE_MARGIN)
        need = d * _row_dot(self._Lambda_rows, s)
        need += rate
        ok = (budget >= self.HEADROOM * need).all(1)
        k = int(ok.argmax())
        if not ok[k]:
            ok = (budget > need).all(1)
            k = int(ok.argmax())
            if not ok[k]:
                self._delta2 = -1.0  # no test with room above the current rate: evaluate next cycle
                return False
        # weights . s <= 1  =>  (|g_ref_j| + delta |Lambda_j rows|) . s <= budget_j for every row j,
        # which bounds the rate toward row j anywhere in the rectangle (docs/servo.md).
        np.max((g_abs + delta[k] * self._Lambda_rows) / budget[k][:, None], axis=0, out=self._weights)
        d_k = float(delta[k])
        self._delta2 = d_k * d_k
        return False

    def _deliverable_deceleration(
        self, robot: FingerRobot, q: np.ndarray, c: np.ndarray, g: np.ndarray, near: list[int]
    ) -> None:
        """Each row's braking deceleration this cycle, into ``_decel_now`` (docs/servo.md,
        "Deliverable deceleration"): ``a_eff = min(a_c, max(DECEL_FLOOR a_c, BRAKING_SHARE (A - D)))``
        with ``A = sum_i |g_i| a_max,i`` what the joint acceleration caps can change the rate
        ``g qd`` by per second, and ``D = max(0, -qd' (d^2 c / dq^2) qd)`` the drift of the
        current velocity ``qd_prev`` toward the boundary (one finite difference of ``g`` along it,
        on a kinematics workspace of its own; 0 without ``qd_prev``).

        Args:
            robot: The servo's kinematics (its model; its data is not touched).
            q: (6,) joint positions of the exact values.
            c, g: (m,) and (m, 6) the exact values at ``q`` (not changed).
            near: The rows that may bind (only theirs are used this cycle).
        """
        qd = self._qd_prev
        kernel = self._row_kernel
        if kernel is not None and qd is not None and robot is not None:  # the same, compiled
            if kernel.brake(g, q, qd, near):
                kernel.brake_drift(self.drift(robot, q, qd, c, g))
            return
        A = _row_dot(np.abs(g), self._a_joint)
        if qd is not None:
            # A joint whose position braking may act (b(d) < its velocity cap toward the limit it
            # moves to: d below the reach where limits.py skips the bound) is not free: it slows
            # down by the joint box's priority, which counts against the row where that raises
            # the rate toward the boundary (g_i qd_i > 0), and gives nothing otherwise.
            q_l, qd_l = q.tolist(), qd.tolist()
            held = [
                i
                for i, (x, v, lo, hi, r) in enumerate(
                    zip(q_l, qd_l, self._q_lo_l, self._q_hi_l, self._reach_l)
                )
                if (v > 0.0 and hi - x < r) or (v < 0.0 and x - lo < r)
            ]
            if held:  # summed from 0.0 in the joints' order (as the compiled kernel)
                s1, s2 = np.zeros(self.m), np.zeros(self.m)
                for i in held:
                    r = np.abs(g[:, i]) * self._a_joint[i]
                    s1 += r
                    s2 += np.where(g[:, i] * qd[i] > 0.0, r, 0.0)
                A -= s1 + s2
            if robot is not None:
                # The drift only where its bound |qd|' Lambda |qd| could lower a_eff below a_c
                # (summed from 0.0 in the joints' order, as the compiled kernel).
                speed = np.abs(qd).tolist()
                A_l = A.tolist()
                for j in near:
                    lam = self._Lambda_l[j]
                    bound = 0.0
                    for i in range(NQ):
                        row = 0.0
                        for k in range(NQ):
                            row += lam[i][k] * speed[k]
                        bound += row * speed[i]
                    if A_l[j] - bound < self._A_needed_l[j]:
                        A -= np.maximum(-self.drift(robot, q, qd, c, g), 0.0)
                        break
        a = np.minimum(self._decel_max, np.maximum(self._decel_floor, self.BRAKING_SHARE * A))
        self._decel_now[:] = a
        self._decel = a.tolist()

    def drift(
        self, robot: FingerRobot, q: np.ndarray, qd: np.ndarray, c: np.ndarray, g: np.ndarray
    ) -> np.ndarray:
        """(m,) ``qd' (d^2 c / dq^2) qd``: how fast the velocity ``qd``, held, changes each row's
        rate ``g qd`` [units of c per s^2], by one finite difference of ``g`` along ``qd``
        (``DRIFT_STEP``) on a kinematics workspace of the stack's own.

        Args:
            robot: The servo's kinematics (its model; its data is not touched).
            q, qd: (6,) joint positions [rad] and velocities [rad/s].
            c, g: (m,) and (m, 6) the exact values at ``q`` (:meth:`exact_values`; kept).
        """
        if self._drift_robot is None or self._drift_robot.model is not robot.model:
            self._drift_robot = robot.clone()
        other = self._drift_robot
        shared = g is self._g  # the second pass reuses the stack's buffers: keep c and g
        c0, g0 = (c.copy(), g.copy()) if shared else (c, g)
        eps = self.DRIFT_STEP
        pin.computeJointJacobians(other.model, other.data, q + eps * qd)
        J_eps = pin.getFrameJacobian(other.model, other.data, other.finger_id, pin.LOCAL)
        _, g_eps = self.exact_values(other, J_eps)
        drift = ((g_eps - g0) @ qd) / eps  # d/dt (g qd) at qdd = 0
        if shared:
            self._c[:], self._g[:] = c0, g0
        return drift

    def _clear(self) -> None:
        if not self.any_active:
            return
        self.G[:] = 0.0
        self.h[:] = INACTIVE_H
        self.active[:] = False
        self.any_active = False
        self.conflicts = ()

    def _update_near(
        self, c_all: np.ndarray, g_all: np.ndarray, lb: np.ndarray, ub: np.ndarray, near: list[int]
    ) -> bool:
        """The rows ``near`` from the exact values ``(c_all, g_all)`` of this state (the pass that
        found them near; equal to each constraint's own :meth:`~ScalarConstraint.evaluate` to
        rounding, 1e-12 in ``tests/test_constraints.py``)."""
        box_abs = np.maximum(ub, np.negative(lb))
        step = box_abs * self.dt
        e2_rows = (step @ self._Lambda_stack) @ step * 0.5  # e2 of every row, one product
        self._near_values = (c_all, g_all, e2_rows)  # for plane_rows, this cycle
        if self._row_kernel is not None:  # the loop below, compiled
            activated, raw = self._row_kernel.near(c_all, g_all, e2_rows, lb, ub, near)
            if activated:
                self.active[activated] = True
            self.any_active = bool(activated)
            self.conflicts = tuple(ConstraintConflict(self.names[j], s, d) for j, s, d in raw)
            return self.any_active
        e2_all = e2_rows.tolist()
        c_l = c_all.tolist()
        conflicts: list[ConstraintConflict] = []
        lb_l, ub_l = lb.tolist(), ub.tolist()
        for j in near:
            c, g = c_l[j], g_all[j]
            e2 = e2_all[j]
            x = c - self._margin[j] - e2
            self.room[j] = max(x, 0.0)
            if x >= 0.0:  # braking: stop before the margin (h >= 0: rest is always allowed)
                h = min(_braking(x, self._decel[j], self.dt), self._speed_l[j])
            else:  # inside the margin band or past the plane: never deeper (e_2 covered), come back
                h = -(e2 / self.dt + min(-x / self.dt, self._decel[j] * self.dt))
            h = h * self._SAFETY if h > 0.0 else h * (2.0 - self._SAFETY)
            row = (-g).tolist()
            hi = lo = 0.0  # largest and smallest row value G qd over the box
            for gi, l, u in zip(row, lb_l, ub_l, strict=True):
                a, b = gi * l, gi * u
                if a > b:
                    a, b = b, a
                lo += a
                hi += b
            if hi <= h:  # cannot bind anywhere in the box: the box QP is exact for this row
                continue
            if lo > h:  # no command in the box meets it: the box's best effort along the normal
                conflicts.append(ConstraintConflict(self.names[j], lo - h, (lo - h) * self.dt))
                h = lo + 1e-12 * (1.0 + abs(lo))
            self.G[j] = row
            self.h[j] = h
            self.active[j] = True
        self.any_active = bool(self.active.any())
        self.conflicts = tuple(conflicts)
        return self.any_active

    def plane_rows(self, lb: np.ndarray, ub: np.ndarray, G_out: np.ndarray, h_out: np.ndarray) -> None:
        """The rows of the planes themselves (``c >= 0``: margin 0, no speed cap, no return) of the
        rows active at the last update, into ``G_out`` (m, 6) and ``h_out`` (m,); the others ``0 <= 1``.

        The elastic QP keeps them hard when the rows at the margins do not intersect
        (docs/servo.md, "Conflicts"): ``x = c - e2 >= 0`` gives the braking row toward the plane,
        ``x < 0`` (less than one step's second-order error from it, or past it) "never deeper",
        ``c(q + delta) >= c``. Each is looser than the row at the margin (``h_plane >= h``), so any
        command of the rows at the margins meets them. A row no command in the box meets gets the
        box's best effort, as in :meth:`update`.

        Args:
            lb, ub: The joint box of the last update.
            G_out, h_out: Output buffers.
        """
        G_out[:] = 0.0
        h_out[:] = INACTIVE_H
        if not self.any_active:
            return
        c_all, g_all, e2_all = self._near_values
        for j in np.flatnonzero(self.active).tolist():
            e2 = float(e2_all[j])
            x = float(c_all[j]) - e2
            h = _braking(x, float(self._decel_now[j]), self.dt) if x >= 0.0 else -e2 / self.dt
            h = h * self._SAFETY if h > 0.0 else h * (2.0 - self._SAFETY)
            row = -g_all[j]
            lo = float(np.minimum(row * lb, row * ub).sum())
            if lo > h:
                h = lo + 1e-12 * (1.0 + abs(lo))
            G_out[j] = row
            h_out[j] = h

    def binding(self, qd: np.ndarray, tol: float = 1e-9) -> list[str]:
        """Names of the rows that bind a command ``qd`` of the last update:
        ``"<name>:plane"`` (``:cone``), or ``"<name>:conflict"`` for a conflicting row."""
        if not self.any_active:
            return []
        conflicting = {c.name for c in self.conflicts}
        out = []
        values = self.G @ qd
        for j in np.flatnonzero(self.active).tolist():
            if values[j] >= self.h[j] - tol * (1.0 + abs(self.h[j])):
                name = self.names[j]
                kind = (
                    "conflict"
                    if name in conflicting
                    else ("cone" if self.constraints[j].config.kind == "tilt_cone" else "plane")
                )
                out.append(f"{name}:{kind}")
        return out

    def values(self, robot: FingerRobot, q: np.ndarray) -> np.ndarray:
        """(m,) exact ``c(q)`` of every constraint (own forward kinematics; off the hot path)."""
        return np.array([c.value(robot, q) for c in self.constraints])
