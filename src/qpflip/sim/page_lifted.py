"""Regime LIFTED: the page under the pad is off the block (docs/page_model.md sec. 5).

The page from the spine to the contact is a cantilever elastica clamped at the spine (tangent
+y_W) and loaded at the contact by the pad's force, with no moment there (the P_dif loop keeps
the pad perpendicular, so the pad exerts none). The pad is much stiffer than the page, so the
contact point is where the pad puts it: stuck, the material point s_c is fixed and the tip
force follows from the tabulated elastica (2 unknowns, 2 position equations); slipping, the
force lies on the kinetic friction cone and s_c is the third unknown.

The tail (the page beyond the contact, toward the free edge) is a heavy elastica lifted at the
contact without moment and lying on the block beyond its touchdown (docs/page_model.md sec.
5.1): it loads the contact with half the weight of its lifted length and with the block's
friction on its lying part when the page is dragged. The cantilever's tip force is the sum of
the pad's force and the tail's; the pad feels the difference.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from . import winkler
from .elastica import CantileverFit
from .pad import PadPose
from .page_state import PagePhysics, PageState


@dataclass(slots=True)
class LiftResult:
    """Forces of one lifted step; ``landed`` asks the caller to go back on the block."""

    n: float
    t: float
    contact: tuple[float, float]
    landed: bool = False


def step(ph: PagePhysics, st: PageState, pose: PadPose, land_tolerance: float) -> LiftResult | None:
    """Advance the lifted regime; None when the pad has lost the page."""
    cy, cz = _contact_point(ph, st, pose)
    over_block = 0.5 * ph.a < cy < ph.length - 0.5 * ph.a
    if over_block and cz < ph.z_top - land_tolerance:
        return LiftResult(st.n, st.t, (cy, cz), landed=True)
    fit = _stick(ph, st, cy, cz)
    if fit is None:
        return None
    if fit.root_curvature < 0.0:  # the page would dip into the block at the spine: it lies on it
        return LiftResult(st.n, st.t, (cy, cz), landed=True)
    tail = tail_force(ph, st, st.s_c, cy, cz)
    n, t = _forces(ph, st.s_c, fit, pose, tail)
    bk = ph.book
    limit = (bk.mu_finger_static if st.stuck else bk.mu_finger_kinetic) * n
    if n > 0.0 and abs(t) > limit:
        slid = _slip(ph, st, pose, cy, cz, math.copysign(1.0, t), tail)
        if slid is None:
            return None
        fit, st.s_c = slid
        tail = tail_force(ph, st, st.s_c, cy, cz)
        n, t = _forces(ph, st.s_c, fit, pose, tail)
        st.stuck = False
    else:
        st.stuck = True
    if n <= 0.0:
        return None
    st.alpha, st.phi_t, st.theta_t = fit.alpha, fit.phi_t, fit.theta_t
    st.f_tail, st.y_edge = tail[2], cy + ph.length - st.s_c
    return LiftResult(n, t, (cy, cz))


def tail_force(ph: PagePhysics, st: PageState, s_c: float, cy: float,
               cz: float) -> tuple[float, float, float]:
    """World force (y, z) [N] the tail exerts on the page at the contact, and the block's
    friction on the tail (along +y_W) to carry to the next step.

    Small-slope heavy beam lifted at the contact by h without moment, touching down on the
    block with zero curvature: lifted length l = (24 B h / q)^(1/4), shear at the contact
    q l / 2 (the other half rests on the block at the touchdown). A tail shorter than l rests
    on its free edge (l := L_t). The block carries q (L_t - l/2); its Coulomb friction on the
    lying part is elasto-plastic in the free edge's displacement (pre-sliding 0.1 mm).
    """
    q, rest = ph.q, max(ph.length - s_c, 0.0)
    h = max(cz - ph.z_top, 0.0)
    lifted = min((24.0 * ph.b * h / q) ** 0.25, rest) if h > 0.0 else 0.0
    cap = ph.book.mu_paper_kinetic * q * (rest - 0.5 * lifted)
    f = st.f_tail
    if not math.isnan(st.y_edge):
        f -= (cy + rest - st.y_edge) * cap / _TAIL_SLIP
    f = min(max(f, -cap), cap)
    return f, -0.5 * q * lifted, f


_TAIL_SLIP = 1e-4  # pre-sliding displacement of the tail's friction on the block [m]


def enter(ph: PagePhysics, st: PageState, pose: PadPose) -> bool:
    """Initialise the cantilever at separation (global start on the table, then Newton)."""
    target = _target(ph, st.s_c, *_contact_point(ph, st, pose))
    if target is None:
        return False
    fit = ph.cantilever.solve(target, ph.cantilever.nearest(target, rising=True))
    if not (fit.converged and fit.root_curvature >= 0.0):
        return False
    st.alpha, st.phi_t, st.theta_t = fit.alpha, fit.phi_t, fit.theta_t
    # The tail was being dragged toward the spine with the page (supported regime): its
    # friction starts at the kinetic value if the page moved, else at rest.
    moving = st.d > 0.0 and st.stuck
    st.f_tail = ph.tail_friction(st.s_c, ph.book.mu_paper_kinetic) if moving else 0.0
    st.y_edge = math.nan
    return True


def _contact_point(ph: PagePhysics, st: PageState, pose: PadPose) -> tuple[float, float]:
    """The page point under the pad centre: the pad face pushed in by the rubber's compression
    (from the last step's force; the rubber is far stiffer than a lifted page)."""
    u_r = winkler.compression(st.n, math.sin(st.rel), ph.a, ph.kb_pad)
    zy, zz = pose.z_axis
    return pose.y - u_r * zy, pose.z - u_r * zz


def _target(ph: PagePhysics, s: float, cy: float, cz: float) -> tuple[float, float] | None:
    ty, tz = cy / s, max(cz - ph.z_top, 0.0) / s
    return None if ty * ty + tz * tz >= 0.998 else (ty, tz)


def _stick(ph: PagePhysics, st: PageState, cy: float, cz: float) -> CantileverFit | None:
    target = _target(ph, st.s_c, cy, cz)
    if target is None:
        return None  # the pad is beyond the page's reach: it would have to stretch the page
    table = ph.cantilever
    fit = table.solve(target, (st.alpha, st.phi_t))
    if not fit.converged:
        fit = table.solve(target, table.nearest(target, rising=True))
    return fit if fit.converged else None


def _forces(ph: PagePhysics, s: float, fit: CantileverFit, pose: PadPose,
            tail: tuple[float, float, float]) -> tuple[float, float]:
    """Pad force on the page in the pad frame: (N along +z_F, T along +y_F).

    The cantilever's tip force (alpha B / s^2 along beta) is the pad's plus the tail's."""
    f = fit.alpha * ph.b / (s * s)
    beta = fit.theta_t - fit.phi_t
    fy, fz = f * math.cos(beta) - tail[0], f * math.sin(beta) - tail[1]
    (zy, zz), (yy, yz) = pose.z_axis, pose.y_axis
    return fy * zy + fz * zz, fy * yy + fz * yz


def _slip(ph: PagePhysics, st: PageState, pose: PadPose, cy: float, cz: float,
          sign: float, tail: tuple[float, float, float]) -> tuple[CantileverFit, float] | None:
    """Newton on (alpha, phi_t, s_c): tip at the contact, pad force on the kinetic cone.

    The tip force is the pad's (on the cone, direction beta_c) plus the tail's F_t: its
    direction is beta = beta_c - asin((F_t x e_c) / F), F from the current iterate (the tail is
    a small correction, so this fixed point converges with the Newton iterations)."""
    (zy, zz), (yy, yz) = pose.z_axis, pose.y_axis
    mu = ph.book.mu_finger_kinetic
    cone = math.atan2(zz + sign * mu * yz, zy + sign * mu * yy)
    cone += 2.0 * math.pi * round((st.theta_t - st.phi_t - cone) / (2.0 * math.pi))
    ey, ez = math.cos(cone), math.sin(cone)
    cross = tail[0] * ez - tail[1] * ey
    beta = cone
    table = ph.cantilever
    a, p, s = st.alpha, st.phi_t, st.s_c
    hz = cz - ph.z_top
    length = ph.length
    for _ in range(12):
        if cross != 0.0 and a > 0.0:
            beta = cone - math.asin(min(max(cross * s * s / (a * ph.b), -1.0), 1.0))
        y, z, th, ((ya, yp), (za, zp), (tha, thp)) = table.lookup(a, p)
        r = (s * y - cy, s * z - hz, th - p - beta)
        if abs(r[0]) + abs(r[1]) < 1e-8 and abs(r[2]) < 1e-6:
            fit = CantileverFit(a, p, (y, z), th, True, table.root_curvature_at(a, p))
            return (fit, s) if 0.0 < s < length else None
        m = ((s * ya, s * yp, y), (s * za, s * zp, z), (tha, thp - 1.0, 0.0))
        step = _solve3(m, r)
        if step is None:
            return None
        da, dp, ds = step
        k = min(1.0, 8.0 / max(abs(da), 1e-12), 0.3 / max(abs(dp), 1e-12),
                0.2 * s / max(abs(ds), 1e-12))
        a = min(max(a - k * da, 0.0), float(table.alpha[-1]))
        p = min(max(p - k * dp, 0.0), math.pi)
        s = s - k * ds
        if not 0.0 < s < length:
            return None  # the page slid out from under the pad
    return None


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
