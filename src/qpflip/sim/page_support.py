"""Regime SUPPORTED: the pad presses the page onto the page block (docs/page_model.md sec. 4).

Per step: (1) the normal force N from the penetration of the pad into the page (rubber in series
with the block); (2) Coulomb stick/slip of the pad on the page, with the force that drags the
page -- paper-on-block friction, tail friction and the compression P of the hump between the
spine and the pad -- written in the pad frame; (3) the heel-up tilt phi of the page segment
under the pad from its moment balance (hump end moment, block and rubber as tensionless
Winkler foundations). The page separates when the block reaction V under the pad vanishes or
the segment has no moment equilibrium (it tips about its toe).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from qpflip.sim import winkler
from qpflip.sim.elastica import HumpState
from qpflip.sim.pad import PadPose
from qpflip.sim.page_state import PagePhysics, PageState

_EPS = 1e-9


@dataclass(slots=True)
class SupportResult:
    """Forces and geometry of one supported step (pad frame for N, T)."""

    n: float  # pad normal force [N]
    t: float  # pad tangential force on the page along +y_F [N]
    v: float  # vertical reaction of the block under the pad [N]
    hump: HumpState
    phi: float  # heel-up tilt of the page segment [rad]
    separated: bool  # the block no longer holds the page under the pad
    surface: float  # height of the page surface under the pad centre [m]


def required_push(p: float, mu: float, f_tail: float, n: float, phi_p: float) -> float:
    """Pad force T along +y_F that moves the page against its thrust, block and tail friction.

    Horizontal balance N sin(phi_p) + T cos(phi_p) = P + mu V + f_tail with the vertical
    V = N cos(phi_p) - T sin(phi_p), phi_p = heel-up tilt of the pad (= -theta). A negative
    ``mu`` / ``f_tail`` is friction pointing the other way (page moving toward the free edge).
    """
    return _push(p, mu, f_tail, n, math.cos(phi_p), math.sin(phi_p))


def _push(p: float, mu: float, f_tail: float, n: float, c: float, s: float) -> float:
    """:func:`required_push` for ``c, s = cos(phi_p), sin(phi_p)`` already computed."""
    # c + mu s -> 0: the block's friction would wedge the tilted segment (self-locking); the
    # drag force then grows without bound, which the caller reads as "cannot move that way".
    return (p + f_tail + mu * n * c - n * s) / max(c + mu * s, 1e-3)


def step(ph: PagePhysics, st: PageState, pose: PadPose) -> SupportResult | None:
    """Advance the supported regime to ``pose``; None when the pad no longer touches the page.

    N depends on the tilt (geometry of the block under the pad) and the tilt on N: N is
    recomputed once with the new tilt (and T moved along its branch) so that the pair is
    consistent within the step.
    """
    # :func:`_normal` and :func:`_hump` inlined (the same calls with the same arguments): the
    # pad's depth below the block top, its angle and sin / cos of its tilt are taken once.
    theta = pose.theta
    phi_p = -theta
    c_p, s_p = math.cos(phi_p), math.sin(phi_p)  # once per step (each helper took them again)
    depth = ph.z_top - pose.z
    normal_force = ph.normal_force
    phi0 = st.phi
    n, _, u_b = normal_force(depth, math.sin(theta + phi0), math.sin(phi0), math.cos(phi0), c_p, st.n)
    if n <= 0.0:
        return None
    t, dt_dn = _tangential(ph, st, pose, n, c_p, s_p)
    dragged = st.d > _EPS
    hump = ph.hump.state(st.d, st.s_c - 0.5 * ph.a, ph.b)
    m_h, p_h = (hump.moment, hump.force) if dragged else (0.0, 0.0)
    # Once dragged, a turning segment presses its raised heel into the rubber: at the given pad
    # pose N grows with the tilt. Holding N at its last value would bound the rubber's moment by
    # N a/2 and report a spurious tipping (docs sec. 4.3): the balance is solved with N(phi),
    # V(phi) (``follow``).
    at_phi: list = [None, None]  # the tilt's last N(phi) solve: (phi, normal_force result)
    phi = _tilt(ph, st, pose, n, n * c_p - t * s_p, m_h, p_h, dragged, depth, c_p, s_p, t, at_phi)
    if phi is not None:
        if at_phi[0] is phi:  # the balance's last evaluation was this very phi: the same solve
            n2, _, u_b2 = at_phi[1]
        else:
            n2, _, u_b2 = normal_force(depth, math.sin(theta + phi), math.sin(phi), math.cos(phi), c_p, n)
        if n2 > 0.0:
            t += dt_dn * (n2 - n)
            n = n2
        u_b = u_b2
    v = n * c_p - t * s_p  # block reaction V = N cos(phi_p) - T sin(phi_p) (vertical balance)
    separated = dragged and (v <= 0.0 or phi is None)
    return SupportResult(n, t, v, hump, st.phi if phi is None else phi, separated, ph.z_top - u_b)


def _normal(
    ph: PagePhysics, phi: float, pose: PadPose, cos_p: float, guess: float = 0.0
) -> tuple[float, float]:
    """Pad force and block compression under the pad for a segment tilt ``phi``.

    The block carries V ~ N cos(phi_p) (the friction's share of the vertical load is left out
    of the geometry to keep the step explicit); ``cos_p`` = cos(phi_p)."""
    n, _, u_b = ph.normal_force(
        ph.z_top - pose.z, math.sin(pose.theta + phi), math.sin(phi), math.cos(phi), cos_p, guess
    )
    return n, u_b


def _hump(ph: PagePhysics, st: PageState) -> HumpState:
    return ph.hump.state(st.d, st.s_c - 0.5 * ph.a, ph.b)


def _tangential(
    ph: PagePhysics, st: PageState, pose: PadPose, n: float, c: float, s: float
) -> tuple[float, float]:
    """Elasto-plastic Coulomb contact along the pad tangent y_F; updates st.xi, st.d, st.s_c.
    ``c, s`` = cos, sin of the pad's heel-up tilt phi_p.

    The pad's displacement along y_F (toward the spine) first shears the rubber, T = K_t xi.
    The page moves along its own tangent (d grows) once T exceeds the static drag force, and
    then at the kinetic one; with a hump it springs back once T falls below what holds it; the
    pad slides over the page (s_c, the page point under the pad, moves) when |T| > mu_f N.
    Returns T and dT/dN in the branch taken (0 while the page rests: T is the rubber's shear;
    the drag force's slope while the page moves; +-mu_fk while the pad slides).
    """
    bk, kt = ph.book, ph.kt
    theta = pose.theta
    yy, yz = -math.cos(theta), -math.sin(theta)  # pose.y_axis
    du = 0.0 if math.isnan(st.y_prev) else (pose.y - st.y_prev) * yy + (pose.z - st.z_prev) * yz
    s_c = st.s_c
    span = s_c - 0.5 * ph.a
    xi = st.xi + du
    mu_s, mu_k = bk.mu_paper_static, bk.mu_paper_kinetic
    q = ph.q
    rest = ph.length - s_c - 0.5 * ph.a  # PagePhysics.tail_friction's max(..., 0.0), once
    rest = 0.0 if rest < 0.0 else rest
    hump_state, b = ph.hump.state, ph.b

    def push(p: float, mu: float, sign: float) -> float:
        # _push(p, sign mu, sign tail_friction(s_c, mu), n, c, s), inlined: the same operations
        m = sign * mu
        den = c + m * s
        return (p + sign * (mu * q * rest) + m * n * c - n * s) / (1e-3 if den < 1e-3 else den)

    cap = (bk.mu_finger_static if st.stuck else bk.mu_finger_kinetic) * n
    slope, d0 = 0.0, st.d
    p0 = hump_state(d0, span, b).force if d0 > _EPS else 0.0
    start = push(p0 if d0 > _EPS else ph.euler_load(span), mu_s, 1.0)  # a flat page must buckle
    d = d0
    if kt * xi > start and start <= cap:
        for _ in range(2):  # the page slides until the shear equals the kinetic drag
            p = hump_state(d, span, b).force if d > _EPS else p0
            x = d0 + xi - push(p, mu_k, 1.0) / kt
            d = x if x > d0 else d0  # max(d0, x)
        slope = (mu_k * c - s) / (c + mu_k * s)
    elif d0 > _EPS and kt * xi < push(p0, mu_s, -1.0):
        for _ in range(2):  # the hump pushes the page back toward the free edge
            p = hump_state(d, span, b).force if d > _EPS else 0.0
            x = d0 + xi - push(p, mu_k, -1.0) / kt
            x = 0.0 if x < 0.0 else x  # max(x, 0.0)
            d = x if x < d0 else d0  # min(d0, x)
        slope = (-mu_k * c - s) / (c - mu_k * s)
    xi -= d - d0
    t = kt * xi
    if abs(t) > cap:  # the pad slides: the page point under its centre changes
        t = math.copysign(bk.mu_finger_kinetic * n, t)
        slip = xi - t / kt
        st.s_c -= slip
        xi = t / kt
        st.stuck, slope = False, math.copysign(bk.mu_finger_kinetic, t)
    else:
        st.stuck = True
    st.xi, st.d = xi, d
    return t, slope


def _tilt(
    ph: PagePhysics,
    st: PageState,
    pose: PadPose,
    n: float,
    v: float,
    m_hump: float,
    p_hump: float,
    follow: bool = False,
    depth: float = 0.0,
    c_p: float = 1.0,
    s_p: float = 0.0,
    t: float = 0.0,
    solved: list | None = None,
) -> float | None:
    """Heel-up tilt phi of the page segment from its moment balance about the pad centre:

        M_hump + P (a/2) sin(phi) + M_block(phi) - M_rubber(phi) = 0,

    the hump's end moment and its thrust P at the raised heel tipping the segment, the block
    (under it) and the rubber (above it) resisting. Decreasing in phi once the block has
    lifted off at the heel; bracketed secant from the last phi. None when no phi in
    [-1.3, 1.3] rad balances it (the segment tips over its toe). With ``follow`` the rubber's
    force follows the tilt for the fixed pad pose: N(phi) from the pad's ``depth`` below the
    block top (started from ``n``) and V(phi) = N(phi) c_p - t s_p (``c_p, s_p`` = cos, sin of
    the pad's heel-up tilt, ``t`` the tangential force); otherwise N and V are held at ``n``, ``v``.
    ``solved``, when given, receives ``[phi, normal_force(...)]`` of the last N(phi) solve (the
    caller reuses it when the returned tilt is that very phi instead of solving again).
    """
    a, kb_s, kb_r = ph.a, ph.kb_block, ph.kb_pad
    lever = 0.5 * a * p_hump
    theta = pose.theta
    moment = winkler.moment
    normal_force = ph.normal_force
    sin, cos = math.sin, math.cos

    def g(phi: float) -> float:
        if follow:
            res = normal_force(depth, sin(theta + phi), sin(phi), cos(phi), c_p, n)
            if solved is not None:
                solved[0], solved[1] = phi, res
            nn = res[0]
            vv = nn * c_p - t * s_p
        else:
            nn, vv = n, v
        return m_hump + lever * sin(phi) + moment(vv, -phi, a, kb_s) - moment(nn, sin(theta + phi), a, kb_r)

    lo, hi = -1.3, 1.3
    tol = v * a
    tol = 1e-9 * max(m_hump, tol, n * a, 1e-12)
    x0 = st.phi
    x0 = lo if lo > x0 else x0  # min(max(st.phi, lo), hi)
    x0 = hi if hi < x0 else x0
    g0 = g(x0)
    x1 = x0 + g0 * 12.0 / ((kb_s + kb_r) * a**3)  # full-contact Newton step
    x1 = lo if lo > x1 else x1
    x1 = hi if hi < x1 else x1
    for _ in range(40):
        g1 = g(x1)
        if abs(g1) < tol:
            return x1
        if g1 > 0.0:
            lo = x1
        else:
            hi = x1
        if hi - lo < 1e-10:
            break
        nxt = x1 - g1 * (x1 - x0) / (g1 - g0) if g1 != g0 else 0.5 * (lo + hi)
        x0, g0 = x1, g1
        x1 = nxt if lo < nxt < hi else 0.5 * (lo + hi)
    return None if x1 > 1.3 - 1e-6 else x1
