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
deceleration ``a_c`` (``deceleration``), ``v_c`` the approach-speed cap (``speed``) and ``m`` the
margin. Since ``b_c(x) dt <= x``, a command on the row gives ``c(q + delta) >= m``: exact
kinematics, not the linearisation, so the point never crosses the plane under a feasible row.

Screening (the fast path). Each row keeps the last exact value ``c_ref`` at ``q_ref``;
``|dc/dq_i| <= L_i`` everywhere, so ``c(q) >= c_ref - L . |q - q_ref|`` for any measured q. With
the reachable rate ``r = L . |qd|_max`` (``|qd|_max`` from the box), a row whose lower bound
leaves ``x >= (2 r + a_c dt)^2 / (8 a_c)`` beyond ``m + e_2,max`` has ``b_c(x) >= r`` and cannot
bind: no kinematics is computed for it, and when no row can bind the servo solves the box QP of
before. Exact (a sufficient condition), not a heuristic.

Conflicts (priority: joint caps, joint positions, then these rows). A row that no command in the
box can meet is reported (:class:`ConstraintConflict`: which, by how much) and replaced by the
box's best effort along the normal: the hardest allowed deceleration toward the allowed side.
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


def _braking(x: float, a: float, dt: float) -> float:
    """:func:`~qpflip.servo.limits.braking_velocity` for one float (same operations)."""
    if x < 0.0:
        return x / dt
    a_dt = a * dt
    return max(0.5 * (math.sqrt(8.0 * a * x) - a_dt), min(x / dt, a_dt))


class ConstraintStack:
    """The inequality rows ``G qd <= h`` of a set of scalar constraints, in owned buffers.

    Args:
        constraints: The constraints (one row each, in this order).
        limits: Joint limits (for the static worst-case step of the screening).
        dt: Control period [s].

    Attributes:
        G, h: (m, 6) and (m,) rows of the last :meth:`update`; unused rows are ``0 <= 1``.
        active: (m,) rows that could bind at the last update.
        conflicts: Conflicts of the last update (empty tuple if none).
        any_active: Whether some row could bind at the last update (else the box QP is exact).
    """

    _SAFETY = 1.0 - 1e-9  # a hair inside the braking bound against rounding, as limits.py

    def __init__(self, constraints: list[ScalarConstraint], limits: LimitsConfig, dt: float) -> None:
        self.constraints = list(constraints)
        self.names = [c.name for c in self.constraints]
        m = len(self.constraints)
        self.m, self.dt = m, float(dt)
        self.G = np.zeros((m, NQ))
        self.h = np.full(m, INACTIVE_H)
        self.active = np.zeros(m, dtype=bool)
        self.conflicts: tuple[ConstraintConflict, ...] = ()
        self.any_active = False
        self.room = np.zeros(m)  # x = c - m - e2 of each row at the last update (>= 0 clipped)
        self._L = np.array([c.lipschitz for c in self.constraints]).reshape(m, NQ)
        self._Lambda = [c.curvature for c in self.constraints]
        self._margin = [c.margin for c in self.constraints]
        self._decel = [c.deceleration for c in self.constraints]
        self._speed_l = [c.speed for c in self.constraints]
        self._speed = np.array(self._speed_l)
        self._capped = bool(np.isfinite(self._speed).any())
        # Screening, exact: with x = c - m - e2 >= c_ref - L.|q - q_ref| - m - e2_max and the reachable
        # rate r = L.|qd|_max, the row cannot bind if b_c(x) >= r, implied by 8 a x >= (2 r + a dt)^2
        # (and r <= v_c). e2_max: the static worst case, every joint at its velocity cap.
        step_max = np.asarray(limits.velocity_max, dtype=float) * self.dt
        self._e2_max = np.array([0.5 * step_max @ lam @ step_max for lam in self._Lambda])
        eight_a = 8.0 * np.array(self._decel)
        self._eight_a = eight_a
        self._L8 = eight_a[:, None] * self._L
        self._L2 = 2.0 * self._L
        self._a_dt = np.array(self._decel) * self.dt
        # Per row: 8 a (c_ref - m - e2_max), refreshed at each exact evaluation; -inf: evaluate first.
        self._K = np.full(m, -np.inf)
        self._q_ref = np.zeros((m, NQ))
        self._diff = np.zeros((m, NQ))
        self._box_abs = np.zeros(NQ)

    def update(
        self, robot: FingerRobot, J_finger: np.ndarray, q: np.ndarray, lb: np.ndarray, ub: np.ndarray
    ) -> bool:
        """Rows for this cycle from the joint box ``[lb, ub]``; True if some row could bind.

        Args:
            robot: Kinematics whose ``data`` was updated at ``q`` (``computeJointJacobians``).
            J_finger: F's LOCAL Jacobian at ``q``.
            q: (6,) joint positions [rad].
            lb, ub: This cycle's joint velocity box (after joint conflicts were resolved).

        Returns:
            ``any_active``. Conflicting rows are in :attr:`conflicts`.
        """
        box_abs = np.maximum(ub, np.negative(lb, out=self._box_abs), out=self._box_abs)
        diff = np.subtract(q, self._q_ref, out=self._diff)
        np.abs(diff, out=diff)
        t = self._L2.dot(box_abs)
        if self._capped:
            near = t > 2.0 * self._speed
        t += self._a_dt
        np.multiply(diff, self._L8, out=diff)
        slack = self._K - diff.sum(axis=1) - t * t
        if self._capped:
            near |= slack < 0.0
        else:
            near = slack < 0.0
        if not near.any():
            if self.any_active:
                self._clear()
            return False
        return self._update_near(robot, J_finger, q, lb, ub, box_abs, near)

    def _clear(self) -> None:
        if not self.any_active:
            return
        self.G[:] = 0.0
        self.h[:] = INACTIVE_H
        self.active[:] = False
        self.any_active = False
        self.conflicts = ()

    def _update_near(
        self,
        robot: FingerRobot,
        J_finger: np.ndarray,
        q: np.ndarray,
        lb: np.ndarray,
        ub: np.ndarray,
        box_abs: np.ndarray,
        near: np.ndarray,
    ) -> bool:
        self._clear()
        step = box_abs * self.dt
        conflicts: list[ConstraintConflict] = []
        lb_l, ub_l = lb.tolist(), ub.tolist()
        for j in np.flatnonzero(near).tolist():
            c, g = self.constraints[j].evaluate(robot, J_finger)
            self._K[j] = self._eight_a[j] * (c - self._margin[j] - self._e2_max[j])
            self._q_ref[j] = q
            e2 = 0.5 * float(step @ self._Lambda[j] @ step)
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
