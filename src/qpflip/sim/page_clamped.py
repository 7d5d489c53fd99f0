"""The clamped elastica of the lifted page held by the pad: the page from the spine to the pad's
heel as a cantilever with a tip force and a tip moment, solved by Newton on the precomputed
cantilever table (docs/page_model.md sec. 3.2). :func:`clamped` is the general solve (with the
stick cone as a fourth unknown), ``clamped_fixed`` the hot path (fixed arc, no cone)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from qpflip.sim.page_state import PagePhysics


@dataclass(slots=True)
class Clamped:
    """Page from the spine to the pad as two moment-free pieces of one elastica.

    Piece 1 (spine -> its moment-free tip, arc ``s1``) is a table cantilever (``a1``, ``p``).
    With e = s1 - s_c, piece 2 (arc |e|, same force, same tip angle ``p``) is rooted at the
    pad: for e < 0 it runs back from the pad to piece 1's tip (an inflection point of the page),
    for e > 0 it is the virtual continuation of the page beyond the pad to the point of zero
    moment. The page's moment at the pad is then B * kappa2 / e.
    """

    a1: float
    p: float
    s1: float
    theta1: float  # tangent angle at piece 1's tip (world) [rad]
    root_curvature: float  # piece 1's root curvature x s1 (>= 0: the page rises off the spine)
    force: float  # |F| [N]
    beta: float  # direction of the tip force on the page (world) [rad]
    moment: float  # the page's bending moment at its clamped end, B theta'(s) [N m]
    pad_moment: float = 0.0  # moment about the pad centre carried by the rubber [N m]


def _signed(table, a: float, p: float):
    """Table look-up extended to p in [-pi, 0) by the mirror z -> -z."""
    if p >= 0.0:
        return table.lookup(a, p)
    y, z, th, ((ya, yp), (za, zp), (tha, thp)) = table.lookup(a, -p)
    return y, -z, -th, ((ya, -yp), (-za, zp), (-tha, thp))


def _signed_curvature(table, a: float, p: float) -> float:
    """Root curvature x s, mirrored for p < 0."""
    return table.root_curvature_at(a, p) if p >= 0.0 else -table.root_curvature_at(a, -p)


def _wrap(x: float) -> float:
    return x - 2.0 * math.pi * round(x / (2.0 * math.pi))


def clamped(
    ph: PagePhysics,
    s: float,
    cy: float,
    cz: float,
    psi: float,
    guess: tuple[float, float, float],
    cone: float | None = None,
    tail: tuple[float, float, float] | None = None,
    iters: int = 14,
):
    """Newton for the page from the spine (clamped, tangent +y_W) to the contact (cy, cz) at arc
    ``s`` with the tangent ``psi`` there (the pad holds the page's end at its own angle).

    Unknowns (a1, p, s1); with ``cone`` (the pad slides: the pad's force lies on the kinetic
    cone of direction ``cone``, corrected for the tail's force ``tail``) the contact's arc s is
    a fourth unknown. Returns (Clamped, s) or None.
    """
    if cone is None:
        return clamped_fixed(ph, s, cy, cz, psi, guess, iters)
    return _clamped_cone(ph, s, cy, cz, psi, guess, cone, tail, iters)


def _clamped_reference(
    ph: PagePhysics,
    s: float,
    cy: float,
    cz: float,
    psi: float,
    guess: tuple[float, float, float],
    cone: float | None = None,
    tail: tuple[float, float, float] | None = None,
    iters: int = 14,
):
    """The general Newton as first written (two :func:`_signed` look-ups, residual and Jacobian
    as lists, :func:`_solve`): the reference :func:`_clamped_cone` and :func:`clamped_fixed`
    reproduce operation for operation (``tests/test_page_model.py`` compares them)."""
    table = ph.cantilever
    amax = float(table.alpha[-1])
    hz = cz - ph.z_top
    c, sn = math.cos(psi), math.sin(psi)
    a1, p, s1 = guess
    b = ph.b
    cross = 0.0 if tail is None or cone is None else tail[0] * math.sin(cone) - tail[1] * math.cos(cone)
    for _ in range(iters):
        e = s1 - s
        q = e / s1
        a2 = a1 * q * q
        y1, z1, t1, ((y1a, y1p), (z1a, z1p), (t1a, t1p)) = _signed(table, a1, p)
        y2, z2, t2, ((y2a, y2p), (z2a, z2p), (t2a, t2p)) = _signed(table, a2, p)
        ry, rz = c * y2 - sn * z2, sn * y2 + c * z2
        res = [s1 * y1 - cy - e * ry, s1 * z1 - hz - e * rz, _wrap(t1 - psi - t2)]
        if cone is not None:
            f = a1 * b / (s1 * s1)
            target = cone - (math.asin(min(max(cross / f, -1.0), 1.0)) if f > 0.0 else 0.0)
            res.append(_wrap(t1 - p - target))
        if abs(res[0]) + abs(res[1]) < 2e-7 and abs(res[2]) < 2e-6 and (cone is None or abs(res[3]) < 2e-6):
            k1 = _signed_curvature(table, a1, p)
            k2 = _signed_curvature(table, a2, p)
            # curvature at the pad: k2 / |e| along piece 2, whose arc runs back for e < 0
            moment = b * k2 / e if abs(e) > 1e-9 else 0.0
            return Clamped(a1, p, s1, t1, k1, a1 * b / (s1 * s1), t1 - p, moment), s
        rya, rza = c * y2a - sn * z2a, sn * y2a + c * z2a
        ryp, rzp = c * y2p - sn * z2p, sn * y2p + c * z2p
        d_a = q * q  # d a2 / d a1
        d_s1 = 2.0 * a1 * e * s / s1**3  # d a2 / d s1
        rows = [
            [s1 * y1a - e * rya * d_a, s1 * y1p - e * ryp, y1 - ry - e * rya * d_s1],
            [s1 * z1a - e * rza * d_a, s1 * z1p - e * rzp, z1 - rz - e * rza * d_s1],
            [t1a - t2a * d_a, t1p - t2p, -t2a * d_s1],
        ]
        if cone is not None:
            d_s = -2.0 * a1 * e / (s1 * s1)  # d a2 / d s
            rows[0].append(ry - e * rya * d_s)
            rows[1].append(rz - e * rza * d_s)
            rows[2].append(-t2a * d_s)
            rows.append([t1a, t1p - 1.0, 0.0, 0.0])
        step = _solve(rows, res) if cone is not None else _solve3(rows, res)
        if step is None:
            return None
        da, dp, ds1 = step[0], step[1], step[2]
        ds = step[3] if cone is not None else 0.0
        k = min(
            1.0,
            8.0 / max(abs(da), 1e-12),
            0.3 / max(abs(dp), 1e-12),
            0.1 * s / max(abs(ds1), 1e-12),
            0.1 * s / max(abs(ds), 1e-12),
        )
        a1 = min(max(a1 - k * da, 0.0), amax)
        p = min(max(p - k * dp, -math.pi), math.pi)
        s1 = max(s1 - k * ds1, 0.02 * s)
        s = s - k * ds
        if not 0.0 < s < ph.length:
            return None
    return None


_TWO_PI = 2.0 * math.pi


def clamped_fixed(
    ph: PagePhysics, s: float, cy: float, cz: float, psi: float, guess: tuple[float, float, float], iters: int
):
    """:func:`clamped` without ``cone`` (the contact's arc s fixed; every step of a held page):
    the same operations in the same order, written out on locals -- both pieces from one
    :meth:`~qpflip.sim.elastica.CantileverTable.lookup_pair`, the residual, Jacobian and
    Cramer's rule (:func:`_solve3`, its cofactors shared) inline, the step bounds as explicit
    comparisons with the min / max semantics (first argument kept on ties and NaN)."""
    table = ph.cantilever
    pair = table.lookup_pair
    amax = table.alpha_top
    hz = cz - ph.z_top
    c, sn = math.cos(psi), math.sin(psi)
    a1, p, s1 = guess
    b = ph.b
    # The arc s never moves here (its step is 0): its step bound and range test are constants.
    k_s = 0.1 * s / 1e-12
    s_ok = 0.0 < s < ph.length
    s_min = 0.02 * s
    pi = math.pi
    for _ in range(iters):
        e = s1 - s
        q = e / s1
        a2 = a1 * q * q
        (y1, z1, t1, y1a, y1p, z1a, z1p, t1a, t1p, y2, z2, t2, y2a, y2p, z2a, z2p, t2a, t2p) = pair(a1, a2, p)
        ry, rz = c * y2 - sn * z2, sn * y2 + c * z2
        r0 = s1 * y1 - cy - e * ry
        r1 = s1 * z1 - hz - e * rz
        x = t1 - psi - t2
        r2 = x - _TWO_PI * round(x / _TWO_PI)
        if abs(r0) + abs(r1) < 2e-7 and abs(r2) < 2e-6:
            k1, k2 = table.root_curvature_pair(a1, a2, p)
            # curvature at the pad: k2 / |e| along piece 2, whose arc runs back for e < 0
            moment = b * k2 / e if abs(e) > 1e-9 else 0.0
            return Clamped(a1, p, s1, t1, k1, a1 * b / (s1 * s1), t1 - p, moment), s
        rya, rza = c * y2a - sn * z2a, sn * y2a + c * z2a
        ryp, rzp = c * y2p - sn * z2p, sn * y2p + c * z2p
        d_a = q * q  # d a2 / d a1
        d_s1 = 2.0 * a1 * e * s / s1**3  # d a2 / d s1
        m00 = s1 * y1a - e * rya * d_a
        m01 = s1 * y1p - e * ryp
        m02 = y1 - ry - e * rya * d_s1
        m10 = s1 * z1a - e * rza * d_a
        m11 = s1 * z1p - e * rzp
        m12 = z1 - rz - e * rza * d_s1
        m20 = t1a - t2a * d_a
        m21 = t1p - t2p
        m22 = -t2a * d_s1
        # _solve3 (Cramer's rule)
        c0 = m11 * m22 - m12 * m21
        c1 = m10 * m22 - m12 * m20
        c2 = m10 * m21 - m11 * m20
        det = m00 * c0 - m01 * c1 + m02 * c2
        if abs(det) < 1e-14:
            return None
        g1 = r1 * m22 - m12 * r2
        g2 = m10 * r2 - r1 * m20
        da = (r0 * c0 - m01 * g1 + m02 * (r1 * m21 - m11 * r2)) / det
        dp = (m00 * g1 - r0 * c1 + m02 * g2) / det
        ds1 = (m00 * (m11 * r2 - r1 * m21) - m01 * g2 + r0 * c2) / det
        # k = min(1.0, 8 / max(|da|, 1e-12), 0.3 / max(|dp|, 1e-12), 0.1 s / max(|ds1|, 1e-12), k_s)
        k = 1.0
        x = abs(da)
        x = 8.0 / (1e-12 if x < 1e-12 else x)
        if x < k:
            k = x
        x = abs(dp)
        x = 0.3 / (1e-12 if x < 1e-12 else x)
        if x < k:
            k = x
        x = abs(ds1)
        x = 0.1 * s / (1e-12 if x < 1e-12 else x)
        if x < k:
            k = x
        if k_s < k:
            k = k_s
        x = a1 - k * da  # a1 = min(max(x, 0.0), amax)
        x = 0.0 if x < 0.0 else x
        a1 = amax if amax < x else x
        x = p - k * dp  # p = min(max(x, -pi), pi)
        x = -pi if -pi > x else x
        p = pi if pi < x else x
        x = s1 - k * ds1  # s1 = max(x, 0.02 s)
        s1 = s_min if s_min > x else x
        if not s_ok:
            return None
    return None


def _clamped_cone(
    ph: PagePhysics,
    s: float,
    cy: float,
    cz: float,
    psi: float,
    guess: tuple[float, float, float],
    cone: float,
    tail: tuple[float, float, float] | None,
    iters: int,
):
    """:func:`clamped` with ``cone`` (the pad slides; the contact's arc s is the fourth unknown):
    the same operations in the same order as :func:`_clamped_reference`, written out on locals
    -- both pieces from one :meth:`~qpflip.sim.elastica.CantileverTable.lookup_pair` (the values
    of two :func:`_signed` look-ups), ``_wrap`` and the step bounds inline (min / max as the
    comparisons they make: first argument kept on ties and NaN), the 4x4 system by
    :func:`_solve4` (:func:`_solve` unrolled)."""
    table = ph.cantilever
    pair = table.lookup_pair
    amax = table.alpha_top
    hz = cz - ph.z_top
    c, sn = math.cos(psi), math.sin(psi)
    a1, p, s1 = guess
    b = ph.b
    length = ph.length
    cross = 0.0 if tail is None else tail[0] * math.sin(cone) - tail[1] * math.cos(cone)
    pi = math.pi
    asin = math.asin
    for _ in range(iters):
        e = s1 - s
        q = e / s1
        a2 = a1 * q * q
        (y1, z1, t1, y1a, y1p, z1a, z1p, t1a, t1p, y2, z2, t2, y2a, y2p, z2a, z2p, t2a, t2p) = pair(a1, a2, p)
        ry, rz = c * y2 - sn * z2, sn * y2 + c * z2
        r0 = s1 * y1 - cy - e * ry
        r1 = s1 * z1 - hz - e * rz
        x = t1 - psi - t2
        r2 = x - _TWO_PI * round(x / _TWO_PI)
        f = a1 * b / (s1 * s1)
        if f > 0.0:
            x = cross / f
            x = -1.0 if x < -1.0 else x  # min(max(cross / f, -1.0), 1.0)
            x = 1.0 if x > 1.0 else x
            target = cone - asin(x)
        else:
            target = cone - 0.0
        x = t1 - p - target
        r3 = x - _TWO_PI * round(x / _TWO_PI)
        if abs(r0) + abs(r1) < 2e-7 and abs(r2) < 2e-6 and abs(r3) < 2e-6:
            k1, k2 = table.root_curvature_pair(a1, a2, p)
            # curvature at the pad: k2 / |e| along piece 2, whose arc runs back for e < 0
            moment = b * k2 / e if abs(e) > 1e-9 else 0.0
            return Clamped(a1, p, s1, t1, k1, a1 * b / (s1 * s1), t1 - p, moment), s
        rya, rza = c * y2a - sn * z2a, sn * y2a + c * z2a
        ryp, rzp = c * y2p - sn * z2p, sn * y2p + c * z2p
        d_a = q * q  # d a2 / d a1
        d_s1 = 2.0 * a1 * e * s / s1**3  # d a2 / d s1
        d_s = -2.0 * a1 * e / (s1 * s1)  # d a2 / d s
        step = _solve4(
            s1 * y1a - e * rya * d_a,
            s1 * y1p - e * ryp,
            y1 - ry - e * rya * d_s1,
            ry - e * rya * d_s,
            r0,
            s1 * z1a - e * rza * d_a,
            s1 * z1p - e * rzp,
            z1 - rz - e * rza * d_s1,
            rz - e * rza * d_s,
            r1,
            t1a - t2a * d_a,
            t1p - t2p,
            -t2a * d_s1,
            -t2a * d_s,
            r2,
            t1a,
            t1p - 1.0,
            0.0,
            0.0,
            r3,
        )
        if step is None:
            return None
        da, dp, ds1, ds = step
        # k = min(1.0, 8 / max(|da|, 1e-12), 0.3 / max(|dp|, 1e-12), 0.1 s / max(|ds1|, 1e-12),
        #         0.1 s / max(|ds|, 1e-12))
        k = 1.0
        x = abs(da)
        x = 8.0 / (1e-12 if x < 1e-12 else x)
        if x < k:
            k = x
        x = abs(dp)
        x = 0.3 / (1e-12 if x < 1e-12 else x)
        if x < k:
            k = x
        x = abs(ds1)
        x = 0.1 * s / (1e-12 if x < 1e-12 else x)
        if x < k:
            k = x
        x = abs(ds)
        x = 0.1 * s / (1e-12 if x < 1e-12 else x)
        if x < k:
            k = x
        x = a1 - k * da  # a1 = min(max(x, 0.0), amax)
        x = 0.0 if x < 0.0 else x
        a1 = amax if amax < x else x
        x = p - k * dp  # p = min(max(x, -pi), pi)
        x = -pi if -pi > x else x
        p = pi if pi < x else x
        x = s1 - k * ds1  # s1 = max(x, 0.02 s)
        s_min = 0.02 * s
        s1 = s_min if s_min > x else x
        s = s - k * ds
        if not 0.0 < s < length:
            return None
    return None


def _solve4(
    a00: float,
    a01: float,
    a02: float,
    a03: float,
    b0: float,
    a10: float,
    a11: float,
    a12: float,
    a13: float,
    b1: float,
    a20: float,
    a21: float,
    a22: float,
    a23: float,
    b2: float,
    a30: float,
    a31: float,
    a32: float,
    a33: float,
    b3: float,
):
    """:func:`_solve` for a 4x4 system given row by row (each row's 4 entries, then its right-hand
    side): the same partial pivoting (the first row of largest |entry|), eliminations (skipped
    for a zero factor) and back substitution (``sum`` of the products), on lists of the rows."""
    a = [
        [a00, a01, a02, a03, b0],
        [a10, a11, a12, a13, b1],
        [a20, a21, a22, a23, b2],
        [a30, a31, a32, a33, b3],
    ]
    for i in range(4):
        piv, best = i, abs(a[i][i])
        for j in range(i + 1, 4):
            x = abs(a[j][i])
            if x > best:  # max(range(i, 4), key=|a[j][i]|): the first of the largest
                piv, best = j, x
        if abs(a[piv][i]) < 1e-14:
            return None
        a[i], a[piv] = a[piv], a[i]
        ri = a[i]
        pivot = ri[i]
        for j in range(i + 1, 4):
            rj = a[j]
            f = rj[i] / pivot
            if f:
                for k in range(i, 5):
                    rj[k] -= f * ri[k]
    x3 = (a[3][4] - sum([])) / a[3][3]
    r = a[2]
    x2 = (r[4] - sum([r[3] * x3])) / r[2]
    r = a[1]
    x1 = (r[4] - sum([r[2] * x2, r[3] * x3])) / r[1]
    r = a[0]
    x0 = (r[4] - sum([r[1] * x1, r[2] * x2, r[3] * x3])) / r[0]
    return x0, x1, x2, x3


def _solve(m, r):
    """Gaussian elimination with partial pivoting for a small dense system (None if singular)."""
    n = len(r)
    a = [list(row) + [rv] for row, rv in zip(m, r)]
    for i in range(n):
        piv = max(range(i, n), key=lambda j: abs(a[j][i]))
        if abs(a[piv][i]) < 1e-14:
            return None
        a[i], a[piv] = a[piv], a[i]
        for j in range(i + 1, n):
            f = a[j][i] / a[i][i]
            if f:
                for k in range(i, n + 1):
                    a[j][k] -= f * a[i][k]
    x = [0.0] * n
    for i in range(n - 1, -1, -1):
        x[i] = (a[i][n] - sum(a[i][k] * x[k] for k in range(i + 1, n))) / a[i][i]
    return x


def _solve3(m, r):
    """Cramer's rule for a 3x3 system (None when singular)."""
    (a, b, c), (d, e, f), (g, h, i) = m
    det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    if abs(det) < 1e-14:
        return None
    x = (r[0] * (e * i - f * h) - b * (r[1] * i - f * r[2]) + c * (r[1] * h - e * r[2])) / det
    y = (a * (r[1] * i - f * r[2]) - r[0] * (d * i - f * g) + c * (d * r[2] - r[1] * g)) / det
    z = (a * (e * r[2] - r[1] * h) - b * (d * r[2] - r[1] * g) + r[0] * (d * h - e * g)) / det
    return x, y, z
