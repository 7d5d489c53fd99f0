"""Regime LIFTED: the page under the pad is off the block (docs/page_model.md sec. 3.2, 5).

The page from the spine to the contact is an elastica clamped at the spine (tangent +y_W) and
held by the pad: the rubber, far stiffer than the page, fixes the contact point and the page's
angle there (up to the rubber's own tilt under the page's end moment), so the page carries a
tip force AND a tip moment -- at separation it inherits the hump's end moment. It is solved as
two moment-free table cantilevers of one pendulum trajectory (``clamped``): 3 unknowns
(a1, p, s1) when the pad sticks, the contact's arc s_c a fourth when it slides on the kinetic
friction cone.

The tail (the page beyond the contact, toward the free edge) is a heavy elastica lifted at the
contact without moment and lying on the block beyond its touchdown (docs/page_model.md sec.
5.1): it loads the contact with half the weight of its lifted length and with the block's
friction on its lying part when the page is dragged. The cantilever's tip force is the sum of
the pad's force and the tail's; the pad feels the difference.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from qpflip.sim import winkler
from qpflip.sim.pad import PadPose
from qpflip.sim.page_clamped import Clamped, clamped, clamped_fixed
from qpflip.sim.page_state import PagePhysics, PageState


@dataclass(slots=True)
class LiftResult:
    """Forces of one lifted step; ``landed`` asks the caller to go back on the block."""

    n: float
    t: float
    contact: tuple[float, float]
    landed: bool = False


def step(ph: PagePhysics, st: PageState, pose: PadPose, land_tolerance: float) -> LiftResult | None:
    """Advance the lifted regime; None when the pad has lost the page."""
    # One sin / cos of the pad angle for the pad axes z_F = (sin, -cos), y_F = (-cos, -sin)
    # (PadPose.z_axis / y_axis, the same values) used by the contact point and the pad forces.
    theta = pose.theta
    sth, cth = math.sin(theta), math.cos(theta)
    # _contact_point, inlined
    u_r = winkler.compression(st.n, math.sin(st.rel), ph.a, ph.kb_pad)
    cy, cz = pose.y - u_r * sth, pose.z - u_r * -cth
    a = ph.a
    length = ph.length
    over_block = 0.5 * a < cy < length - 0.5 * a
    if over_block and cz < ph.z_top - land_tolerance:
        return LiftResult(st.n, st.t, (cy, cz), landed=True)
    s_c = st.s_c
    tz = cz - ph.z_top
    ty, tz = cy / s_c, (0.0 if tz < 0.0 else tz) / s_c  # _target(...) is None, inlined
    if ty * ty + tz * tz >= 0.998:
        return None  # the pad is beyond the page's reach: it would have to stretch the page
    psi = theta - _rubber_tilt(ph, st, theta)
    sol = clamped_fixed(ph, s_c, cy, cz, psi, (st.alpha, st.phi_t, st.s1), 14)  # _hold
    if sol is None:
        sol = _hold_restart(ph, st, cy, cz, psi)
        if sol is None:
            slid = _slip_hold(ph, st, pose, cy, cz, psi, None)
            if slid is None:
                return None
            cl, st.s_c = slid
            tail = tail_force(ph, st, st.s_c, cy, cz)
            n, t = _pad_forces(cl, pose, tail)
            st.stuck = False
            if n <= 0.0:
                return None
            _keep(st, cl, psi)
            st.f_tail, st.y_edge = tail[2], cy + length - st.s_c
            return LiftResult(n, t, (cy, cz))
    cl = sol[0]
    cl.pad_moment = cl.moment  # held
    if cl.root_curvature < 0.0:  # the page would dip into the block at the spine: it lies on it
        return LiftResult(st.n, st.t, (cy, cz), landed=True)
    tail = tail_force(ph, st, s_c, cy, cz)
    # _pad_forces, inlined: zy, zz = sth, -cth; yy, yz = -cth, -sth
    force, beta = cl.force, cl.beta
    fy = force * math.cos(beta) - tail[0]
    fz = force * math.sin(beta) - tail[1]
    n, t = fy * sth + fz * -cth, fy * -cth + fz * -sth
    bk = ph.book
    limit = (bk.mu_finger_static if st.stuck else bk.mu_finger_kinetic) * n
    if n > 0.0 and abs(t) > limit:
        sign = math.copysign(1.0, t)
        (zy, zz), (yy, yz) = pose.z_axis, pose.y_axis
        mu = bk.mu_finger_kinetic
        cone = math.atan2(zz + sign * mu * yz, zy + sign * mu * yy)
        cone += 2.0 * math.pi * round((cl.beta - cone) / (2.0 * math.pi))
        slid = held(ph, st.s_c, cy, cz, psi, (cl.a1, cl.p, cl.s1), cone=cone, tail=tail)
        if slid is None:
            return None
        cl, st.s_c = slid
        tail = tail_force(ph, st, st.s_c, cy, cz)
        n, t = _pad_forces(cl, pose, tail)
        st.stuck = False
    else:
        st.stuck = True
    if n <= 0.0 and st.stuck:
        # Held stuck, the page would pull on the pad (a unilateral contact cannot): before
        # declaring it lost, the pad slipping along the page on its friction cone (docs sec. 5).
        slid = _slip_hold(ph, st, pose, cy, cz, psi, None)
        if slid is not None:
            cl, st.s_c = slid
            tail = tail_force(ph, st, st.s_c, cy, cz)
            n, t = _pad_forces(cl, pose, tail)
            st.stuck = False
    if n <= 0.0:
        return None
    st.psi_prev, st.m_prev = st.theta_t, st.m_pad
    st.alpha, st.phi_t, st.s1, st.m_pad, st.theta_t = cl.a1, cl.p, cl.s1, cl.pad_moment, psi  # _keep
    st.f_tail, st.y_edge = tail[2], cy + length - st.s_c
    return LiftResult(n, t, (cy, cz))


def _hold_restart(ph: PagePhysics, st: PageState, cy: float, cz: float, psi: float):
    """The held page when the last step's solution does not converge: from the moment-free
    table start."""
    target = _target(ph, st.s_c, cy, cz)
    if target is None:
        return None
    a, p = ph.cantilever.nearest(target, rising=True)
    return held(ph, st.s_c, cy, cz, psi, (a, p, st.s_c), iters=24)


def _keep(st: PageState, cl: Clamped, psi: float) -> None:
    st.psi_prev, st.m_prev = st.theta_t, st.m_pad
    st.alpha, st.phi_t, st.s1, st.m_pad, st.theta_t = cl.a1, cl.p, cl.s1, cl.pad_moment, psi


def held(
    ph: PagePhysics,
    s_c: float,
    cy: float,
    cz: float,
    psi: float,
    guess: tuple[float, float, float],
    cone: float | None = None,
    tail: tuple[float, float, float] | None = None,
    iters: int = 14,
):
    """The page held by the pad: the elastica from the spine to the contact (cy, cz) at arc
    s_c, clamped there at the angle psi by the rubber (``pad_moment`` = the page's end moment,
    which the rubber carries). Returns (Clamped, s_c) or None."""
    sol = clamped(ph, s_c, cy, cz, psi, guess, cone, tail, iters)
    if sol is not None:
        sol[0].pad_moment = sol[0].moment
    return sol


def _pad_forces(cl: Clamped, pose: PadPose, tail: tuple[float, float, float]) -> tuple[float, float]:
    """Pad force on the page in the pad frame (N along +z_F, T along +y_F): the page's end
    force minus the tail's."""
    fy = cl.force * math.cos(cl.beta) - tail[0]
    fz = cl.force * math.sin(cl.beta) - tail[1]
    (zy, zz), (yy, yz) = pose.z_axis, pose.y_axis
    return fy * zy + fz * zz, fy * yy + fz * yz


def tail_force(
    ph: PagePhysics, st: PageState, s_c: float, cy: float, cz: float
) -> tuple[float, float, float]:
    """World force (y, z) [N] the tail exerts on the page at the contact, and the block's
    friction on the tail (along +y_W) to carry to the next step.

    Small-slope heavy beam lifted at the contact by h without moment, touching down on the
    block with zero curvature: lifted length l = (24 B h / q)^(1/4), shear at the contact
    q l / 2 (the other half rests on the block at the touchdown). A tail shorter than l rests
    on its free edge (l := L_t). The block carries q (L_t - l/2); its Coulomb friction on the
    lying part is elasto-plastic in the free edge's displacement (pre-sliding 0.1 mm).
    """
    # min / max written as the comparisons they make (first argument kept on ties and NaN)
    q, rest = ph.q, ph.length - s_c
    rest = 0.0 if rest < 0.0 else rest  # max(L - s_c, 0.0)
    h = cz - ph.z_top
    h = 0.0 if h < 0.0 else h  # max(cz - z_top, 0.0)
    if h > 0.0:
        lifted = (24.0 * ph.b * h / q) ** 0.25
        lifted = rest if rest < lifted else lifted  # min(l, rest)
    else:
        lifted = 0.0
    cap = ph.book.mu_paper_kinetic * q * (rest - 0.5 * lifted)
    f = st.f_tail
    if not math.isnan(st.y_edge):
        f -= (cy + rest - st.y_edge) * cap / _TAIL_SLIP
    lo = -cap
    f = lo if lo > f else f  # min(max(f, -cap), cap)
    f = cap if cap < f else f
    return f, -0.5 * q * lifted, f


_TAIL_SLIP = 1e-4  # pre-sliding displacement of the tail's friction on the block [m]


def enter(ph: PagePhysics, st: PageState, pose: PadPose, hump=None) -> bool:
    """Initialise the held page at separation (Newton from the hump, else a table start).

    The page keeps the supported regime's end angle psi = -phi at the pad (the rubber held the
    segment there) and its end moment: the lifted page starts as the hump it was."""
    cy, cz = _contact_point(ph, st, pose)
    target = _target(ph, st.s_c, cy, cz)
    if target is None:
        return False
    psi = pose.theta - st.rel
    sol = None
    span = st.s_c - 0.5 * ph.a
    if hump is not None and hump.k > 0.0 and span > 0.0:
        # Piece 1 = spine to the hump's first inflection point (arc l/4): alpha = K^2, the
        # thrust along -y_W, phi = (slope there) - pi.
        kk = math.sqrt(max(hump.force, 1e-12) * span * span / (16.0 * ph.b))
        sol = held(ph, st.s_c, cy, cz, psi, (kk * kk, hump.max_slope - math.pi, 0.25 * span), iters=30)
    if sol is None:
        st.alpha, st.phi_t, st.s1 = 0.0, 0.5 * math.pi, st.s_c
        st.alpha, st.phi_t = ph.cantilever.nearest(target, rising=True)
        sol = held(ph, st.s_c, cy, cz, psi, (st.alpha, st.phi_t, st.s_c), iters=30)
    if sol is not None and sol[0].root_curvature >= 0.0:
        cy0, cz0 = cy, cz
        n0 = _pad_forces(sol[0], pose, tail_force(ph, st, st.s_c, cy0, cz0))[0]
        if n0 <= 0.0:  # held stuck it would pull on the pad: not admissible (unilateral)
            sol = None
    if sol is None or sol[0].root_curvature < 0.0:
        # No page held *stuck* at the pad's pose (at the tilt bound the supported regime may
        # leave too little page between spine and pad for the pad's angle): the page slips
        # on the pad, on the kinetic friction cone, to where it is held (docs sec. 5).
        slid = _slip_hold(ph, st, pose, cy, cz, psi, hump)
        if slid is None:
            return False
        sol = slid
        st.s_c, st.stuck = slid[1], False
    _keep(st, sol[0], psi)
    # The tail was being dragged toward the spine with the page (supported regime): its
    # friction starts at the kinetic value if the page moved, else at rest.
    moving = st.d > 0.0 and st.stuck
    st.f_tail = ph.tail_friction(st.s_c, ph.book.mu_paper_kinetic) if moving else 0.0
    st.y_edge = math.nan
    st.psi_prev = math.nan  # no secant across the switch
    return True


def _slip_hold(ph: PagePhysics, st: PageState, pose: PadPose, cy: float, cz: float, psi: float, hump):
    """The held page slipping on the pad (the pad force on its kinetic cone, s_c free) when no
    stuck equilibrium exists: either sense, from the hump's start and from the table's;
    the first with the pad pressing and the page rising from the spine. (Clamped, s_c) or None."""
    target = _target(ph, st.s_c, cy, cz)
    if target is None:
        return None
    starts = []
    span = st.s_c - 0.5 * ph.a
    if hump is not None and hump.k > 0.0 and span > 0.0:
        kk = math.sqrt(max(hump.force, 1e-12) * span * span / (16.0 * ph.b))
        starts.append((kk * kk, hump.max_slope - math.pi, 0.25 * span))
    starts.append((*ph.cantilever.nearest(target, rising=True), st.s_c))
    tail = tail_force(ph, st, st.s_c, cy, cz)
    (zy, zz), (yy, yz) = pose.z_axis, pose.y_axis
    mu = ph.book.mu_finger_kinetic
    for sign in (1.0, -1.0):
        cone = math.atan2(zz + sign * mu * yz, zy + sign * mu * yy)
        for guess in starts:
            out = held(ph, st.s_c, cy, cz, psi, guess, cone=cone, tail=tail, iters=30)
            if out is None or out[0].root_curvature < 0.0:
                continue
            n, t = _pad_forces(out[0], pose, tail_force(ph, st, out[1], cy, cz))
            if n > 0.0 and t * sign > 0.0:
                return out
    return None


def _contact_point(ph: PagePhysics, st: PageState, pose: PadPose) -> tuple[float, float]:
    """The page point under the pad centre: the pad face pushed in by the rubber's compression
    (from the last step's force; the rubber is far stiffer than a lifted page)."""
    u_r = winkler.compression(st.n, math.sin(st.rel), ph.a, ph.kb_pad)
    zy, zz = pose.z_axis
    return pose.y - u_r * zy, pose.z - u_r * zz


def _target(ph: PagePhysics, s: float, cy: float, cz: float) -> tuple[float, float] | None:
    ty, tz = cy / s, max(cz - ph.z_top, 0.0) / s
    return None if ty * ty + tz * tz >= 0.998 else (ty, tz)


# --- The page held by the pad: tip force AND tip moment (docs/page_model.md sec. 5.3) -------


def _rubber_tilt(ph: PagePhysics, st: PageState, theta: float) -> float:
    """Relative tilt pad - page at the pad (``theta``: the pad's angle): the rubber
    (tensionless Winkler, moment M_r(N, sin(rel))) carries the page's end moment M_p. One
    linearised step on M_r(rel) = M_p(psi), psi = theta - rel, from the last step's page angle
    and moment:

        rel = rel0 + (M_p - M_r(rel0)) / (k_r + k_p),   rel0 = theta - psi_last,

    k_r = dM_r/drel (kb a^3 / 12 in full contact, falling to 0 as the resultant reaches the
    pad's edge), k_p = 8 B / s (twice the clamped end's 4 B / s: a stable over-estimate).
    Where the rubber cannot carry the moment (|M_p| -> N a/2) the page turns against the pad.
    k_r is the central difference of M_r over +-1e-4 rad (the three moments in one
    :func:`winkler.moment3` call)."""
    rel0 = theta - st.theta_t
    h = 1e-4
    m0, mp, mm = winkler.moment3(
        st.n, math.sin(rel0), math.sin(rel0 + h), math.sin(rel0 - h), ph.a, ph.kb_pad
    )
    k_r = (mp - mm) / (2.0 * h)
    # (min / max below written as the comparisons they make: first argument kept on ties and NaN)
    s_c = st.s_c
    k_p = 8.0 * ph.b / (1e-3 if s_c < 1e-3 else s_c)  # 8 B / max(s_c, 1e-3)
    # The page's moment can turn with its end angle much faster than the clamped end's 4 B / s
    # (a curled page near a fold): the last two steps' secant, when larger, keeps the step from
    # overshooting into a period-2 alternation of psi (a numerical artefact, not the page).
    dpsi = st.theta_t - st.psi_prev
    if abs(dpsi) > 1e-4:
        x = abs((st.m_pad - st.m_prev) / dpsi)
        k_p = x if x > k_p else k_p  # max(k_p, x)
    step = (st.m_pad - m0) / ((0.0 if k_r < 0.0 else k_r) + k_p)  # max(k_r, 0.0)
    # Where the rubber can hardly carry the page's moment (N a/2 near |M|, k_r -> 0) the
    # linearised step can swing psi by tens of degrees into shapes without a held equilibrium;
    # the page turns on the pad through the intermediate angles: at most _REL_STEP per step.
    step = -_REL_STEP if step < -_REL_STEP else step  # min(max(step, -R), R)
    step = _REL_STEP if step > _REL_STEP else step
    rel = rel0 + step
    rel = -_REL_MAX if rel < -_REL_MAX else rel  # min(max(rel, -M), M)
    return _REL_MAX if rel > _REL_MAX else rel


_REL_STEP = 0.05  # largest change of the pad-vs-page tilt in one step [rad] (~3 deg)
_REL_MAX = 0.6  # bound on the pad-vs-page tilt in the lifted regime [rad]
