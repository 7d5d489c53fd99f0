"""Quasi-static, reduced-order contact model of a book page under the finger pad.

The page is a 2-D inextensible elastica in the cross-section plane (y_W, z_W), clamped at the
spine (0, z_top) and lying on the page block (the plane z = z_top, a tensionless Winkler
foundation). The pad presses and rubs it with Coulomb friction. Three regimes, chosen every
step by the force balance (docs/page_model.md):

- ``free``: no contact, the page lies flat;
- ``supported``: the pad presses the page on the block; the pad sticks or slips; when it
  sticks and moves toward the spine, the dragged length buckles the span between spine and pad
  (clamped-clamped elastica) and the hump's end moment tilts the page under the pad;
- ``lifted``: the block reaction under the pad has vanished; the page is a cantilever elastica
  loaded by the pad.

``PageModel.step(pose, dt)`` costs a few tens of microseconds; the page curve for the camera is
built only when ``ContactState.curve()`` is called.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from qpflip.errors import ConfigError, NonFiniteInputError
from qpflip.sim import page_lifted, page_support, winkler
from qpflip.sim.books import NOMINAL_PRESS_Y, Book
from qpflip.sim.elastica import cantilever_table, hump_table
from qpflip.sim.pad import PadGeometry, PadPose
from qpflip.sim.page_shape import PageShape
from qpflip.sim.page_state import Mode, PagePhysics, PageState


@dataclass(frozen=True, slots=True)
class PageConfig:
    """Scene and contact settings of the page model.

    Attributes:
        pad: Pad geometry and rubber stiffness (shared with the taxel model).
        z_top: Height of the page block's top, where the page lies [m] (camera default 0.03).
        land_tolerance: A lifted page goes back on the block once the contact point is this far
            below z_top [m] (hysteresis against chattering at the boundary).
    """

    pad: PadGeometry = field(default_factory=PadGeometry)
    z_top: float = 0.03
    land_tolerance: float = 2e-4

    def __post_init__(self) -> None:
        if not (math.isfinite(self.z_top) and self.land_tolerance >= 0.0):
            raise ConfigError(f"bad page config: {self}")


@dataclass(slots=True)
class ContactState:
    """What the pad feels and what the page looks like after one step (SI units).

    Forces are those the pad exerts on the page, in the finger frame F. A fresh record is
    returned every step (treat it as read-only; it is not frozen only because frozen
    dataclasses cost ~5 us to build, a tenth of a step).

    Attributes:
        t: Model time [s]. contact: The pad touches the page. mode: "free", "supported", "lifted".
        stuck: No sliding between pad and page. separated: The page under the pad is off the block.
        normal_force: N along +z_F [N]. tangential_force: T along +y_F [N].
        mu: T / N (NaN without contact).
        penetration: Rubber compression at the pad centre [m] (the taxel model's input).
        relative_tilt: Pad angle minus page angle at the contact [rad]; > 0 unloads the left
            (-y_F) columns.
        page_angle: psi, tangent of the page at the contact (toward the free edge) from +y_W,
            positive toward +z_W [rad]; the pad is perpendicular to the page at theta = psi.
        contact_point: Page point under the pad centre (y, z) [m]. contact_s: its arc length
            from the spine [m]. dragged_length: Page pushed toward the spine, d [m].
        buckle_height: Supported: rise of the hump between spine and pad; lifted: height of
            the contact point above the block top [m] (the full shape is in :meth:`curve`).
        hump_force: Axial compression carried by the page between spine and pad [N].
        support_reaction: Block reaction under the pad [N].
        shape: Record from which :meth:`curve` builds the cross-section.
    """

    t: float
    contact: bool
    mode: str
    stuck: bool
    separated: bool
    normal_force: float
    tangential_force: float
    mu: float
    penetration: float
    relative_tilt: float
    page_angle: float
    contact_point: tuple[float, float]
    contact_s: float
    dragged_length: float
    buckle_height: float
    hump_force: float
    support_reaction: float
    shape: PageShape

    def curve(self, n: int = 64) -> np.ndarray:
        """(about n, 2) page cross-section (y, z) [m], spine to free edge."""
        return self.shape.curve(n)


def critical_press_force(
    book: Book, press_y: float = NOMINAL_PRESS_Y, pad: PadGeometry | None = None, sliding: bool = False
) -> float:
    """Smallest pad force [N] at which rubbing at ``press_y`` drags the page (closed form).

    A level pad on the flat page moves it toward the spine when its friction beats the block's
    static friction, the tail's friction and the Euler load of the clamped span between spine
    and heel, l = press_y - a/2:  mu_f N >= mu_ps N + 4 pi^2 EI / l^2 + mu_ps q (L - y - a/2).
    ``sliding=True`` uses the pad's kinetic coefficient (the pad already slides when the force
    is raised), otherwise the static one (the pad starts from rest).
    """
    pad = pad or PadGeometry()
    a = pad.side
    span = press_y - 0.5 * a
    if span <= 0.0 or press_y + 0.5 * a >= book.length:
        raise ConfigError(f"press_y={press_y} m puts the pad off the page of {book.name}")
    mu_f = book.mu_finger_kinetic if sliding else book.mu_finger_static
    mu_p = book.mu_paper_static
    tail = mu_p * book.weight_per_length * (book.length - press_y - 0.5 * a)
    return (4.0 * math.pi**2 * book.flexural_rigidity / span**2 + tail) / (mu_f - mu_p)


class PageModel:
    """The page of one book under the pad; call :meth:`step` once per control cycle."""

    def __init__(self, book: Book, config: PageConfig | None = None) -> None:
        self.book = book
        self.config = config or PageConfig()
        self._ph = PagePhysics(book, self.config.pad, self.config.z_top, hump_table(), cantilever_table())
        # The flat page's shape record is the same every free step: one (read-only) instance.
        self._free_shape = PageShape("free", self._ph.z_top, book.length)
        self.reset()

    def reset(self) -> None:
        """Flat page, no contact, time 0."""
        self._st = PageState()
        self._t = 0.0
        self._y = 0.0
        self._last = self._record(0.0, 0.0, 0.0, (0.0, self.config.z_top), 0.0, 0.0, 0.0)

    @property
    def state(self) -> ContactState:
        """The record of the last step."""
        return self._last

    def step(self, pose: PadPose, dt: float) -> ContactState:
        """Advance the page to the pad pose ``pose`` after ``dt`` seconds."""
        if not (math.isfinite(dt) and dt >= 0.0):
            raise NonFiniteInputError(f"dt must be finite and >= 0, got {dt}")
        self._t += dt
        st = self._st
        if st.mode is Mode.FREE and self._touches(pose):  # first touch: the page at rest, flat
            st.mode, st.stuck, st.s_c, st.d, st.phi, st.t, st.xi = (
                Mode.SUPPORTED,
                True,
                pose.y,
                0.0,
                0.0,
                0.0,
                0.0,
            )
        self._y = pose.y
        rec = self._free() if st.mode is Mode.FREE else None
        if st.mode is Mode.SUPPORTED:
            rec = self._supported(pose)
        if st.mode is Mode.LIFTED:
            rec = self._lifted(pose)
        assert rec is not None  # every mode produced its record above
        st.y_prev, st.z_prev = pose.y, pose.z
        self._last = rec
        return rec

    def _touches(self, pose: PadPose) -> bool:
        a = self._ph.a
        inside = 0.5 * a < pose.y < self.book.length - 0.5 * a
        return inside and self.config.z_top - pose.z + abs(math.sin(pose.theta)) * 0.5 * a > 0.0

    def _free(self) -> ContactState:
        st = self._st
        st.mode, st.stuck, st.d, st.phi, st.n, st.t, st.rel = (Mode.FREE, True, 0.0, 0.0, 0.0, 0.0, 0.0)
        return self._record(0.0, 0.0, 0.0, (math.nan, self.config.z_top), 0.0, 0.0, 0.0)

    def _supported(self, pose: PadPose) -> ContactState:
        st, ph = self._st, self._ph
        res = page_support.step(ph, st, pose)
        if res is None:
            return self._free()
        st.phi, st.n, st.t = res.phi, res.n, res.t
        st.rel = pose.theta + res.phi
        if res.separated and page_lifted.enter(ph, st, pose, res.hump):
            st.mode = Mode.LIFTED
        point = (pose.y, res.surface)
        return self._record(res.n, res.t, res.v, point, res.hump.height, res.hump.force, -res.phi)

    def _lifted(self, pose: PadPose) -> ContactState:
        st, ph = self._st, self._ph
        res = page_lifted.step(ph, st, pose, self.config.land_tolerance)
        if res is None:
            return self._free()
        if res.landed:
            st.mode, st.d, st.xi = Mode.SUPPORTED, max(st.s_c - pose.y, 0.0), 0.0
            st.phi = min(max(-st.theta_t, -1.2), 1.2)
            return self._supported(pose)
        st.n, st.t = res.n, res.t
        st.rel = pose.theta - st.theta_t
        st.d = max(st.s_c - math.hypot(res.contact[0], res.contact[1] - ph.z_top), 0.0)
        height = max(res.contact[1] - ph.z_top, 0.0)
        return self._record(res.n, res.t, 0.0, res.contact, height, 0.0, st.theta_t)

    def _shape(self) -> PageShape:
        st, ph = self._st, self._ph
        if st.mode is Mode.LIFTED:
            # positional (y_pad, k, d, phi at their defaults 0.0), alpha, phi_t, s1, psi
            return PageShape(
                "lifted",
                ph.z_top,
                self.book.length,
                ph.a,
                st.s_c,
                0.0,
                0.0,
                0.0,
                0.0,
                st.alpha * (st.s_c / max(st.s1, 1e-9)) ** 2,
                st.phi_t,
                st.s1,
                st.theta_t,
            )
        if st.mode is Mode.SUPPORTED:
            k = ph.hump.state(st.d, st.s_c - 0.5 * ph.a, ph.b).k if st.d > 0.0 else 0.0
            return PageShape("supported", ph.z_top, self.book.length, ph.a, st.s_c, self._y, k, st.d, st.phi)
        return self._free_shape

    def _record(
        self,
        n: float,
        t: float,
        v: float,
        point: tuple[float, float],
        height: float,
        hump_force: float,
        psi: float,
    ) -> ContactState:
        st = self._st
        mode = st.mode
        contact = mode is not Mode.FREE and n > 0.0
        if contact:
            rel = st.rel
            pen = winkler.compression(n, math.sin(rel), self._ph.a, self._ph.kb_pad)
            mu, s_c = t / n, st.s_c
        else:
            rel = pen = 0.0
            mu = s_c = math.nan
        # Positional, in field order (t, contact, mode, stuck, separated, normal_force,
        # tangential_force, mu, penetration, relative_tilt, page_angle, contact_point,
        # contact_s, dragged_length, buckle_height, hump_force, support_reaction, shape).
        return ContactState(
            self._t,
            contact,
            _MODE_VALUE[mode],
            st.stuck,
            mode is Mode.LIFTED,
            n,
            t,
            mu,
            pen,
            rel,
            psi,
            point,
            s_c,
            st.d,
            height,
            hump_force,
            v,
            self._shape(),
        )


_MODE_VALUE = {m: m.value for m in Mode}  # ContactState.mode strings, without the enum's property
