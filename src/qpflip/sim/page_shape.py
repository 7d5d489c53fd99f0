"""The page's cross-section curve, built on request from a small immutable record.

The camera runs at 30 fps, the model at 125-500 Hz: each step stores only a :class:`PageShape`
(a few numbers) and the (N, 2) curve is computed when :meth:`PageShape.curve` is called.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from qpflip.sim.elastica import cantilever_curve, hump_curve


@dataclass(slots=True)
class PageShape:
    """Enough to draw the page from the spine (0, z_top) to its free edge.

    Attributes:
        mode: "free", "supported" or "lifted".
        z_top: Height of the page block's top [m]. length: Page length L [m].
        pad_side: Pad side a [m]. s_c: Arc length of the point under the pad centre [m].
        y_pad: Pad centre y (supported) [m]. k, d: Hump modulus and dragged length.
        phi: Heel-up tilt of the segment under the pad (supported) [rad].
        alpha: Lifted: the load parameter F s_c^2 / B of the page's end force.
        phi_t, s1, psi: Lifted page (page_clamped.Clamped): angle force -> tangent at piece 1's
            tip, piece 1's arc (spine -> zero-moment point), the page's angle at the pad.
    """

    mode: str
    z_top: float
    length: float
    pad_side: float = 0.0
    s_c: float = 0.0
    y_pad: float = 0.0
    k: float = 0.0
    d: float = 0.0
    phi: float = 0.0
    alpha: float = 0.0
    phi_t: float = 0.5 * math.pi
    s1: float = 0.0
    psi: float = 0.0

    def curve(self, n: int = 64) -> np.ndarray:
        """(about n, 2) points (y, z) [m] along the page from the spine to the free edge."""
        if self.mode == "supported" and self.d > 0.0:
            pts = self._supported(n)
        elif self.mode == "lifted":
            pts = self._lifted(n)
        else:
            pts = np.column_stack([np.linspace(0.0, self.length, n), np.zeros(n)])
        pts[:, 1] += self.z_top
        return pts

    def _supported(self, n: int) -> np.ndarray:
        a = self.pad_side
        arc = self.s_c - 0.5 * a
        hump = hump_curve(self.k, arc, max(n // 2, 8))
        c, s = math.cos(self.phi), math.sin(self.phi)
        heel = np.array([self.y_pad - 0.5 * a * c, 0.5 * a * s])
        toe = np.array([self.y_pad + 0.5 * a * c, -0.5 * a * s])
        chord = max(hump[-1, 0], 1e-9)
        # Stretch the hump so that it meets the tilted segment's heel (the block is compliant).
        hump = np.column_stack([hump[:, 0] * heel[0] / chord, hump[:, 1] + hump[:, 0] / chord * heel[1]])
        tail = max(self.length - self.s_c - 0.5 * a, 0.0)
        end = np.array([toe[0] + tail, 0.0])
        return np.vstack([hump, toe, end])

    def _lifted(self, n: int) -> np.ndarray:
        body = self._held(max(n - 8, 8))
        tip = body[-1]
        d = body[-1] - body[-2]
        d = d / max(float(np.hypot(*d)), 1e-12)
        tail = max(self.length - self.s_c, 0.0)
        steps = np.linspace(0.0, tail, 9)[1:]
        rest = tip + steps[:, None] * d
        if d[1] < 0.0 and rest[-1, 1] < 0.0:
            # The straight tail would enter the block: from where it meets the block top, the
            # rest of it lies on the block (same length, horizontal, same sense along y).
            reach = -tip[1] / d[1] if tip[1] > 0.0 else 0.0
            land = tip + reach * d
            flat = np.sign(d[0]) if abs(d[0]) > 1e-9 else 1.0
            over = steps > reach
            rest[over] = land + np.column_stack([flat * (steps[over] - reach), np.zeros(over.sum())])
        return np.vstack([body, rest])

    def _held(self, n: int) -> np.ndarray:
        """Spine -> pad: piece 1 (cut at s_c when it runs on beyond the pad), then piece 2 run
        back from piece 1's tip to the pad (page_clamped.Clamped)."""
        s = self.s_c
        s1 = self.s1 if self.s1 > 0.0 else s
        p, a1 = self.phi_t, self.alpha * (s1 / self.s_c) ** 2
        e = s1 - s
        one = _signed_curve(a1, p, n) * s1
        if e >= 0.0:
            arc = np.linspace(0.0, s1, len(one))
            keep = arc < s
            end = np.array([np.interp(s, arc, one[:, 0]), np.interp(s, arc, one[:, 1])])
            return np.vstack([one[keep], end])
        two = _signed_curve(a1 * (e / s1) ** 2, p, n) * (-e)
        c, sn = math.cos(self.psi + math.pi), math.sin(self.psi + math.pi)
        two = np.column_stack([c * two[:, 0] - sn * two[:, 1], sn * two[:, 0] + c * two[:, 1]])
        two = two - two[-1] + one[-1]  # its tip on piece 1's tip, its root at the pad
        return np.vstack([one, two[-2::-1]])


def _signed_curve(alpha: float, phi_t: float, n: int) -> np.ndarray:
    """cantilever_curve extended to phi_t < 0 by the mirror z -> -z."""
    pts = cantilever_curve(alpha, abs(phi_t), n)
    if phi_t < 0.0:
        pts[:, 1] = -pts[:, 1]
    return pts
