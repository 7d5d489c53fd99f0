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

import numpy as np

from qpflip.errors import ConfigError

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
            raise ConfigError(
                f"{self.name}: page length/width must be 0.05..0.5 m, got {self.length}, {self.width}"
            )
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


def _book(
    n: int,
    cls: str,
    length: float,
    width: float,
    d: float,
    gsm: float,
    mu_f: tuple[float, float],
    mu_p: tuple[float, float],
    support: float,
    table: float,
) -> Book:
    return Book(f"book{n}", cls, length, width, d, gsm, mu_f[0], mu_f[1], mu_p[0], mu_p[1], support, table)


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


@dataclass(frozen=True, slots=True)
class BookRanges:
    """The physical ranges random books are drawn from (docs/page_model.md, "Random books").

    Attributes:
        length, width: Page size [m], uniform.
        bending_stiffness: D per unit width [N m], log-uniform.
        grammage: Areal mass [g/m^2], uniform.
        mu_finger_static: Pad rubber on paper, static, uniform.
        finger_kinetic_ratio: Kinetic / static of the pad on paper, uniform.
        mu_paper_static: Paper on paper, static, uniform.
        paper_kinetic_ratio: Kinetic / static of paper on paper, uniform.
        support_modulus: Winkler modulus of the page block [N/m^3], log-uniform.
        class_bounds: D below the first value is "low" stiffness, below the second "medium",
            else "high" [N m].
    """

    length: tuple[float, float] = (0.13, 0.30)
    width: tuple[float, float] = (0.12, 0.22)
    bending_stiffness: tuple[float, float] = (5e-5, 4e-4)
    grammage: tuple[float, float] = (40.0, 110.0)
    mu_finger_static: tuple[float, float] = (0.8, 1.2)
    finger_kinetic_ratio: tuple[float, float] = (0.90, 0.99)
    mu_paper_static: tuple[float, float] = (0.30, 0.50)
    paper_kinetic_ratio: tuple[float, float] = (0.70, 0.85)
    support_modulus: tuple[float, float] = (4e5, 3.5e6)
    class_bounds: tuple[float, float] = (1.2e-4, 2.2e-4)


def _log_uniform(rng: np.random.Generator, bounds: tuple[float, float]) -> float:
    lo, hi = bounds
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def _uniform(rng: np.random.Generator, bounds: tuple[float, float]) -> float:
    return float(rng.uniform(bounds[0], bounds[1]))


def random_book(rng: np.random.Generator, name: str = "random", ranges: BookRanges | None = None) -> Book:
    """One book drawn from the physical ranges (values rounded to 4 significant digits).

    The draws are made in a fixed order (length, width, D, grammage, the four friction
    coefficients, the support), so a generator seeded the same way gives the same book.

    Args:
        rng: The random generator (``numpy.random.default_rng(seed)``).
        name: The book's label.
        ranges: The ranges to draw from (default: :class:`BookRanges`).

    Returns:
        The book; its ``table_i`` is NaN (no paper value).

    Raises:
        ConfigError: The ranges give a book outside :class:`Book`'s physical checks (e.g. a
            finger kinetic coefficient not above the paper's static one).
    """
    r = ranges or BookRanges()
    length = _uniform(rng, r.length)
    width = _uniform(rng, r.width)
    d = _log_uniform(rng, r.bending_stiffness)
    gsm = _uniform(rng, r.grammage)
    mu_fs = _uniform(rng, r.mu_finger_static)
    mu_fk = mu_fs * _uniform(rng, r.finger_kinetic_ratio)
    mu_ps = _uniform(rng, r.mu_paper_static)
    mu_pk = mu_ps * _uniform(rng, r.paper_kinetic_ratio)
    support = _log_uniform(rng, r.support_modulus)
    low, medium = r.class_bounds
    cls = "low" if d < low else "medium" if d < medium else "high"

    def sig(x: float) -> float:
        return float(f"{x:.4g}")

    return Book(
        name,
        cls,
        sig(length),
        sig(width),
        sig(d),
        sig(gsm),
        sig(mu_fs),
        sig(mu_fk),
        sig(mu_ps),
        sig(mu_pk),
        sig(support),
    )


def random_books(n: int, seed: int, ranges: BookRanges | None = None) -> list[Book]:
    """``n`` books drawn from one generator seeded with ``seed``, named ``r{seed}-{i:03d}``.

    The first ``k`` books of ``random_books(n, s)`` are those of ``random_books(k, s)``.

    Raises:
        ConfigError: ``n`` or ``seed`` is negative.
    """
    if n < 0 or seed < 0:
        raise ConfigError(f"need n >= 0 and seed >= 0, got n={n}, seed={seed}")
    rng = np.random.default_rng(seed)
    return [random_book(rng, f"r{seed}-{i:03d}", ranges) for i in range(n)]
