"""A rigid flat segment on a tensionless Winkler foundation (Winkler 1867; Hetenyi 1946).

Used twice by the page model: the pad's rubber layer pressing the page (taxel pressures,
normal force, P_dif) and the page block under the page segment held by the pad (the tilt of the
page under the finger). The segment has length ``a`` along its axis eta in [-a/2, a/2]; the
foundation has stiffness ``kb`` per unit length of segment [N/m^2] (modulus x width). The
compression is linear, u(eta) = u_c + s eta, and the foundation only pushes:
p(eta) = kb max(0, u(eta)).

- full contact (u_c >= |s| a / 2): F = kb a u_c, first moment M = int p eta = kb s a^3 / 12;
- partial contact: contact length c = u_c / |s| + a / 2 from the loaded end,
  F = kb |s| c^2 / 2, M = sign(s) F (a/2 - c/3) (triangle centroid at c/3);
- no contact: F = M = 0.

So |M| <= F a / 2: the resultant never leaves the segment (the tipping limit).
"""

from __future__ import annotations

import math


def load(u_c: float, s: float, a: float, kb: float) -> tuple[float, float]:
    """Force F [N] and first moment M = int p eta deta [N m] for compression u_c + s eta."""
    half = 0.5 * a
    if u_c >= abs(s) * half:
        return kb * a * u_c, kb * s * a**3 / 12.0
    if u_c + abs(s) * half <= 0.0:
        return 0.0, 0.0
    c = u_c / abs(s) + half
    f = 0.5 * kb * abs(s) * c * c
    return f, math.copysign(f * (half - c / 3.0), s)


def compression(force: float, s: float, a: float, kb: float) -> float:
    """Centre compression u_c that carries ``force`` at slope ``s`` (inverse of :func:`load`)."""
    if force <= 0.0:
        return -abs(s) * 0.5 * a
    full = force / (kb * a)
    if full >= abs(s) * 0.5 * a:
        return full
    return math.sqrt(2.0 * abs(s) * force / kb) - abs(s) * 0.5 * a


def moment(force: float, s: float, a: float, kb: float) -> float:
    """First moment M for a given force and slope (the same contact, parametrised by F).

    ``load(compression(force, s, a, kb), s, a, kb)[1]`` with both inlined (the page model calls
    it several times per step): the same operations in the same order.
    """
    sa = abs(s)
    if force <= 0.0:
        u_c = -sa * 0.5 * a
    else:
        u_c = force / (kb * a)
        if u_c < sa * 0.5 * a:
            u_c = math.sqrt(2.0 * sa * force / kb) - sa * 0.5 * a
    half = 0.5 * a
    if u_c >= sa * half:
        return kb * s * a**3 / 12.0
    if u_c + sa * half <= 0.0:
        return 0.0
    c = u_c / sa + half
    f = 0.5 * kb * sa * c * c
    return math.copysign(f * (half - c / 3.0), s)


def moment3(force: float, s0: float, s1: float, s2: float, a: float, kb: float) -> tuple[float, float, float]:
    """:func:`moment` at three slopes for one force (the lifted page's rubber tilt and its
    central difference): the same operations per slope, one call."""
    half = 0.5 * a
    a3 = a**3
    pressed = not force <= 0.0  # as moment's test (NaN counts as pressed there too)
    full = force / (kb * a) if pressed else 0.0
    out = []
    for s in (s0, s1, s2):
        sa = abs(s)
        if not pressed:
            u_c = -sa * 0.5 * a
        else:
            u_c = full
            if u_c < sa * 0.5 * a:
                u_c = math.sqrt(2.0 * sa * force / kb) - sa * 0.5 * a
        if u_c >= sa * half:
            out.append(kb * s * a3 / 12.0)
        elif u_c + sa * half <= 0.0:
            out.append(0.0)
        else:
            c = u_c / sa + half
            f = 0.5 * kb * sa * c * c
            out.append(math.copysign(f * (half - c / 3.0), s))
    return out[0], out[1], out[2]


def interval(u_c: float, s: float, lo: float, hi: float, kb: float) -> float:
    """Force on the part eta in [lo, hi] of the segment (one taxel column)."""
    if abs(s) < 1e-15:
        return kb * (hi - lo) * max(u_c, 0.0)
    # zero of the compression; the loaded side is eta > z0 when s > 0.
    z0 = -u_c / s
    if s > 0.0:
        lo = max(lo, z0)
    else:
        hi = min(hi, z0)
    if hi <= lo:
        return 0.0
    return kb * ((u_c + s * hi) ** 2 - (u_c + s * lo) ** 2) / (2.0 * s)
