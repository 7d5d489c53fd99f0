r"""The stopping check: a command is kept only if the arm can still stop from it without a crossing.

The rows of :mod:`qpflip.servo.constraints` keep each plane one period ahead, with a braking
bound per row. Several rows and the joint caps together can still leave no command that meets
all of them (a wedge of two planes; a joint that brakes for its own position limit), and then a
point may cross (docs/servo.md, "The stopping check", with the proofs). This check closes that
gap by recursion, the way the joint box's discrete braking bound does for one joint:

- **The stopping path of a command.** From ``q`` with command ``v``, the arm moves one period at
  ``v``, then every joint brakes at its acceleration cap ``a_i``: the command of period ``r`` is
  ``sign(v_i) max(0, |v_i| - r a_i dt)``. Each joint moves one way only, so the path is a chain
  of segments between its vertices ``q + sign(v) D_r`` (``D_r``: the displacements after ``r``
  periods).
- **The check.** With each constraint's curvature bound ``Lambda``, Taylor bounds from a point
  with exact ``(c, g)``: a lower bound of ``c`` at each vertex (concave along a segment, so the
  vertices cover the continuous path), and a lower bound of ``c``'s increase over each segment.
  A constraint with ``c(q) >= 0`` must keep ``c >= 0`` at every vertex; one past its plane must
  never decrease until it is back, then stay back. Where a bound fails it is expanded again,
  exactly, at the last vertex that passed (up to ``refinements`` kinematics passes). Far from
  every plane one Lipschitz test from the activation test's reference configuration decides it,
  with no kinematics; else a test over the whole box of the path, then the vertices.
- **The fallback.** A command that fails is replaced by the joint box's hardest deceleration,
  ``clip(0, lb, ub)``, which is the previous command's next braking step. That previous command
  passed the check (or was itself such a step), so the new path is the rest of a path already
  checked: along any trajectory the servo commanded from rest, no point crosses its plane from
  the allowed side and none past it goes deeper. The fallback is inside the joint box, so the
  joint limits keep their guarantees.

Limits (stated in docs/servo.md): the path is the one the servo commands (a measured ``q`` that
differs from it by tracking error is a new start); the check is sufficient, not necessary, so
near a plane at speed it brakes earlier than an exact reachability test would.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from qpflip.config import NQ, LimitsConfig
from qpflip.servo.constraints import ConstraintStack
from qpflip.servo.robot import FingerRobot

try:  # the compiled kernel (servo/_kernel.c); optional: the Python path gives the same decisions
    from qpflip.servo._kernel import StopKernel as _StopKernel
except ImportError:  # pragma: no cover - where the extension was not built
    _StopKernel = None  # type: ignore[assignment,misc]

_LOCAL = pin.LOCAL


class StoppingCheck:
    """Whether the arm, braking at its joint caps after a command, keeps every point off its plane.

    The arithmetic is summed in a fixed order (the joints', from the first product), which the
    compiled kernel (``StopKernel`` in servo/_kernel.c) repeats: both paths take the same
    decisions, bit for bit (tests/test_servo_kernel.py).

    Args:
        stack: The servo's constraint rows (their constraints' bounds and exact values).
        limits: Joint limits (the velocity caps bound the path's length; the acceleration caps
            are its braking).
        dt: Control period [s].
        refinements: Most exact kinematics passes along one path before a command is rejected.
        compiled: Use the compiled kernel when it was built.

    Attributes:
        checks: Commands checked against the rows' exact values (the others passed :meth:`far`).
        rejections: Commands rejected.
        failed: Names of the constraints whose bound failed at the last rejection.
    """

    SAFETY = 1.0 - 1e-9
    """The braking of the path uses ``SAFETY * a_i``: its displacements cover the commands'
    rounding (the box's acceleration bound is ``qd_prev - a dt`` to rounding)."""

    def __init__(
        self,
        stack: ConstraintStack,
        limits: LimitsConfig,
        dt: float,
        refinements: int = 6,
        *,
        compiled: bool = False,
    ) -> None:
        self.stack = stack
        self.dt = float(dt)
        self.refinements = int(refinements)
        self._a_dt = np.asarray(limits.acceleration_max, dtype=float) * self.dt * self.SAFETY
        v_max = np.asarray(limits.velocity_max, dtype=float)
        # The longest path a command within the velocity caps can have (+1: rounding of the ceil).
        self.max_vertices = math.ceil(float(np.max(v_max / self._a_dt))) + 1
        cons = stack.constraints
        m = len(cons)
        self._lipschitz = np.ascontiguousarray(np.array([c.lipschitz for c in cons]).reshape(m, NQ))
        self._Lambda = np.ascontiguousarray(np.array([c.curvature for c in cons]).reshape(m, NQ, NQ))
        self._D = np.zeros((self.max_vertices, NQ))
        self._robot: FingerRobot | None = None
        self._kernel = (
            _StopKernel(self._a_dt, self.dt, self._lipschitz, self._Lambda, self._D)
            if compiled and _StopKernel is not None and m > 0
            else None
        )
        self.compiled = self._kernel is not None
        self.checks = 0
        self.rejections = 0
        self.failed: tuple[str, ...] = ()

    # -- the four computations (the compiled kernel repeats them, in this order) --------------------

    def displacements(self, v: np.ndarray) -> np.ndarray:
        """(n, 6) ``|q_j - q|`` at the path's vertices ``j = 1..n`` for the command ``v`` (the last
        row: where the arm comes to rest; no rows when ``v = 0``).

        Raises:
            ValueError: ``v`` is not finite or beyond the velocity caps (longer than
                :attr:`max_vertices`).
        """
        n = self._vertices(v)
        if n < 0:
            raise ValueError(
                f"no stopping path for the command {np.asarray(v).tolist()}: "
                "not finite, or past the velocity caps"
            )
        return self._D[:n].copy()

    def _vertices(self, v: np.ndarray) -> int:
        """The path's vertex count ``n`` for ``v``, its displacements in the first ``n`` rows of the
        buffer; -1 (nothing written) if ``v`` is not finite or its path longer than the buffer."""
        if self._kernel is not None:
            return int(self._kernel.vertices(v))
        speed = np.abs(v)
        if not np.isfinite(speed).all():
            return -1
        n = math.ceil(float(np.max(speed / self._a_dt)))
        if n > self.max_vertices:
            return -1
        steps = np.maximum(speed - np.arange(n)[:, None] * self._a_dt, 0.0)
        D = self._D[:n]
        np.cumsum(steps, axis=0, out=D)
        D *= self.dt
        return n

    def total(self, v: np.ndarray) -> np.ndarray:
        """(6,) ``|q_rest - q|``: the path's whole displacement per joint, in closed form."""
        speed = np.abs(v)
        a_dt = self._a_dt
        k = np.ceil(speed / a_dt)
        return self.dt * (k * speed - a_dt * k * (k - 1.0) * 0.5)

    def far(self, q: np.ndarray, v: np.ndarray) -> bool:
        """True if the path of ``v`` from ``q`` keeps off every plane by the Lipschitz bounds alone,
        from the last exact values of the stack (``c_ref`` at ``q_ref``): ``c_ref - L (|q - q_ref|
        + D_total) >= 0`` for every constraint. No kinematics."""
        stack = self.stack
        if self._kernel is not None:
            return bool(self._kernel.far(q, stack.q_ref, v, stack.c_ref))
        reach = np.abs(q - stack.q_ref) + self.total(v)
        L = self._lipschitz
        acc = L[:, 0] * reach[0]
        for i in range(1, NQ):
            acc += L[:, i] * reach[i]
        low = stack.c_ref - acc
        return bool((low >= 0.0).all())

    def _box(self, c: np.ndarray, g: np.ndarray, v: np.ndarray, E: np.ndarray) -> bool:
        """Over the whole box ``q + sign(v) [0, E]``: every row with ``c >= 0`` keeps it (``c +
        sum_i min(0, g_i sign(v_i)) E_i - E' Lambda E / 2 >= 0``), and every row with ``c < 0``
        never goes deeper (each moving joint takes it out: ``g_i sign(v_i) - (Lambda E)_i >= 0``
        where ``E_i > 0``, so ``c`` never decreases along any path in the box that moves each
        joint one way)."""
        if self._kernel is not None:
            return bool(self._kernel.box(c, g, v, E))
        ga = g * np.sign(v)
        out = c >= 0.0
        neg = np.minimum(ga, 0.0)
        lin = neg[:, 0] * E[0]
        for i in range(1, NQ):
            lin += neg[:, i] * E[i]
        low = c + lin - 0.5 * self._bilinear(self._Lambda, E[None, :], E[None, :])[:, 0]
        LE = self._Lambda[:, :, 0] * E[0]
        for k in range(1, NQ):
            LE += self._Lambda[:, :, k] * E[k]
        outward = ((ga - LE) >= 0.0) | (E == 0.0)
        return bool(np.all(np.where(out, low >= 0.0, outward.all(axis=1))))

    @staticmethod
    def _bilinear(Lam: np.ndarray, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
        """(r, n) ``Y_s' Lambda_j X_s`` for the rows ``Lambda_j`` of ``Lam`` (r, 6, 6) and the
        points ``X_s``, ``Y_s`` (n, 6): ``sum_i (sum_k Lambda_j[i, k] X_s[k]) Y_s[i]`` in that order
        (each sum from its first product, as the compiled kernel)."""
        inner = Lam[:, :, 0, None] * X[None, None, :, 0]  # (r, 6, n): (Lambda X)_i
        for k in range(1, NQ):
            inner += Lam[:, :, k, None] * X[None, None, :, k]
        total = inner[:, 0] * Y[None, :, 0]
        for i in range(1, NQ):
            total += inner[:, i] * Y[None, :, i]
        return total

    def _bounds(
        self, c: np.ndarray, g: np.ndarray, v: np.ndarray, rel: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(m, n) at the vertices ``q_a + sign(v) rel_s`` (``rel`` (n, 6), from the expansion point
        ``q_a`` with values ``c``, ``g``): the lower bound of every row's ``c``, and the lower bound
        of its increase over the segment from the vertex before (``rel_{s-1}``, the expansion point
        itself for ``s = 0``), at every point of that segment:
        ``(g sign(v)) . d - (Lambda rel_{s-1}) . d - d' Lambda d``, ``d = rel_s - rel_{s-1}``."""
        ga = g * np.sign(v)
        lin = ga[:, 0, None] * rel[None, :, 0]
        for i in range(1, NQ):
            lin += ga[:, i, None] * rel[None, :, i]
        low = c[:, None] + lin
        low -= 0.5 * self._bilinear(self._Lambda, rel, rel)
        prev = np.zeros_like(rel)
        prev[1:] = rel[:-1]
        step = rel - prev
        inc = ga[:, 0, None] * step[None, :, 0]
        for i in range(1, NQ):
            inc += ga[:, i, None] * step[None, :, i]
        inc -= self._bilinear(self._Lambda, prev, step)
        inc -= self._bilinear(self._Lambda, step, step)
        return low, inc

    @staticmethod
    def _vertex_passes(low: np.ndarray, inc: np.ndarray, phase: np.ndarray) -> np.ndarray | None:
        """One vertex: the rows' phases after it, or None if a row fails. Phase 1 (on the allowed
        side): ``low >= 0``. Phase 0 (past the plane): never deeper on the segment, ``inc >= 0``;
        it becomes 1 where ``low >= 0``."""
        held = phase == 1.0
        if np.any(held & ~(low >= 0.0)) or np.any(~held & ~(inc >= 0.0)):
            return None
        return np.where(held | (low >= 0.0), 1.0, 0.0)

    def _scan(
        self,
        c: np.ndarray,
        g: np.ndarray,
        v: np.ndarray,
        phase: np.ndarray,
        n: int,
        start: int,
        base: np.ndarray,
    ) -> int:
        """The first vertex ``start + r`` (its ``r``) of the ``n`` in the buffer where a row fails
        (:meth:`_vertex_passes`), bounds from ``(c, g)`` at ``q + sign(v) base``; -1 if none does.
        ``phase`` (m,) is updated in place to the rows' phases after the last vertex that passed."""
        if self._kernel is not None:
            return int(self._kernel.scan(c, g, v, phase, start, n, base))
        low, inc = self._bounds(c, g, v, self._D[start:n] - base)
        for r in range(n - start):
            after = self._vertex_passes(low[:, r], inc[:, r], phase)
            if after is None:
                return r
            phase[:] = after
        return -1

    # -- the check ---------------------------------------------------------------------------------

    def holds(self, robot: FingerRobot, q: np.ndarray, v: np.ndarray, c: np.ndarray, g: np.ndarray) -> bool:
        """The check of the module docstring for the command ``v`` at ``q``.

        Args:
            robot: The servo's kinematics (its model; the refinements use a workspace of their own).
            q: (6,) joint positions [rad].
            v: (6,) the command [rad/s].
            c, g: (m,) and (m, 6) every constraint's value and gradient at ``q`` (not changed).

        Returns:
            Whether along the whole path no constraint is crossed and none past its plane goes
            deeper: those with ``c >= 0`` keep it, those with ``c < 0`` never decrease until they
            are back, and then stay back (False for a command that is not finite or beyond the
            velocity caps).
        """
        self.checks += 1
        n = self._vertices(v)
        if n <= 0:
            if n < 0:
                self._reject(("(the command is not finite or past the velocity caps)",))
            return n == 0
        D = self._D
        if self._box(c, g, v, D[n - 1]):
            return True
        sign = np.sign(v)
        base = np.zeros(NQ)
        start = 0
        c_a, g_a = c, g
        phase = np.where(c >= 0.0, 1.0, 0.0)
        for attempt in range(self.refinements + 1):
            first = self._scan(c_a, g_a, v, phase, n, start, base)
            if first < 0:
                return True
            if first == 0 or attempt == self.refinements:
                low, inc = self._bounds(c_a, g_a, v, D[start : start + first + 1] - base)
                held = phase == 1.0
                failing = (held & ~(low[:, -1] >= 0.0)) | (~held & ~(inc[:, -1] >= 0.0))
                self._reject(tuple(self.stack.names[j] for j in np.flatnonzero(failing).tolist()))
                return False
            # Expand again, exactly, at the last vertex that passed (``phase`` is the rows' there).
            base = D[start + first - 1].copy()
            start += first
            c_a, g_a = self._exact(robot, q + sign * base)
        return False  # pragma: no cover - the loop returns

    def _reject(self, names: tuple[str, ...]) -> None:
        self.rejections += 1
        self.failed = names

    def _exact(self, robot: FingerRobot, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Every constraint's ``(c, g)`` at ``q`` on a workspace of this check's own (copies)."""
        if self._robot is None or self._robot.model is not robot.model:
            self._robot = robot.clone()
        other = self._robot
        pin.computeJointJacobians(other.model, other.data, q)
        J = pin.getFrameJacobian(other.model, other.data, other.finger_id, _LOCAL)
        c, g = self.stack.exact_values(other, J)
        return c.copy(), g.copy()
