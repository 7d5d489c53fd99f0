"""XELA uSkin 4x4 tactile frames, tare, and the paper's features (eq. 1-2).

Layout (written once, here; tested in ``tests/test_tactile.py``). Looking at the pad, the XELA
server streams taxels row-major from the top-left one: ``server index k = 4*row + col``. The
paper's eq. (1) numbers them column-major: p1..p4 are the first (left) column top to bottom,
p5..p8 the second, p9..p12 the third, p13..p16 the fourth, so ``p_(4*col + row + 1)``.
The pressure image P_f of eq. (1) is therefore just the server vector reshaped to (4, 4).

Axes and signs. Each taxel reports (x, y, z) counts, about 32768 at rest.

- Normal force = tared z counts (pressing increases z). A taxel cannot pull, so negative tared
  normals (noise, skin stretch next to a pressed taxel) are clamped to 0 per taxel by default
  (``TactileConfig.clamp_negative_normal``); this biases the at-rest sum slightly upwards, which
  the contact threshold absorbs.
- Tangential force = tared counts of the XELA axis mounted along the finger's tangential axis
  y_F: by default the XELA y axis, taken as pointing along +y_F (``tangential_axis = 1``,
  ``tangential_sign = +1``); change both for another mounting.
- Left half = columns 0-1 (p1..p8), which lie at -y_F (docs/design.md sec. 2); right half = columns 2-3.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from qpflip.errors import ConfigError, NonFiniteInputError, SensorError, ShapeError
from qpflip.tactile_frame import GRID, N_TAXELS, REST_COUNT, TactileFrame

#: PAPER_TO_SERVER[i] = server index of the paper's taxel p_(i+1) (eq. 1). The map is a
#: transpose of the 4x4 grid, so it is its own inverse: it also gives SERVER_TO_PAPER.
PAPER_TO_SERVER: np.ndarray = np.array([GRID * (i % GRID) + i // GRID for i in range(N_TAXELS)])
PAPER_TO_SERVER.flags.writeable = False
#: Server indices of the left half (columns 0-1 = p1..p8) and right half (p9..p16).
LEFT: np.ndarray = PAPER_TO_SERVER[:8].copy()
RIGHT: np.ndarray = PAPER_TO_SERVER[8:].copy()


def to_paper_order(values: np.ndarray) -> np.ndarray:
    """Reorder per-taxel values from server order to the paper's p1..p16 order (eq. 1)."""
    return np.asarray(values)[PAPER_TO_SERVER]


def press_image(normals: np.ndarray) -> np.ndarray:
    """The pressure image P_f of eq. (1) as a (4, 4) array laid out as on the pad.

    ``normals`` are 16 per-taxel values in server order; entry [r, c] is p_(4c + r + 1).
    """
    return np.asarray(normals).reshape(GRID, GRID)


@dataclass(frozen=True, slots=True)
class TactileConfig:
    """Feature-extraction and tare settings. Forces are raw sensor counts (paper Table I).

    Attributes:
        contact_threshold: P_s below this [counts] means no contact (mu undefined).
        clamp_negative_normal: Clamp each tared normal at 0 before summing.
        tangential_axis: XELA axis (0 = x, 1 = y) mounted along y_F.
        tangential_sign: +1 if that axis points along +y_F, -1 if along -y_F.
        tare_min_samples: Fewest frames a tare accepts.
        tare_max_std: Largest per-channel standard deviation [counts] at rest.
        rest_tolerance: Largest |baseline - 32768| [counts]; None skips the check.
    """

    contact_threshold: float = 200.0
    clamp_negative_normal: bool = True
    tangential_axis: int = 1
    tangential_sign: float = 1.0
    tare_min_samples: int = 20
    tare_max_std: float = 100.0
    rest_tolerance: float | None = 10000.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.contact_threshold) and self.contact_threshold > 0):
            raise ConfigError(f"contact_threshold must be > 0 counts, got {self.contact_threshold}")
        if self.tangential_axis not in (0, 1):
            raise ConfigError(f"tangential_axis must be 0 (x) or 1 (y), got {self.tangential_axis}")
        if self.tangential_sign not in (1.0, -1.0):
            raise ConfigError(f"tangential_sign must be +1 or -1, got {self.tangential_sign}")
        if self.tare_min_samples < 1 or not self.tare_max_std > 0:
            raise ConfigError("tare_min_samples must be >= 1 and tare_max_std > 0")
        if self.rest_tolerance is not None and not self.rest_tolerance > 0:
            raise ConfigError(f"rest_tolerance must be > 0 or None, got {self.rest_tolerance}")


@dataclass(frozen=True, slots=True)
class Baseline:
    """At-rest offsets from :func:`tare`: mean and standard deviation per taxel and axis."""

    offset: np.ndarray
    noise: np.ndarray
    n_samples: int


def tare(
    frames: Sequence[TactileFrame],
    config: TactileConfig = TactileConfig(),
    dead: np.ndarray | None = None,
) -> Baseline:
    """Average N frames taken with the pad off the page and still (baseline of eq. 2 sums).

    Args:
        frames: At least ``config.tare_min_samples`` frames at rest.
        config: Tare limits.
        dead: Optional (16,) bool mask of dead taxels (server order), skipped by the checks.

    Raises:
        SensorError: too few frames, the pad moved or touched something (noise above
            ``tare_max_std``), or a reading far from 32768 (not at rest or not raw XELA counts).
    """
    if len(frames) < config.tare_min_samples:
        raise SensorError(
            f"tare needs at least {config.tare_min_samples} frames, got {len(frames)}; "
            "collect more frames with the pad at rest"
        )
    stack = np.stack([f.raw for f in frames])
    offset, noise = stack.mean(axis=0), stack.std(axis=0)
    live = np.ones(N_TAXELS, bool) if dead is None else ~_mask(dead)
    worst = float(noise[live].max(initial=0.0))
    if worst > config.tare_max_std:
        raise SensorError(
            f"tare noise {worst:.1f} counts exceeds tare_max_std={config.tare_max_std}; "
            "keep the pad off the page and still while taring"
        )
    if config.rest_tolerance is not None:
        dev = float(np.abs(offset[live] - REST_COUNT).max(initial=0.0))
        if dev > config.rest_tolerance:
            raise SensorError(
                f"tare baseline is {dev:.0f} counts from the rest value {REST_COUNT:.0f}; "
                "the pad is loaded or the stream is not raw XELA counts"
            )
    return Baseline(offset=offset, noise=noise, n_samples=len(frames))


def _mask(dead: np.ndarray) -> np.ndarray:
    """Validate a (16,) dead-taxel mask."""
    m = np.asarray(dead, dtype=bool)
    if m.shape != (N_TAXELS,):
        raise ShapeError(f"dead-taxel mask must be (16,) bool in server order, got {m.shape}")
    return m


@dataclass(frozen=True, slots=True)
class TactileFeatures:
    """The sums of eq. (2) and the friction ratio mu = T_s / P_s (sec. III-C), in counts.

    Attributes:
        t: Timestamp of the frame [s].
        p_l: P_s^L, normal sum over the left two columns (p1..p8).
        p_r: P_s^R, normal sum over the right two columns (p9..p16).
        p_s: P_s = P_L + P_R.
        p_dif: P_dif = P_L - P_R (eq. 3).
        t_s: T_s, tangential sum, signed along +y_F.
        mu: T_s / P_s when in contact, NaN otherwise.
        contact: P_s >= the contact threshold.
    """

    t: float
    p_l: float
    p_r: float
    p_s: float
    p_dif: float
    t_s: float
    mu: float
    contact: bool

    @classmethod
    def from_sums(
        cls, t: float, p_l: float, p_r: float, t_s: float, contact_threshold: float
    ) -> TactileFeatures:
        """Complete the record from the half sums (eq. 2); mu is NaN below the threshold."""
        p_s = p_l + p_r
        contact = p_s >= contact_threshold
        if cls is not TactileFeatures:  # a subclass: its own constructor
            return cls(t, p_l, p_r, p_s, p_l - p_r, t_s, t_s / p_s if contact else math.nan, contact)
        # The frozen dataclass's __init__ sets each field through object.__setattr__ (~2.5 us per
        # record, built every cycle); the slots' own setters write the same fields in half that.
        f = _new_object(cls)
        _set_t(f, t)
        _set_p_l(f, p_l)
        _set_p_r(f, p_r)
        _set_p_s(f, p_s)
        _set_p_dif(f, p_l - p_r)
        _set_t_s(f, t_s)
        _set_mu(f, t_s / p_s if contact else math.nan)
        _set_contact(f, contact)
        return f


_new_object = object.__new__
(_set_t, _set_p_l, _set_p_r, _set_p_s, _set_p_dif, _set_t_s, _set_mu, _set_contact) = (
    getattr(TactileFeatures, name).__set__ for name in TactileFeatures.__slots__
)


class TactileProcessor:
    """Turns raw frames into :class:`TactileFeatures` every cycle (eq. 1-2), in a few us.

    Dead taxels (optional mask) contribute 0 to every sum.
    """

    def __init__(
        self,
        baseline: Baseline,
        config: TactileConfig = TactileConfig(),
        dead: np.ndarray | None = None,
    ) -> None:
        offset = np.asarray(baseline.offset, dtype=float)
        if offset.shape != (N_TAXELS, 3):
            raise ShapeError(f"baseline offset must be (16, 3), got {offset.shape}")
        self.config = config
        self.dead = np.zeros(N_TAXELS, bool) if dead is None else _mask(dead).copy()
        live = (~self.dead).astype(float)
        halves = np.zeros((2, N_TAXELS))
        halves[0, LEFT] = live[LEFT]
        halves[1, RIGHT] = live[RIGHT]
        self._offset = offset.copy()
        self._halves = halves
        self._tangential = live * config.tangential_sign
        self._axis = config.tangential_axis
        self._clamp = config.clamp_negative_normal
        self._threshold = config.contact_threshold

    def tared(self, frame: TactileFrame) -> np.ndarray:
        """(16, 3) tared counts in server order (dead taxels not zeroed)."""
        return frame.raw - self._offset

    def features(self, frame: TactileFrame) -> TactileFeatures:
        """Eq. (2) sums, P_dif and mu for one frame.

        Raises:
            ShapeError: the frame's raw array is not (16, 3).
            NonFiniteInputError: a sum is not finite (a NaN/inf written into the frame).
        """
        raw = frame.raw
        if raw.shape != (N_TAXELS, 3):
            raise ShapeError(f"tactile frame must be (16, 3), got {raw.shape}")
        d = raw - self._offset
        normal = d[:, 2]
        if self._clamp:
            np.maximum(normal, 0.0, out=normal)
        # ndarray.dot: the same BLAS products as ``@`` (same values), less call overhead.
        p_l, p_r = self._halves.dot(normal).tolist()
        t_s = float(self._tangential.dot(d[:, self._axis]))
        if not (math.isfinite(p_l) and math.isfinite(p_r) and math.isfinite(t_s)):
            raise NonFiniteInputError(
                f"tactile sums are not finite at t={frame.t} (P_L={p_l}, P_R={p_r}, T_s={t_s}); "
                "a raw value was NaN/inf: drop the frame"
            )
        return TactileFeatures.from_sums(frame.t, p_l, p_r, t_s, self._threshold)
