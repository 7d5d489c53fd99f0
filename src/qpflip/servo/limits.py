r"""Joint velocity boxes that keep every command within the joint limits (docs/design.md sec. 4).

For joint i with working range shrunk by the margin, ``[q_lo, q_hi] = [q_min + m, q_max - m]``,
the command qd_i is boxed by the intersection of

- **velocity**: :math:`|\dot q_i| \le \dot q_{max,i}`;
- **acceleration**: :math:`|\dot q_i - \dot q_{prev,i}| \le a_{max,i}\,\Delta t`;
- **position with braking distance**: :math:`-b(q_i - q_{lo,i}) \le \dot q_i \le b(q_{hi,i} - q_i)`.

Braking bound. The continuous rule :math:`|\dot q| \le \sqrt{2 a d}` assumes the velocity
changes continuously. A velocity held for one period :math:`\Delta t` can overshoot it by up to
:math:`a \Delta t^2 / 8`, and near the limit (:math:`d < a\Delta t^2`) it does not even bound the
position step :math:`\dot q \Delta t`. qpflip uses a discrete-time bound instead: from velocity v,
braking at the fastest allowed rate covers :math:`\Delta t \sum_{k \ge 0} \max(v - k a\Delta t, 0)
\le \frac{v(v + a\Delta t)}{2a} + \frac{a\Delta t^2}{8}`, so

.. math::  b(d) = \max\Big(\tfrac12\big(\sqrt{8 a d} - a\Delta t\big),\ \min(d/\Delta t,\ a\Delta t)\Big)

is a velocity from which the joint can always stop before the limit (the second term: one step,
then zero). It implies the position bound :math:`\dot q\,\Delta t \le d`, and it is recursively
feasible: with :math:`v = b(d)`, :math:`b(d - v\Delta t) = v - a\Delta t` exactly, so if the
previous command respected it, ``qd_prev - a dt`` respects it at the next state and the boxes
keep intersecting along any trajectory the servo itself commanded (``tests/test_limits.py``).
Beyond the limit (d < 0) the bound is :math:`d/\Delta t` (come back within one period).
Far from the limit, ``b(d) >= qd_max`` and the bound is inactive; :meth:`JointVelocityBox.compute`
skips it then (``d >= (2 qd_max + a dt)^2 / (8 a)``), which is exact, not an approximation.

Conflicts. When the boxes do not intersect (the joint starts outside its range, or moves too
fast toward a limit because of a state the servo did not command), qpflip does not raise. It
resolves them by a fixed priority:

1. the velocity cap is never broken (it is the hardware's limit);
2. the acceleration cap is kept whenever it is compatible with 1 (it is not only when
   ``|qd_prev|`` itself exceeds the velocity cap by more than ``a dt``);
3. within 1 and 2, the command is the one closest to the position/braking box, i.e. the
   hardest allowed deceleration toward the feasible set.

The returned box is then a single point per conflicting joint, and :attr:`conflict` names them.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from enum import IntEnum

import numpy as np

from qpflip.config import NQ, LimitsConfig
from qpflip.errors import NonFiniteInputError

try:  # the ufunc behind np.clip: one C call (np.clip itself is a Python wrapper, ~5x slower)
    from numpy._core.umath import clip as _clip  # type: ignore[attr-defined]
except ImportError:  # pragma: no cover - numpy < 2
    from numpy.core.umath import clip as _clip  # type: ignore[no-redef]


class Bound(IntEnum):
    """Which constraint sets a side of a joint's velocity box."""

    VELOCITY = 1
    ACCELERATION = 2
    POSITION = 3
    CONFLICT = 4  # boxes did not intersect: resolved by the priority above


_CONFLICT, _POSITION, _VELOCITY, _ACCELERATION = (
    b.name.lower() for b in (Bound.CONFLICT, Bound.POSITION, Bound.VELOCITY, Bound.ACCELERATION)
)


def braking_velocity(d: np.ndarray, a: np.ndarray, dt: float) -> np.ndarray:
    """Discrete braking bound ``b(d)`` of the module docstring; ``d / dt`` where ``d < 0``.

    Args:
        d: Distance left to the limit [rad] (negative: already beyond it).
        a: Acceleration cap [rad/s^2], same shape as ``d`` (or broadcastable).
        dt: Control period [s].
    """
    a_dt = a * dt
    sqrt_branch = 0.5 * (np.sqrt(8.0 * a * np.maximum(d, 0.0)) - a_dt)
    b = np.maximum(sqrt_branch, np.minimum(d / dt, a_dt))
    return np.where(d < 0.0, d / dt, b)


class BoundConstraint(ABC):
    """A constraint that contributes joint-velocity bounds ``lb <= qd <= ub`` to the QP (the other
    kind contributes inequality rows: :class:`qpflip.servo.constraints.ScalarConstraint`)."""

    lb: np.ndarray
    ub: np.ndarray
    conflict: np.ndarray
    any_conflict: bool

    @abstractmethod
    def compute(self, q: np.ndarray, qd_prev: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """This cycle's ``(lb, ub)`` at state ``(q, qd_prev)``; ``lb <= ub`` always."""


class JointVelocityBox(BoundConstraint):
    """Per-cycle velocity bounds ``lb <= qd <= ub`` for the QP, with buffers reused every call.

    The position/braking, velocity and acceleration boxes of the module docstring, intersected.

    Attributes:
        limits: The joint limits.
        dt: Control period [s].
        lb, ub: The last computed bounds (owned buffers, overwritten by :meth:`compute`).
        conflict: Boolean mask of joints whose boxes did not intersect at the last call.
    """

    _SAFETY = 1.0 - 1e-9  # keep a hair inside the braking bound against rounding

    def __init__(self, limits: LimitsConfig, dt: float) -> None:
        self.limits = limits
        self.dt = float(dt)
        self.q_lo = limits.q_min + limits.position_margin
        self.q_hi = limits.q_max - limits.position_margin
        self.v_max = np.asarray(limits.velocity_max, dtype=float)
        self._neg_v_max = -self.v_max
        self.a_max = np.asarray(limits.acceleration_max, dtype=float)
        self.a_dt = self.a_max * self.dt
        # Plain-float copies for :meth:`explain` (per-joint scalar arithmetic, no numpy calls).
        self._q_lo_l, self._q_hi_l = self.q_lo.tolist(), self.q_hi.tolist()
        self._v_max_l, self._a_max_l = self.v_max.tolist(), self.a_max.tolist()
        # Distance beyond which b(d) >= v_max + a dt, so the position box cannot bind.
        self.d_far = (2.0 * (self.v_max + self.a_dt) + self.a_dt) ** 2 / (8.0 * self.a_max)
        self.conflict = np.zeros(NQ, dtype=bool)
        self.any_conflict = False  # whether ``conflict`` has any True entry (read without numpy)
        # One matrix-vector product per cycle, on x = [q; qd_prev; 1], gives
        #   rows 0..11:  [qd_prev - a dt; qd_prev + a dt]   (then clipped to +-v_max: lb and ub)
        #   rows 12..35: slack, >= 0 everywhere iff every joint is far from its limits and
        #                |qd_prev| <= v_max + a dt, so that no box can conflict and the
        #                position box cannot bind (the fast path).
        eye, zero = np.eye(NQ), np.zeros((NQ, NQ))
        v_reach = self.v_max + self.a_dt
        rows_bounds = np.block([[zero, eye, -self.a_dt[:, None]], [zero, eye, self.a_dt[:, None]]])
        rows_slack = np.column_stack(
            [
                np.block([[eye, zero], [-eye, zero], [zero, eye], [zero, -eye]]),
                np.concatenate([-(self.q_lo + self.d_far), self.q_hi - self.d_far, v_reach, v_reach]),
            ]
        )
        self._affine = np.vstack([rows_bounds, rows_slack])
        self._out = np.zeros(len(self._affine))
        self._set_views()
        self._clip_lo = np.concatenate([self._neg_v_max, self._neg_v_max])
        self._clip_hi = np.concatenate([self.v_max, self.v_max])
        self._state = np.zeros(2 * NQ + 1)  # [q; qd_prev; 1]; zeros: no denormal garbage
        self._state[-1] = 1.0

    def position_box(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Position + braking-distance box ``[-b(q - q_lo), b(q_hi - q)]`` (new arrays)."""
        p_hi = braking_velocity(self.q_hi - q, self.a_max, self.dt) * self._SAFETY
        p_lo = -braking_velocity(q - self.q_lo, self.a_max, self.dt) * self._SAFETY
        return p_lo, p_hi

    def attach(self, out: np.ndarray) -> None:
        """Keep ``affine @ [q; qd_prev; 1]`` in ``out`` (a contiguous (36,) view owned by the caller).

        :class:`~qpflip.servo.qp.QPServo` stacks these rows under its cost's and computes all of
        them with one matrix-vector product per cycle, then calls :meth:`finish`.
        """
        if out.shape != self._out.shape or not out.flags.c_contiguous:
            raise ValueError(f"the box buffer must be a contiguous {self._out.shape} array")
        self._out = out
        self._set_views()

    def _set_views(self) -> None:
        out = self._out
        self._flat_bounds = out[: 2 * NQ]  # [lb; ub], 1-D: ufuncs on it are ~2x faster than on (2, 6)
        self._bounds = self._flat_bounds.reshape(2, NQ)  # a contiguous view: [lb; ub]
        self.lb, self.ub = self._bounds[0], self._bounds[1]
        self._slack = out[2 * NQ :]

    def compute(self, q: np.ndarray, qd_prev: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Bounds for this cycle; conflicts resolved by the documented priority.

        Args:
            q: (6,) measured joint positions [rad].
            qd_prev: (6,) previous velocity command [rad/s].

        Returns:
            ``(lb, ub)``, owned buffers valid until the next call; ``lb <= ub`` always.

        Raises:
            NonFiniteInputError: if ``q`` or ``qd_prev`` holds NaN or inf (no bound can be derived).
        """
        x = self._state
        x[:NQ] = q
        x[NQ:-1] = qd_prev
        if not math.isfinite(x.dot(x)):  # ndarray.dot: the BLAS call of ``@``, less overhead
            self._raise_nonfinite(q, qd_prev)
        self._affine.dot(x, self._out)
        return self.finish(q, qd_prev)

    def finish(self, q: np.ndarray, qd_prev: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`compute` once the buffer holds ``affine @ [q; qd_prev; 1]`` (see :meth:`attach`).

        The fast path is taken only if every slack row is >= 0, which a NaN or inf in the state
        never satisfies (NaN compares false, inf drives a slack row to -inf); the other path checks
        finiteness (the test of :meth:`compute`) before any bound is derived. Callers check the
        state first anyway: an inf times the product's zeros would raise a floating-point warning.
        """
        bounds = self._flat_bounds  # velocity and acceleration boxes: clip(qd_prev -/+ a dt, +-v_max)
        _clip(bounds, self._clip_lo, self._clip_hi, bounds)
        slack = self._slack
        if slack[slack.argmin()] >= 0.0:  # argmin: one call, and the first NaN if there is one
            if self.any_conflict:
                self.conflict[:] = False
                self.any_conflict = False
            return self.lb, self.ub
        x = self._state
        x[:NQ] = q
        x[NQ:-1] = qd_prev
        if not math.isfinite(x.dot(x)):
            self._raise_nonfinite(q, qd_prev)
        return self._compute_near_limits(q, qd_prev)

    @staticmethod
    def _raise_nonfinite(q: np.ndarray, qd_prev: np.ndarray) -> None:
        raise NonFiniteInputError(
            f"joint state contains NaN/inf (or huge) values: q={np.asarray(q).tolist()}, "
            f"qd_prev={np.asarray(qd_prev).tolist()}; no command was produced: stop the rig"
        )

    def copy_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of the last ``(lb, ub)``: two rows of one new (2, 6) array (one copy call)."""
        both = self._bounds.copy()
        return both[0], both[1]

    def _compute_near_limits(self, q: np.ndarray, qd_prev: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The boxes intersected near the limits, by the documented priority, joint by joint on
        plain floats: the operations of the array form (:meth:`position_box` and numpy's
        ``clip``, ``maximum``, ``minimum``, ``where``), ties and signed zeros included (numpy's
        ``maximum(x, y)`` is ``x if x > y else y``, its ``minimum`` ``x if x < y else y``), so
        the same bits (``tests/test_limits.py`` compares them); ~10 us instead of ~40 for six
        joints (issue 15: Shape Control with the camera takes this path on half its cycles)."""
        lo_l, hi_l = self._bounds.tolist()  # the velocity and acceleration boxes, clipped
        q_l, qd_l = q.tolist(), qd_prev.tolist()
        q_lo, q_hi, v_max = self._q_lo_l, self._q_hi_l, self._v_max_l
        braking, safety = self._braking, self._SAFETY
        conflict = [False] * NQ
        for i in range(NQ):
            lo, hi = lo_l[i], hi_l[i]
            if lo > hi:  # |qd_prev| > v_max + a dt: the velocity cap comes first (priority 1)
                v, cap = qd_l[i], v_max[i]
                lo = hi = -cap if v < -cap else (cap if v > cap else v)  # np.clip
            p_hi = braking(q_hi[i] - q_l[i], i) * safety
            p_lo = -braking(q_l[i] - q_lo[i], i) * safety
            too_high = p_hi < lo  # would have to go lower than the velocity/acceleration box allows
            if too_high or p_lo > hi:  # conflict with the position box: the hardest allowed
                conflict[i] = True  # deceleration (priority 3)
                lo = hi = lo if too_high else hi
            else:
                lo = lo if lo > p_lo else p_lo  # np.maximum(lb, p_lo)
                hi = hi if hi < p_hi else p_hi  # np.minimum(ub, p_hi)
            lo_l[i], hi_l[i] = lo, hi
        lb, ub = self.lb, self.ub
        lb[:] = lo_l
        ub[:] = hi_l
        self.conflict[:] = conflict
        self.any_conflict = True in conflict
        return lb, ub

    def explain(
        self,
        q: np.ndarray,
        qd_prev: np.ndarray,
        qd: np.ndarray,
        lb: np.ndarray,
        ub: np.ndarray,
        conflict: np.ndarray,
        tol: float = 1e-9,
    ) -> list[str]:
        """Name the binding bound of each joint for a command ``qd`` in the box ``[lb, ub]``.

        Off the hot path (diagnostics, logs); free joints cost nothing.

        Returns:
            Six strings: ``""`` (free), or ``"<lower|upper>:<velocity|acceleration|position|conflict>"``.
        """
        # Called once per logged cycle: plain floats, and the position box only for the binding
        # joints (the same IEEE operations as :meth:`position_box`, so the same answers).
        q_l, qd_l = np.asarray(q, dtype=float).tolist(), np.asarray(qd, dtype=float).tolist()
        lb_l, ub_l = np.asarray(lb, dtype=float).tolist(), np.asarray(ub, dtype=float).tolist()
        return self.explain_lists(q_l, qd_l, lb_l, ub_l, conflict, tol)

    def explain_lists(
        self,
        q_l: list[float],
        qd_l: list[float],
        lb_l: list[float],
        ub_l: list[float],
        conflict: np.ndarray,
        tol: float = 1e-9,
    ) -> list[str]:
        """:meth:`explain` for plain-float lists (six each); ``conflict`` is read only for a
        binding joint."""
        names = [""] * NQ
        for i in range(NQ):
            v = qd_l[i]
            if v <= lb_l[i] + tol:
                side, bound, p = "lower", lb_l[i], -self._braking(q_l[i] - self._q_lo_l[i], i) * self._SAFETY
            elif v >= ub_l[i] - tol:
                side, bound, p = "upper", ub_l[i], self._braking(self._q_hi_l[i] - q_l[i], i) * self._SAFETY
            else:
                continue
            if conflict[i]:
                kind = _CONFLICT
            elif abs(bound - p) <= tol:
                kind = _POSITION
            elif abs(abs(bound) - self._v_max_l[i]) <= tol:
                kind = _VELOCITY
            else:
                kind = _ACCELERATION
            names[i] = f"{side}:{kind}"
        return names

    def _braking(self, d: float, i: int) -> float:
        """:func:`braking_velocity` of joint ``i`` for one float distance (same operations)."""
        a, dt = self._a_max_l[i], self.dt
        if d < 0.0:
            return d / dt
        a_dt = a * dt
        return max(0.5 * (math.sqrt(8.0 * a * d) - a_dt), min(d / dt, a_dt))
