"""The seven books of the paper's Table I as physical page parameters (docs/page_model.md sec. 6).

A :class:`Book` is what the page model needs to know about a book: the page's size, its
bending stiffness per unit width D (EI of the page = D * width), its weight, the four Coulomb
coefficients, and the stiffness of the page block the page lies on. Nothing here is a critical
force: the model derives it (``critical_force``); the presets were chosen, within the physical
ranges, so that the derived value lands on the paper's Table I at the nominal press point.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import ConfigError

G = 9.81
"""Gravity [m/s^2]."""

#: Physical range of D per unit width [N m] over book papers (thin bible ~1e-5 .. coated ~2e-3).
D_RANGE = (1e-5, 2e-3)

NOMINAL_PRESS_Y = 0.07
"""Pad-centre distance from the spine [m] at which a paper-style episode presses and rubs;
Table I is reproduced there (the critical force falls as 1 / (y - a/2)^2 farther out)."""


@dataclass(frozen=True, slots=True)
class Book:
    """Page parameters of one book (SI units).

    Attributes:
        name: Label. stiffness_class: "low", "medium" or "high" (Table I).
        length: Page length from the spine to the free edge, along y_W [m].
        width: Page width along the spine, x_W [m].
        bending_stiffness: D, bending stiffness per unit width [N m] (EI / width).
        grammage: Areal mass [g/m^2].
        mu_finger_static, mu_finger_kinetic: Coulomb coefficients of the pad rubber on paper.
        mu_paper_static, mu_paper_kinetic: Coulomb coefficients of paper on paper.
        support_modulus: Winkler modulus of the page block under the page [N/m^3]
            (pressure per unit sinking; an open book's block is springy).
        table_i: The paper's critical press force for this book [raw counts] (reference only).
    """

    name: str
    stiffness_class: str
    length: float
    width: float
    bending_stiffness: float
    grammage: float
    mu_finger_static: float
    mu_finger_kinetic: float
    mu_paper_static: float
    mu_paper_kinetic: float
    support_modulus: float
    table_i: float = math.nan

    def __post_init__(self) -> None:
        lo, hi = D_RANGE
        if not lo <= self.bending_stiffness <= hi:
            raise ConfigError(
                f"{self.name}: bending stiffness per width D={self.bending_stiffness:g} N m is "
                f"outside the physical range of paper [{lo:g}, {hi:g}]"
            )
        if not (0.05 <= self.length <= 0.5 and 0.05 <= self.width <= 0.5):
            raise ConfigError(f"{self.name}: page length/width must be 0.05..0.5 m, got "
                              f"{self.length}, {self.width}")
        if not 20.0 <= self.grammage <= 400.0:
            raise ConfigError(f"{self.name}: grammage must be 20..400 g/m^2, got {self.grammage}")
        if not 0.0 < self.mu_finger_kinetic <= self.mu_finger_static:
            raise ConfigError(f"{self.name}: need 0 < finger kinetic <= static friction")
        if not 0.0 < self.mu_paper_kinetic <= self.mu_paper_static:
            raise ConfigError(f"{self.name}: need 0 < paper kinetic <= static friction")
        if not self.mu_finger_kinetic > self.mu_paper_static:
            raise ConfigError(
                f"{self.name}: the rubber must grip paper better than paper grips paper "
                f"(finger kinetic {self.mu_finger_kinetic} <= paper static {self.mu_paper_static})"
            )
        if not self.support_modulus > 0.0:
            raise ConfigError(f"{self.name}: support_modulus must be > 0")
        if self.stiffness_class not in ("low", "medium", "high"):
            raise ConfigError(f"{self.name}: stiffness_class must be low, medium or high")

    @property
    def flexural_rigidity(self) -> float:
        """EI of the whole page, D * width [N m^2]."""
        return self.bending_stiffness * self.width

    @property
    def weight_per_length(self) -> float:
        """Weight of the page per unit length along y, grammage * g * width [N/m]."""
        return self.grammage * 1e-3 * G * self.width


def _book(n: int, cls: str, length: float, width: float, d: float, gsm: float,
          mu_f: tuple[float, float], mu_p: tuple[float, float], support: float,
          table: float) -> Book:
    return Book(f"book{n}", cls, length, width, d, gsm, mu_f[0], mu_f[1], mu_p[0], mu_p[1],
                support, table)


# Rubber on uncoated paper ~1.0 static / 0.97 kinetic; paper on paper 0.42 / 0.32
# (TAPPI T 815 inclined-plane values for uncoated paper are 0.3-0.6).
_RUB = (1.0, 0.97)
_PAPER = (0.42, 0.32)

#: The seven books of Table I: 1-2 thin book paper, 3-4 80 g/m^2 copy-like, 5-7 heavy paper.
BOOKS: dict[int, Book] = {
    1: _book(1, "low", 0.16, 0.15, 7.7e-5, 50.0, _RUB, _PAPER, 6.0e5, 2180.0),
    2: _book(2, "low", 0.16, 0.15, 7.6e-5, 45.0, _RUB, _PAPER, 6.0e5, 2160.0),
    3: _book(3, "medium", 0.21, 0.15, 1.84e-4, 70.0, _RUB, _PAPER, 1.5e6, 5200.0),
    4: _book(4, "medium", 0.21, 0.15, 1.92e-4, 70.0, _RUB, _PAPER, 1.5e6, 5440.0),
    5: _book(5, "high", 0.24, 0.17, 2.57e-4, 80.0, _RUB, _PAPER, 2.3e6, 8240.0),
    6: _book(6, "high", 0.24, 0.17, 2.55e-4, 80.0, _RUB, _PAPER, 2.3e6, 8200.0),
    7: _book(7, "high", 0.28, 0.19, 2.63e-4, 85.0, _RUB, _PAPER, 2.7e6, 9500.0),
}


def get_book(n: int | str) -> Book:
    """The preset book ``n`` (1..7, or "book3").

    Raises:
        ConfigError: ``n`` is not one of the seven books of Table I.
    """
    key = n
    if isinstance(n, str):
        digits = n.lower().removeprefix("book").strip()
        key = int(digits) if digits.isdigit() else n
    if key not in BOOKS:
        raise ConfigError(f"unknown book {n!r}; the presets are {sorted(BOOKS)} (paper Table I)")
    return BOOKS[key]
