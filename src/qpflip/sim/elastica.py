"""Closed forms and tables of the planar Euler elastica used by the page model.

Two families, both inextensible and weightless (docs/page_model.md sec. 3):

- :class:`HumpTable` -- the symmetric clamped-clamped elastica (the page buckled between the
  spine and the pad). With the modulus k = sin(alpha/2) (alpha = slope at the inflection
  points) and the complete elliptic integrals K(k), E(k) (Timoshenko & Gere 1961, sec. 2.7;
  Frisch-Fay 1962, ch. 3), for an arc length l and bending stiffness B:

      P = 16 K^2 B / l^2,  chord c = l (2E/K - 1),  end shortening d = l (2 - 2E/K),
      height delta = k l / K,  end moment M = 8 k K B / l = P delta / 2.

  k -> 0 gives Euler's clamped-clamped load 4 pi^2 B / l^2 and delta = (2/pi) sqrt(l d).
- :class:`CantileverTable` -- the elastica clamped at the root and loaded at the tip by a
  force with no tip moment (the lifted page held by the finger; Bisshopp & Drucker 1945 for a
  normal load, any direction here). With phi = theta - beta (beta = direction of the force) and
  sigma = s / s_tip, the equation is phi'' = alpha sin(phi), alpha = F s_tip^2 / B, with
  phi(1) = phi_t, phi'(1) = 0, and theta(0) = 0 fixes beta = -phi(0). A tabulated map
  (alpha, phi_t) -> tip position / s_tip and tip angle, built once by RK4, is inverted by Newton.

Everything here is pure numpy; tables are built lazily once per process (``functools.cache``)
and are read-only. The cantilever table's RK4 grid is also kept on disk once computed
(:mod:`qpflip.sim.grid_cache`), so that later processes read it instead of integrating again.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from functools import cache
from typing import Any

import numpy as np

from qpflip.errors import ConfigError
from qpflip.sim.grid_cache import cached_grid

#: Largest modulus of the hump table: beyond k ~ 0.909 the chord is zero and the loop closes.
HUMP_K_MAX = 0.9


def ellipke(m: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """Complete elliptic integrals K(m), E(m), m = k^2 in [0, 1), by the AGM (A&S 17.6).

    Vectorised; 10 AGM steps give machine precision for m <= 0.999.
    """
    m = np.asarray(m, dtype=float)
    a, b = np.ones_like(m), np.sqrt(1.0 - m)
    c2 = m.copy()
    total, power = 0.5 * c2, 0.5
    for _ in range(10):
        c = 0.5 * (a - b)
        a, b = 0.5 * (a + b), np.sqrt(a * b)
        power *= 2.0
        total = total + power * c * c
    k = np.pi / (2.0 * a)
    return k, k * (1.0 - total)


def ellipk_float(m: float) -> float:
    """K(m) of :func:`ellipke` for one float m: the same AGM steps on floats (each a correctly
    rounded IEEE operation, as numpy's on 0-d arrays: the same value to the bit), ~15x cheaper
    than the array form for a single m (the camera's page curve takes two per frame)."""
    a, b = 1.0, math.sqrt(1.0 - m)
    for _ in range(10):
        a, b = 0.5 * (a + b), math.sqrt(a * b)
    return math.pi / (2.0 * a)


def jacobi_sn(u: np.ndarray, m: float) -> np.ndarray:
    """Jacobi sn(u | m) for an array u and a parameter m in [0, 1), descending AGM (A&S 16.4)."""
    u = np.asarray(u, dtype=float)
    if m < 1e-12:
        return np.sin(u)
    a, b, cs = [1.0], math.sqrt(1.0 - m), [math.sqrt(m)]
    for _ in range(12):
        an = a[-1]
        cs.append(0.5 * (an - b))
        a.append(0.5 * (an + b))
        b = math.sqrt(an * b)
        if abs(cs[-1]) < 1e-15:
            break
    n = len(a) - 1
    phi = (2.0**n) * a[n] * u
    for j in range(n, 0, -1):
        phi = 0.5 * (phi + np.arcsin(np.clip(cs[j] / a[j] * np.sin(phi), -1.0, 1.0)))
    return np.sin(phi)


@dataclass(slots=True)
class HumpState:
    """The clamped-clamped hump for one end shortening (all in SI units).

    Attributes:
        k: Elliptic modulus (0 = flat). force: Axial compression P [N].
        height: Rise delta above the support [m]. moment: End moment M [N m].
        max_slope: Slope at the inflection points, alpha = 2 asin(k) [rad].
    """

    k: float
    force: float
    height: float
    moment: float
    max_slope: float


class HumpTable:
    """The symmetric clamped-clamped elastica as a function of end shortening (closed forms)."""

    def __init__(self, n: int = 2001) -> None:
        k = np.linspace(0.0, HUMP_K_MAX, n)
        kk, ee = ellipke(k * k)
        root_d = np.sqrt(np.maximum(2.0 - 2.0 * ee / kk, 0.0))  # sqrt(d / l), increasing
        self._force = 16.0 * kk * kk  # P l^2 / B
        self._root_d = root_d
        # Plain lists: scalar look-ups in pure Python are several times faster than numpy's.
        self._rd = root_d.tolist()
        self._cols = list(zip(k.tolist(), self._force.tolist(), (k / kk).tolist(), (8.0 * k * kk).tolist()))
        self.max_shortening = float(root_d[-1] ** 2)  # d / l at HUMP_K_MAX
        self._last: tuple[tuple[float, float, float], HumpState] | None = None

    def state(self, d: float, l: float, b: float) -> HumpState:
        """Hump of arc length ``l`` [m], bending stiffness ``b`` [N m^2], shortened by ``d`` [m].

        ``d`` is clipped to [0, max_shortening * l]. Linear interpolation in sqrt(d / l), in
        which every column is smooth (d ~ l k^2 near 0).
        """
        key = (d, l, b)
        if self._last is not None and self._last[0] == key:
            return self._last[1]
        if l <= 0.0:
            return HumpState(0.0, 0.0, 0.0, 0.0, 0.0)
        x = math.sqrt(min(max(d / l, 0.0), self.max_shortening))
        rd = self._rd
        i = min(max(bisect.bisect_left(rd, x), 1), len(rd) - 1)
        w = (x - rd[i - 1]) / (rd[i] - rd[i - 1])
        (k0, p0, h0, m0), (k1, p1, h1, m1) = self._cols[i - 1], self._cols[i]
        k = k0 + w * (k1 - k0)
        out = HumpState(
            k=k,
            force=(p0 + w * (p1 - p0)) * b / (l * l),
            height=(h0 + w * (h1 - h0)) * l,
            moment=(m0 + w * (m1 - m0)) * b / l,
            max_slope=2.0 * math.asin(min(k, 1.0)),
        )
        self._last = (key, out)
        return out

    def shortening_for_force(self, force: float, l: float, b: float) -> float:
        """End shortening [m] at which the hump carries ``force`` (inverse of P(d); 0 below P_E)."""
        p = force * l * l / b
        if p <= self._force[0]:
            return 0.0
        x = float(np.interp(p, self._force, self._root_d))
        return x * x * l


def hump_curve(k: float, l: float, n: int = 65) -> np.ndarray:
    """(n, 2) points (y, z) of the clamped-clamped hump of arc length ``l``, root at (0, 0).

    Amplitude parametrisation: sin(theta / 2) = k sin(phi), phi in [0, 2 pi]; with
    lambda = 4 K / l, y = (2 E(phi) - F(phi)) / lambda and z = (2 k / lambda)(1 - cos phi).
    """
    if not 0.0 <= k <= HUMP_K_MAX:
        raise ConfigError(f"hump modulus must be in [0, {HUMP_K_MAX}], got {k}")
    fine = 8 * (n - 1) + 1
    phi = np.linspace(0.0, 2.0 * np.pi, fine)
    root = np.sqrt(1.0 - (k * np.sin(phi)) ** 2)
    dphi = phi[1] - phi[0]
    e_inc = np.concatenate([[0.0], np.cumsum(0.5 * (root[1:] + root[:-1])) * dphi])
    f_inc = np.concatenate([[0.0], np.cumsum(0.5 * (1.0 / root[1:] + 1.0 / root[:-1])) * dphi])
    lam = 4.0 * float(ellipke(k * k)[0]) / l
    yz = np.column_stack([(2.0 * e_inc - f_inc) / lam, (2.0 * k / lam) * (1.0 - np.cos(phi))])
    return yz[::8]


@dataclass(slots=True)
class CantileverFit:
    """One tip-loaded cantilever equilibrium (dimensionless, from :class:`CantileverTable`).

    Attributes:
        alpha: F s^2 / B. phi_t: angle from the force to the tip tangent [rad] (the force
            presses the top face when 0 < phi_t < pi). tip: (2,) tip position / s in the root
            frame. theta_t: tip tangent angle [rad]. converged: Newton met the tolerance.
        root_curvature: curvature at the root x s (> 0: the page leaves the root rising).
    """

    alpha: float
    phi_t: float
    tip: tuple[float, float]
    theta_t: float
    converged: bool
    root_curvature: float = 0.0


def _float_tuples(array: np.ndarray) -> tuple[tuple[tuple[float, ...], ...], ...]:
    """A (n0, n1, k) float64 array as nested tuples of Python floats, ``out[i][j]`` holding the
    k entries of ``array[i, j]`` (the values of ``array.tolist()``, bit for bit).

    Through a structured view of k float64 fields, whose ``tolist`` makes each cell's tuple
    directly: ~40 ms for the cantilever cells instead of ~70 ms through nested lists.
    """
    n0, n1, k = array.shape
    cells = np.ascontiguousarray(array, dtype=np.float64).view(np.dtype([("", np.float64)] * k))
    rows: list[list[Any]] = cells.reshape(n0, n1).tolist()  # per cell a tuple of k floats
    return tuple(map(tuple, rows))


class CantileverTable:
    """Tip-loaded cantilever elastica: (alpha, phi_t) -> tip (y, z) / s and tip angle."""

    def __init__(self, alpha_max: float = 80.0, n_alpha: int = 241, n_phi: int = 181) -> None:
        self.alpha = np.linspace(0.0, alpha_max, n_alpha)
        self.phi = np.linspace(0.0, np.pi, n_phi)
        # the grid from the disk cache when a process has computed it before (sim/grid_cache.py)
        y, z, th, kappa = cached_grid("cantilever", _cantilever_grid_split, self.alpha, self.phi)
        self.y, self.z, self.theta, self.root_curvature = y, z, th, kappa
        self._da = float(self.alpha[1] - self.alpha[0])
        self._dp = float(self.phi[1] - self.phi[0])
        self._na, self._np = len(self.alpha), len(self.phi)
        self._top_a, self._top_p = self._na - 1.000001, self._np - 1.000001  # last cell's fractional index
        # (y, z, theta, root curvature) per node, rows of tuples of floats: fast scalar bilinear
        # look-ups (tuples, which the garbage collector untracks; see below).
        g = np.stack([y, z, th, kappa], axis=-1)
        self._nodes = _float_tuples(g)
        self.alpha_top = float(self.alpha[-1])  # the grid's last alpha as a float (per-step clamp)
        # Per grid cell (i, j), for :meth:`lookup_pair` / :meth:`root_curvature_pair`: the corner
        # node (i, j), its differences along alpha and phi and the twist, for (y, z, theta,
        # root curvature) -- 16 floats, the very differences the bilinear form takes at each
        # look-up (elementwise IEEE subtractions in the same order: identical values). Nested
        # tuples of floats, which the garbage collector untracks: as lists, the 43k cells made
        # a full collection inside the control loop take ~25 ms (an 8 ms overrun in book 5).
        c00, c10, c01, c11 = g[:-1, :-1], g[1:, :-1], g[:-1, 1:], g[1:, 1:]
        self._cells = _float_tuples(
            np.concatenate([c00, c10 - c00, c01 - c00, c11 - c10 - c01 + c00], axis=-1)
        )

    def lookup(self, alpha: float, phi_t: float):
        """Bilinear (y, z, theta_t) at (alpha, phi_t) and their derivatives as
        ``((dy/dalpha, dy/dphi), (dz/dalpha, dz/dphi), (dtheta/dalpha, dtheta/dphi))``."""
        # The Newton loops of the lifted page call this a few times per step: the three channels
        # unrolled (the root curvature, node entry 3, is not needed here), same operations.
        da, dp = self._da, self._dp
        fa = min(max(alpha / da, 0.0), self._na - 1.000001)  # :meth:`_cell`, inlined
        fp = min(max(phi_t / dp, 0.0), self._np - 1.000001)
        i, j = int(fa), int(fp)
        row0, row1 = self._nodes[i], self._nodes[i + 1]
        u, v = fa - i, fp - j
        (y00, z00, t00, _), (y10, z10, t10, _) = row0[j], row1[j]
        (y01, z01, t01, _), (y11, z11, t11, _) = row0[j + 1], row1[j + 1]
        uv = u * v
        wy = y11 - y10 - y01 + y00
        wz = z11 - z10 - z01 + z00
        wt = t11 - t10 - t01 + t00
        return (
            y00 + u * (y10 - y00) + v * (y01 - y00) + uv * wy,
            z00 + u * (z10 - z00) + v * (z01 - z00) + uv * wz,
            t00 + u * (t10 - t00) + v * (t01 - t00) + uv * wt,
            (
                (((y10 - y00) + v * wy) / da, ((y01 - y00) + u * wy) / dp),
                (((z10 - z00) + v * wz) / da, ((z01 - z00) + u * wz) / dp),
                (((t10 - t00) + v * wt) / da, ((t01 - t00) + u * wt) / dp),
            ),
        )

    def lookup_pair(self, a1: float, a2: float, phi_t: float):
        """:meth:`lookup` at (a1, phi_t) and (a2, phi_t), mirrored for phi_t in [-pi, 0) by
        z -> -z, as one flat 18-tuple (y, z, theta, dy/da, dy/dphi, dz/da, dz/dphi, dtheta/da,
        dtheta/dphi) per point. The lifted page's Newton takes its two pieces at one phi_t every
        iteration: the phi_t side of the cell is found once, the node differences come from the
        cell table; the same values as :meth:`lookup` (mirror: negations, exact)."""
        da, dp = self._da, self._dp
        mirror = not phi_t >= 0.0  # as the callers' mirror test (p >= 0.0: direct)
        # min(max(x, 0.0), top) as the comparisons it makes (x kept on ties and NaN)
        fp = (-phi_t if mirror else phi_t) / dp
        fp = 0.0 if fp < 0.0 else fp
        top = self._top_p
        fp = top if top < fp else fp
        j = int(fp)
        v = fp - j
        top = self._top_a
        cells = self._cells
        fa = a1 / da
        fa = 0.0 if fa < 0.0 else fa
        fa = top if top < fa else fa
        i = int(fa)
        u = fa - i
        (y0, z0, t0, _, ya, za, ta, _, yp, zp, tp, _, wy, wz, wt, _) = cells[i][j]
        uv = u * v
        y1 = y0 + u * ya + v * yp + uv * wy
        z1 = z0 + u * za + v * zp + uv * wz
        t1 = t0 + u * ta + v * tp + uv * wt
        y1a, y1p = (ya + v * wy) / da, (yp + u * wy) / dp
        z1a, z1p = (za + v * wz) / da, (zp + u * wz) / dp
        t1a, t1p = (ta + v * wt) / da, (tp + u * wt) / dp
        fa = a2 / da
        fa = 0.0 if fa < 0.0 else fa
        fa = top if top < fa else fa
        i = int(fa)
        u = fa - i
        (y0, z0, t0, _, ya, za, ta, _, yp, zp, tp, _, wy, wz, wt, _) = cells[i][j]
        uv = u * v
        y2 = y0 + u * ya + v * yp + uv * wy
        z2 = z0 + u * za + v * zp + uv * wz
        t2 = t0 + u * ta + v * tp + uv * wt
        y2a, y2p = (ya + v * wy) / da, (yp + u * wy) / dp
        z2a, z2p = (za + v * wz) / da, (zp + u * wz) / dp
        t2a, t2p = (ta + v * wt) / da, (tp + u * wt) / dp
        if mirror:
            return (
                y1,
                -z1,
                -t1,
                y1a,
                -y1p,
                -z1a,
                z1p,
                -t1a,
                t1p,
                y2,
                -z2,
                -t2,
                y2a,
                -y2p,
                -z2a,
                z2p,
                -t2a,
                t2p,
            )
        return (y1, z1, t1, y1a, y1p, z1a, z1p, t1a, t1p, y2, z2, t2, y2a, y2p, z2a, z2p, t2a, t2p)

    def root_curvature_pair(self, a1: float, a2: float, phi_t: float) -> tuple[float, float]:
        """:meth:`root_curvature_at` at (a1, phi_t) and (a2, phi_t), mirrored (negated) for
        phi_t < 0; the same values (differences from the cell table)."""
        mirror = not phi_t >= 0.0
        fp = (-phi_t if mirror else phi_t) / self._dp  # min(max(x, 0.0), top), as in lookup_pair
        fp = 0.0 if fp < 0.0 else fp
        top = self._top_p
        fp = top if top < fp else fp
        j = int(fp)
        v = fp - j
        da, top, cells = self._da, self._top_a, self._cells
        fa = a1 / da
        fa = 0.0 if fa < 0.0 else fa
        fa = top if top < fa else fa
        i = int(fa)
        u = fa - i
        c = cells[i][j]
        k1 = c[3] + u * c[7] + v * c[11] + u * v * c[15]
        fa = a2 / da
        fa = 0.0 if fa < 0.0 else fa
        fa = top if top < fa else fa
        i = int(fa)
        u = fa - i
        c = cells[i][j]
        k2 = c[3] + u * c[7] + v * c[11] + u * v * c[15]
        return (-k1, -k2) if mirror else (k1, k2)

    def root_curvature_at(self, alpha: float, phi_t: float) -> float:
        """Bilinear root curvature x s at (alpha, phi_t) (> 0: the page rises off the root)."""
        u, v, c00, c10, c01, c11 = self._cell(alpha, phi_t)
        a, b, c, d = c00[3], c10[3], c01[3], c11[3]
        return a + u * (b - a) + v * (c - a) + u * v * (d - b - c + a)

    def _cell(self, alpha: float, phi_t: float):
        """Fractional position (u, v) in the grid cell holding (alpha, phi_t) and its 4 nodes."""
        fa = min(max(alpha / self._da, 0.0), self._na - 1.000001)
        fp = min(max(phi_t / self._dp, 0.0), self._np - 1.000001)
        i, j = int(fa), int(fp)
        row0, row1 = self._nodes[i], self._nodes[i + 1]
        return fa - i, fp - j, row0[j], row1[j], row0[j + 1], row1[j + 1]

    def nearest(self, target: tuple[float, float], rising: bool = False) -> tuple[float, float]:
        """Grid node (alpha, phi_t) whose tip lies closest to ``target`` (global start).

        ``rising``: only shapes that leave the root curving upward (root curvature >= 0), the
        branch a page clamped on a block can take.
        """
        err = (self.y - target[0]) ** 2 + (self.z - target[1]) ** 2
        if rising:
            err = np.where(self.root_curvature >= 0.0, err, np.inf)
        i, j = np.unravel_index(int(np.argmin(err)), err.shape)
        return float(self.alpha[i]), float(self.phi[j])

    def solve(
        self, target: tuple[float, float], guess: tuple[float, float], tol: float = 1e-5, iters: int = 12
    ) -> CantileverFit:
        """Newton for the (alpha, phi_t) whose tip / s is ``target``, from ``guess``."""
        a, p = guess
        ok = False
        for _ in range(iters):
            y, z, th, jac = self.lookup(a, p)
            ry, rz = y - target[0], z - target[1]
            if ry * ry + rz * rz < tol * tol:
                ok = True
                break
            (ya, yp), (za, zp), _ = jac
            det = ya * zp - yp * za
            if abs(det) < 1e-12:
                break
            da = (zp * ry - yp * rz) / det
            dp = (-za * ry + ya * rz) / det
            scale = min(1.0, 0.3 / max(abs(dp), 1e-12), 8.0 / max(abs(da), 1e-12))
            a = min(max(a - scale * da, 0.0), float(self.alpha[-1]))
            p = min(max(p - scale * dp, 0.0), math.pi)
        y, z, th, _ = self.lookup(a, p)
        return CantileverFit(a, p, (y, z), th, ok, self.root_curvature_at(a, p))


@cache
def hump_table() -> HumpTable:
    """The process-wide (read-only) hump table."""
    return HumpTable()


@cache
def cantilever_table() -> CantileverTable:
    """The process-wide (read-only) cantilever table (built once per process, ~0.4-0.6 s here)."""
    return CantileverTable()


def _cantilever_grid_split(alpha: np.ndarray, phi_t: np.ndarray):
    """:func:`_cantilever_grid` with the alpha rows in two halves, the second on a helper thread.

    Every node is integrated on its own (elementwise ufuncs, which release the GIL on arrays of
    this size), so the halves give the very values of the whole grid, bit for bit, for any cut
    (``tests/test_elastica.py``); with a second core free the ~0.5 s build takes about half.
    """
    import threading

    cut = len(alpha) // 2
    if cut == 0:
        return _cantilever_grid(alpha, phi_t)
    upper: list = []  # the helper's result, or its exception

    def run_upper() -> None:
        try:
            upper.append(_cantilever_grid(alpha[cut:], phi_t))
        except BaseException as exc:  # re-raised by the caller's thread
            upper.append(exc)

    helper = threading.Thread(target=run_upper, name="qpflip-cantilever-table", daemon=True)
    helper.start()
    try:
        lower = _cantilever_grid(alpha[:cut], phi_t)
    finally:
        helper.join()
    if isinstance(upper[0], BaseException):
        raise upper[0]
    out = tuple(np.concatenate([a, b]) for a, b in zip(lower, upper[0]))
    for arr in out:
        arr.flags.writeable = False
    return out


def _cantilever_grid(alpha: np.ndarray, phi_t: np.ndarray, steps: int = 128):
    """RK4 from the tip (tau = 1 - sigma): phi'' = alpha sin(phi), phi(0) = phi_t, phi'(0) = 0."""
    a, p = np.meshgrid(alpha, phi_t, indexing="ij")
    h = 1.0 / steps
    phi, w = p.copy(), np.zeros_like(p)
    sin_phi = np.sin(phi)  # sin of the current phi: k1 of the next step and s_sum share it
    c_sum = 0.5 * np.cos(phi)
    s_sum = 0.5 * sin_phi
    for n in range(steps):
        k1p, k1w = w, a * sin_phi
        k2p, k2w = w + 0.5 * h * k1w, a * np.sin(phi + 0.5 * h * k1p)
        k3p, k3w = w + 0.5 * h * k2w, a * np.sin(phi + 0.5 * h * k2p)
        k4p, k4w = w + h * k3w, a * np.sin(phi + h * k3p)
        phi = phi + h / 6.0 * (k1p + 2 * k2p + 2 * k3p + k4p)
        w = w + h / 6.0 * (k1w + 2 * k2w + 2 * k3w + k4w)
        weight = 0.5 if n == steps - 1 else 1.0
        sin_phi = np.sin(phi)
        c_sum = c_sum + weight * np.cos(phi)
        s_sum = s_sum + weight * sin_phi
    beta = -phi  # theta(root) = 0
    c, s = c_sum * h, s_sum * h
    y = np.cos(beta) * c - np.sin(beta) * s
    z = np.sin(beta) * c + np.cos(beta) * s
    for arr in (y, z):
        arr.flags.writeable = False
    theta = p + beta
    kappa = -w  # root curvature theta'(sigma = 0) in units of 1 / s_tip
    for arr in (theta, kappa):
        arr.flags.writeable = False
    return y, z, theta, kappa


def cantilever_curve(alpha: float, phi_t: float, n: int = 65) -> np.ndarray:
    """(n, 2) points of the tip-loaded cantilever of unit length, root at (0, 0), tangent +y.

    Closed form of the pendulum phi'' = alpha sin(phi) started at rest at phi_t:
    sin((phi - pi) / 2) = k sn(K - sqrt(alpha) tau | k^2), k = sin((phi_t - pi) / 2).
    """
    tau = np.linspace(1.0, 0.0, n)  # sigma = 0 .. 1
    k = math.sin(0.5 * (phi_t - math.pi))
    m = min(k * k, 1.0 - 1e-12)
    if alpha < 1e-9 or abs(k) < 1e-12:
        phi = np.full(n, phi_t)
    else:
        kk = ellipk_float(m)
        sn = jacobi_sn(kk - math.sqrt(alpha) * tau, m)
        phi = math.pi + 2.0 * np.arcsin(np.clip(k * sn, -1.0, 1.0))
    theta = phi - phi[0]
    ds = 1.0 / (n - 1)
    d = np.column_stack([np.cos(theta), np.sin(theta)])
    return np.vstack([[0.0, 0.0], np.cumsum(0.5 * (d[1:] + d[:-1]) * ds, axis=0)])
