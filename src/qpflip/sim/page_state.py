"""Internal state and derived constants of the page model (used by page.py and its regimes)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

from qpflip.sim.books import Book
from qpflip.sim.elastica import CantileverTable, HumpTable
from qpflip.sim.pad import PadGeometry


class Mode(str, Enum):
    """Contact regime of the page under the pad."""

    FREE = "free"  # no contact; the page lies flat
    SUPPORTED = "supported"  # the pad presses the page onto the page block
    LIFTED = "lifted"  # the page under the pad is off the block, held by the pad


@dataclass(slots=True)
class PageState:
    """Mutable state the model carries from step to step."""

    mode: Mode = Mode.FREE
    stuck: bool = True  # no relative sliding between pad and page
    s_c: float = 0.0  # material coordinate (arc length from the spine) under the pad centre [m]
    d: float = 0.0  # dragged length: page pushed toward the spine, s_c - y_pad [m]
    phi: float = 0.0  # heel-up tilt of the page segment under the pad (supported) [rad]
    y_prev: float = math.nan  # pad y at the previous step [m]
    z_prev: float = math.nan  # pad z at the previous step [m]
    xi: float = 0.0  # shear of the rubber along y_F (supported) [m]
    n: float = 0.0  # last normal force [N]
    t: float = 0.0  # last tangential force along +y_F [N]
    rel: float = 0.0  # last relative tilt pad - page [rad]
    alpha: float = 0.0  # lifted: F s1^2 / B of piece 1
    phi_t: float = 0.5 * math.pi  # lifted: angle force -> tangent at piece 1's tip [rad]
    theta_t: float = 0.0  # lifted: page tangent angle at the pad [rad]
    psi_prev: float = math.nan  # lifted: theta_t of the step before (the rubber tilt's secant)
    m_prev: float = 0.0  # lifted: m_pad of the step before
    s1: float = 0.0  # lifted: arc of piece 1 (spine -> zero-moment point) [m]
    m_pad: float = 0.0  # lifted: moment about the pad centre carried by the rubber [N m]
    f_tail: float = 0.0  # lifted: block friction on the tail's lying part, along +y_W [N]
    y_edge: float = math.nan  # lifted: y of the free edge (tail on the block) last step [m]


class PagePhysics:
    """Constants derived from the book, the pad and the scene (SI units), read every step.

    Plain attributes (not properties) because the regimes read them many times per step.
    """

    __slots__ = (
        "a",
        "b",
        "book",
        "cantilever",
        "hump",
        "k_block",
        "k_pad",
        "kb_block",
        "kb_pad",
        "kt",
        "length",
        "pad",
        "q",
        "z_top",
    )

    def __init__(
        self, book: Book, pad: PadGeometry, z_top: float, hump: HumpTable, cantilever: CantileverTable
    ) -> None:
        self.book, self.pad, self.z_top = book, pad, z_top
        self.hump, self.cantilever = hump, cantilever
        self.a = pad.side  # pad side = length of the page segment under the pad [m]
        self.b = book.flexural_rigidity  # EI of the page [N m^2]
        self.kb_pad, self.k_pad, self.kt = pad.kb, pad.stiffness, pad.shear_stiffness
        self.k_block = book.support_modulus * self.a**2  # block stiffness under the pad [N/m]
        self.kb_block = book.support_modulus * self.a  # per unit length [N/m^2]
        self.q = book.weight_per_length
        self.length = book.length

    def euler_load(self, span: float) -> float:
        """Clamped-clamped Euler load 4 pi^2 EI / span^2 [N] (Timoshenko & Gere eq. 2-30)."""
        return 4.0 * math.pi**2 * self.b / max(span, 1e-6) ** 2

    def tail_friction(self, s_c: float, mu: float) -> float:
        """Friction of the page beyond the pad's toe dragged over the block [N]."""
        return mu * self.q * max(self.length - s_c - 0.5 * self.a, 0.0)

    def normal_force(
        self, depth: float, s_pad: float, s_block: float, cos_pad: float, ratio: float, guess: float = 0.0
    ) -> tuple[float, float, float]:
        """Pad force N and the rubber and block compressions at the pad centre.

        The rubber (along the pad normal, slope ``s_pad``) and the page block (vertical, slope
        ``s_block``), both tensionless Winkler foundations, are in series:
        u_r(N) cos(phi) + u_b(ratio N) = depth, where ``depth`` = z_top - z_pad is how far the
        pad centre is below the unloaded block top, cos(phi) = ``cos_pad`` the cosine of the
        segment's tilt and ``ratio`` = V / N. Both compressions are monotone in the force, so
        Newton on N converges in a few steps.
        """
        a, kb_r, kb_b = self.a, self.kb_pad, self.kb_block
        reach = abs(s_pad) * 0.5 * a * cos_pad + abs(s_block) * 0.5 * a
        if depth + reach <= 0.0:
            return 0.0, 0.0, 0.0
        # max(x, c) written as the comparison it makes (x kept on ties and NaN): c if c > x else x
        ratio = 1e-3 if ratio < 1e-3 else ratio
        if guess > 0.0:
            n = guess
        else:
            n = (1e-6 if depth < 1e-6 else depth) / (cos_pad / self.k_pad + ratio / self.k_block)
        tol = abs(depth)
        tol = 1e-9 * (1e-6 if tol < 1e-6 else tol)
        # winkler.compression and _dcomp inlined for both layers (the same operations): the
        # Newton loop runs a few times per call, several calls per step.
        sr, sb = abs(s_pad), abs(s_block)
        half_r, half_b = sr * 0.5 * a, sb * 0.5 * a  # contact-limit compressions
        kra, kba = kb_r * a, kb_b * a
        for _ in range(30):
            m = ratio * n  # the block's force
            if n <= 0.0:
                u_r, d_r = -half_r, 1.0 / kra
            else:
                u_r = n / kra
                if u_r >= half_r:
                    d_r = 1.0 / kra
                else:
                    u_r = math.sqrt(2.0 * sr * n / kb_r) - half_r
                    d_r = math.sqrt(sr / (2.0 * kb_r * n))
            if m <= 0.0:
                u_b, d_b = -half_b, 1.0 / kba
            else:
                u_b = m / kba
                if u_b >= half_b:
                    d_b = 1.0 / kba
                else:
                    u_b = math.sqrt(2.0 * sb * m / kb_b) - half_b
                    d_b = math.sqrt(sb / (2.0 * kb_b * m))
            err = u_r * cos_pad + u_b - depth
            if abs(err) < tol:
                break
            slope = cos_pad * d_r + ratio * d_b
            x = n - err / slope
            h = 0.5 * n
            n = h if h > x else x  # max(x, h)
        return n, u_r, u_b


def _dcomp(force: float, s: float, a: float, kb: float) -> float:
    """d(compression)/d(force) of :func:`winkler.compression`."""
    full = 1.0 / (kb * a)
    if force / (kb * a) >= abs(s) * 0.5 * a or force <= 0.0:
        return full
    return math.sqrt(abs(s) / (2.0 * kb * force))
