"""Least-squares Bezier fit of the page-edge markers (paper sec. IV, fig. 5).

The paper parameterises the measured edge by a Bezier curve whose control polygon gives the
shape features of eq. (7). Here the fit is a linear least-squares problem in the Bernstein
basis: with data points Q_k and parameters t_k, minimise sum_k |B(t_k) - Q_k|^2 over the
control points P_0..P_n, where B(t) = sum_j C(n, j) t^j (1 - t)^(n - j) P_j.

Choices (see docs/vision.md):
- End points anchored by default: P_0 = Q_0 (the marker at the spine) and P_n = Q_last (the
  free edge). The fit then solves only for the inner control points, and the control polygon
  starts and ends on the page, as in the paper's fig. 5.
- Parameters are chord length (t_k proportional to the cumulative polyline length) by
  default. Optionally they are corrected: Hoschek's method (each inner t_k takes a Newton
  step toward the foot point of Q_k on the current curve, then the control points are
  refitted) or a joint Gauss-Newton/Levenberg-Marquardt step on parameters and control
  points, which converges to the same orthogonal-distance fit much faster. The end
  parameters stay at 0 and 1. Chord length stays the default because, with only 7 markers,
  the orthogonal-distance fit is ill-conditioned in the control points (see docs/vision.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from math import comb

import numpy as np

from qpflip.errors import ConfigError, ShapeError

_REPARAM = ("gauss_newton", "hoschek", "none")


@dataclass(frozen=True, slots=True)
class BezierFitConfig:
    """How to fit: degree, end anchoring and parameter correction.

    Attributes:
        degree: Curve degree n (3 = cubic, the paper's choice); n + 1 control points.
        anchor_ends: Pin P_0 and P_n to the first and last data point.
        reparam: Parameter correction after chord length: ``"none"`` (default: a linear,
            well-conditioned map from markers to control points), ``"hoschek"`` (Newton
            point projection, then refit; slow linear convergence) or ``"gauss_newton"``
            (joint step on control points and parameters; converges in ~5 steps to the
            orthogonal-distance fit, which with 7 markers is ill-conditioned: X_c noise
            grows 4-30x, see docs/vision.md).
        reparam_iterations: Maximum correction sweeps.
        reparam_tol: Stop the sweeps when no parameter moves by more than this.
    """

    degree: int = 3
    anchor_ends: bool = True
    reparam: str = "none"
    reparam_iterations: int = 8
    reparam_tol: float = 1e-9


@dataclass(frozen=True, slots=True)
class BezierFit:
    """A fitted curve.

    Attributes:
        control_points: (degree + 1, 2) control points [px], P_0 at the spine end.
        params: (N,) curve parameter of each data point, in [0, 1].
        residual_rms_px: RMS distance |B(t_k) - Q_k| over the data points [px].
        iterations: Parameter-correction sweeps performed.
    """

    control_points: np.ndarray
    params: np.ndarray
    residual_rms_px: float
    iterations: int


def _binomials(m: int) -> np.ndarray:
    """C(m, j), j = 0..m."""
    return np.array([comb(m, j) for j in range(m + 1)], float)


def _difference(m: int) -> np.ndarray:
    """(m, m + 1) forward-difference operator: (D P)_j = P_{j+1} - P_j."""
    return np.eye(m, m + 1, 1) - np.eye(m, m + 1)


def chord_length_params(points: np.ndarray) -> np.ndarray:
    """Chord-length parameters: cumulative polyline length normalised to [0, 1]."""
    seg = np.sqrt(np.sum(np.diff(points, axis=0) ** 2, axis=1))
    total = float(seg.sum())
    if not total > 0.0:
        raise ShapeError("all data points coincide; a curve needs at least two distinct points")
    return np.concatenate([[0.0], np.cumsum(seg) / total])


class BezierFitter:
    """Fits Bezier curves of one configured degree.

    Binomial tables and the derivative operators are built once: B'(t) = b_{n-1}(t) M1 P and
    B''(t) = b_{n-2}(t) M2 P with constant M1 = n D, M2 = (n - 1) D M1 (D: forward difference).
    """

    def __init__(self, config: BezierFitConfig | None = None):
        self.config = cfg = config or BezierFitConfig()
        if cfg.degree < 1:
            raise ConfigError(f"BezierFitConfig.degree must be >= 1, got {cfg.degree}")
        if cfg.reparam_iterations < 0:
            raise ConfigError("BezierFitConfig.reparam_iterations must be >= 0")
        if cfg.reparam not in _REPARAM:
            raise ConfigError(f"BezierFitConfig.reparam must be one of {_REPARAM}, got {cfg.reparam!r}")
        n = cfg.degree
        self._n = n
        self._coef = [_binomials(m) for m in range(n + 1)]
        self._m1 = n * _difference(n)
        self._m2 = (n - 1) * _difference(n - 1) @ self._m1 if n >= 2 else np.zeros((0, n + 1))
        self._free = slice(1, n) if cfg.anchor_ends else slice(0, n + 1)

    @property
    def min_points(self) -> int:
        """Fewest data points that determine the curve (degree + 1, anchored or not)."""
        return self._n + 1

    def basis(self, t: np.ndarray, degree: int | None = None) -> np.ndarray:
        """(N, m + 1) Bernstein matrix b_{j,m}(t_k), m = ``degree`` <= fit degree (default)."""
        m = self._n if degree is None else degree
        tp, sp = self._powers(np.asarray(t, float))
        return self._bernstein(tp, sp, m)

    def evaluate(self, control_points: np.ndarray, t: np.ndarray) -> np.ndarray:
        """(N, 2) curve points B(t_k) [px] of a curve with the fit's degree."""
        return self.basis(t) @ control_points

    def fit(self, points: np.ndarray, params: np.ndarray | None = None) -> BezierFit:
        """Fit control points to (N, 2) data points [px], ordered from the spine end.

        Args:
            points: (N, 2) data points, N >= degree + 1, first point at the spine end.
            params: Optional (N,) known parameters in [0, 1]; given, no correction is done.

        Raises:
            ShapeError: wrong shape, non-finite values, too few or coincident points.
        """
        q = self._check_points(points)
        if params is not None:
            t = np.asarray(params, dtype=float)
            if t.shape != (len(q),):
                raise ShapeError(f"params must have shape ({len(q)},), got {t.shape}")
            a = self.basis(t)
            return self._record(q, t, a, self._solve(q, a), 0)
        cfg = self.config
        t = chord_length_params(q)
        a = self.basis(t)
        ctrl = self._solve(q, a)
        if cfg.reparam == "none" or len(q) <= self.min_points:
            return self._record(q, t, a, ctrl, 0)
        step = self._gauss_newton_step if cfg.reparam == "gauss_newton" else self._hoschek_step
        cost, lam, done = _cost(a @ ctrl - q), 1e-6, 0
        for done in range(1, cfg.reparam_iterations + 1):  # noqa: B007 (read after the loop)
            t_new = step(q, t, ctrl, lam)
            a_new = self.basis(t_new)
            ctrl_new = self._solve(q, a_new)
            cost_new = _cost(a_new @ ctrl_new - q)
            if cost_new > cost:  # Levenberg-Marquardt: reject, damp harder, retry
                lam *= 10.0
                if lam > 1e4:
                    break
                continue
            moved = float(np.max(np.abs(t_new - t)))
            t, a, ctrl, cost, lam = t_new, a_new, ctrl_new, cost_new, max(lam * 0.1, 1e-9)
            if moved < cfg.reparam_tol:
                break
        return self._record(q, t, a, ctrl, done)

    def _check_points(self, points: np.ndarray) -> np.ndarray:
        q = np.asarray(points, dtype=float)
        if q.ndim != 2 or q.shape[1] != 2:
            raise ShapeError(f"points must be an (N, 2) array of pixels; got shape {q.shape}")
        if len(q) < self.min_points:
            raise ShapeError(
                f"a degree-{self._n} Bezier fit needs at least {self.min_points} "
                f"points, got {len(q)}; detect more markers or lower BezierFitConfig.degree"
            )
        if not np.all(np.isfinite(q)):
            raise ShapeError("points contain NaN or inf; pass finite pixel coordinates")
        return q

    def _powers(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """t^j and (1 - t)^j, j = 0..n, by repeated products (no float pow)."""
        return np.vander(t, self._n + 1, increasing=True), np.vander(1.0 - t, self._n + 1, increasing=True)

    def _bernstein(self, tp: np.ndarray, sp: np.ndarray, m: int) -> np.ndarray:
        if not 0 <= m <= self._n:
            raise ConfigError(f"basis degree must be in [0, {self._n}], got {m}")
        return self._coef[m] * tp[:, : m + 1] * sp[:, m::-1]

    def _derivative_bases(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, n + 1) matrices mapping control points to B'(t_k) and B''(t_k)."""
        tp, sp = self._powers(t)
        d1 = self._bernstein(tp, sp, self._n - 1) @ self._m1
        if self._n < 2:
            return d1, np.zeros_like(d1)
        return d1, self._bernstein(tp, sp, self._n - 2) @ self._m2

    def _solve(self, q: np.ndarray, a: np.ndarray) -> np.ndarray:
        """Linear least squares for the free control points (normal equations)."""
        free = a[:, self._free]
        rhs = q
        if self.config.anchor_ends:
            rhs = q - np.outer(a[:, 0], q[0]) - np.outer(a[:, -1], q[-1])
        try:
            sol = np.linalg.solve(free.T @ free, free.T @ rhs)
        except np.linalg.LinAlgError:
            sol = np.linalg.lstsq(free, rhs, rcond=None)[0]
        if not self.config.anchor_ends:
            return sol
        return np.vstack([q[0], sol, q[-1]])

    def _hoschek_step(self, q: np.ndarray, t: np.ndarray, ctrl: np.ndarray, lam: float) -> np.ndarray:
        """Hoschek: a Newton step of each inner t_k on (B(t) - Q_k) . B'(t) = 0, shrunk by
        1 / (1 + lam) when a previous step was rejected."""
        ti = t[1:-1]
        err = self.evaluate(ctrl, ti) - q[1:-1]
        d1, d2 = self._derivative_bases(ti)
        b1, b2 = d1 @ ctrl, d2 @ ctrl
        f = np.sum(err * b1, axis=1)
        df = np.sum(b1 * b1, axis=1) + np.sum(err * b2, axis=1)
        safe = df > 1e-12
        out = t.copy()
        step = np.where(safe, f / np.where(safe, df, 1.0), 0.0) / (1.0 + lam)
        out[1:-1] = np.clip(ti - step, 0.0, 1.0)
        return out

    def _gauss_newton_step(self, q: np.ndarray, t: np.ndarray, ctrl: np.ndarray, lam: float) -> np.ndarray:
        """Joint Gauss-Newton step on the free control points and the inner parameters.

        Same stationary point as Hoschek's correction (each residual orthogonal to the curve)
        but quadratic convergence for small residuals. Marquardt damping ``lam`` (relative to
        the diagonal) keeps nearly rank-deficient systems (few points) well posed; only the
        parameter part of the step is kept, the control points are re-solved exactly.
        """
        m = len(q) - 2
        a = self.basis(t)
        free = a[:, self._free]
        k = free.shape[1]
        jac = np.zeros((len(q), 2, 2 * k + m))
        jac[:, 0, :k] = free
        jac[:, 1, k : 2 * k] = free
        inner = np.arange(1, len(q) - 1)
        jac[inner, :, 2 * k + np.arange(m)] = self._derivative_bases(t[1:-1])[0] @ ctrl
        jac = jac.reshape(2 * len(q), -1)
        h = jac.T @ jac
        h[np.diag_indices_from(h)] *= 1.0 + lam
        try:
            delta = np.linalg.solve(h, -(jac.T @ (a @ ctrl - q).ravel()))
        except np.linalg.LinAlgError:
            return t
        out = t.copy()
        out[1:-1] = np.clip(t[1:-1] + delta[2 * k :], 0.0, 1.0)
        return out

    def _record(self, q: np.ndarray, t: np.ndarray, a: np.ndarray, ctrl: np.ndarray, iters: int) -> BezierFit:
        rms = float(np.sqrt(_cost(a @ ctrl - q) / len(q)))
        return BezierFit(ctrl, t, rms, iters)


def _cost(res: np.ndarray) -> float:
    return float(np.sum(res * res))


def bezier_points(control_points: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(N, 2) points B(t_k) of the Bezier curve with the given (n + 1, 2) control points."""
    ctrl = np.asarray(control_points, dtype=float)
    n = len(ctrl) - 1
    t = np.asarray(t, dtype=float)
    tp, sp = np.vander(t, n + 1, increasing=True), np.vander(1.0 - t, n + 1)
    return (_binomials(n) * tp * sp) @ ctrl


def fit_bezier(
    points: np.ndarray, config: BezierFitConfig | None = None, params: np.ndarray | None = None
) -> BezierFit:
    """Convenience: ``BezierFitter(config).fit(points, params)``."""
    return BezierFitter(config).fit(points, params)
