"""Synthetic XELA uSkin 4x4 frames from the page model's contact (docs/page_model.md sec. 7).

The rubber layer is a tensionless Winkler foundation under a flat pad: the compression along
y_F is u(eta) = u_c + eta sin(relative tilt), uniform along x_F. Each taxel column carries the
force on its strip of the pad (``winkler.interval``); the strips' shares scale the model's normal
force N and tangential force T (local Coulomb: the shear follows the pressure). A positive
relative tilt unloads the left columns (-y_F), so P_dif = P_L - P_R measures misalignment.

Counts (what the XELA server streams, see ``qpflip.control.tactile``): about 32768 at rest per axis plus a
fixed per-taxel offset; z rises with the force the pad exerts on the object along +z_F, y with
the force along +y_F, x with the force along +x_F (none in this planar model); one gain
``counts_per_newton`` for every taxel and axis; Gaussian noise, rounding to integers, clipping
to 16 bits, and sample-and-hold at ``rate_hz`` (~100 Hz).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from qpflip.errors import ConfigError, NonFiniteInputError
from qpflip.sim.pad import PadGeometry
from qpflip.tactile_frame import REST_COUNT, TactileFrame

COUNTS_PER_NEWTON = 10000.0
"""Raw counts per newton of force summed over the pad (0.1 mN per count); Table I's 2180 /
5200 / 9500 counts are then 0.22 / 0.52 / 0.95 N (see docs/page_model.md sec. 6 for why)."""

NOISE_BLOCK = 32
"""Samples of sensor noise drawn from the generator at once (0.32 s at 100 Hz). A block costs
~20 us; 256 samples at once cost ~175 us in one control cycle, a third of an episode's slowest
1 % of cycles (docs/benchmarks.md, "The slowest cycles of an episode"). The values do not depend
on it (one stream, split differently)."""


@dataclass(frozen=True, slots=True)
class TaxelConfig:
    """Counts, noise and timing of the synthetic sensor.

    Attributes:
        counts_per_newton: Gain for every taxel and axis [counts/N].
        rest: Nominal raw value of an unloaded axis [counts].
        offset_sigma: Spread of the fixed per-taxel, per-axis offsets around ``rest`` [counts].
        noise_sigma: Standard deviation of the white noise per sample and axis [counts].
        rate_hz: Sample rate; frames are held between samples [Hz].
    """

    counts_per_newton: float = COUNTS_PER_NEWTON
    rest: float = REST_COUNT
    offset_sigma: float = 40.0
    noise_sigma: float = 3.0
    rate_hz: float = 100.0

    def __post_init__(self) -> None:
        ok = (
            self.counts_per_newton > 0
            and self.rate_hz > 0
            and self.noise_sigma >= 0
            and self.offset_sigma >= 0
            and 0 < self.rest < 65535
        )
        if not ok:
            raise ConfigError(f"bad taxel config: {self}")


class TaxelModel:
    """Turns :class:`~qpflip.sim.page.ContactState` records into held (16, 3) raw frames.

    Args:
        pad: The pad geometry (the same one the page model uses).
        config: Gains, noise, rate.
        rng: Source of the offsets and noise (seeded by the caller; no global state). The
            model's own: the noise is drawn ahead in blocks of ``NOISE_BLOCK`` samples, which
            gives exactly the per-sample values of one ``normal(0, sigma, (16, 3))`` draw per
            sample (the same stream), but moves the generator's state ahead of the samples used.
    """

    def __init__(
        self, pad: PadGeometry, config: TaxelConfig | None = None, rng: np.random.Generator | None = None
    ) -> None:
        if pad.n != 4:
            raise ConfigError(f"the XELA frame layout needs a 4x4 pad, got n={pad.n}")
        self.pad = pad
        self.config = config or TaxelConfig()
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self._edges = pad.column_edges().tolist()
        self.offsets = self.config.rest + self.rng.normal(0.0, self.config.offset_sigma, (16, 3))
        self._noise = np.empty((0, 16, 3))  # noise drawn ahead; kept across reset() (one stream)
        self._noise_next = 0
        self._noise_lo = self._noise_hi = 0.0  # extremes of the current noise block
        self._offsets_lo, self._offsets_hi = float(self.offsets.min()), float(self.offsets.max())
        # The force counts per taxel as four identical rows of (x, y, z) x 4 columns (server
        # index 4*row + col; x stays 0, and offset + 0.0 is the offset).
        self._counts = np.zeros((16, 3))
        self._count_rows = self._counts.reshape(4, 12)
        self.reset()

    def reset(self) -> None:
        """Forget the held frame; the next :meth:`read` samples."""
        self._next = -math.inf
        self._held = np.rint(self.offsets).clip(0, 65535)
        self._held.flags.writeable = False
        self._held_finite = bool(np.isfinite(self._held).all())
        self.sample_time = math.nan
        self._frame: TactileFrame | None = None  # the held sample's frame, built once per sample

    def forces(
        self, normal: float, tangential: float, penetration: float, relative_tilt: float
    ) -> np.ndarray:
        """Noise-free (16, 3) per-taxel forces (x, y, z) [N] in F, in server order."""
        out = np.zeros((16, 3))
        if normal > 0.0:
            per_taxel = np.array(self.column_shares(penetration, relative_tilt) * 4) * 0.25
            out[:, 1] = tangential * per_taxel  # index 4*row + col; every row alike
            out[:, 2] = normal * per_taxel
        return out

    def column_shares(self, penetration: float, relative_tilt: float) -> list[float]:
        """Fractions of the pad force on columns 0..3 (0 = leftmost, at -y_F)."""
        s, kb, e = math.sin(relative_tilt), self.pad.kb, self._edges
        # winkler.interval for the four columns, inlined (the same operations in the same order;
        # its max / min written as the comparisons they make: first argument kept on ties and NaN).
        loads = [0.0, 0.0, 0.0, 0.0]
        u_c = penetration
        if abs(s) < 1e-15:
            c = 0.0 if u_c < 0.0 else u_c  # max(u_c, 0.0)
            for j in range(4):
                loads[j] = kb * (e[j + 1] - e[j]) * c
        else:
            z0 = -u_c / s
            two_s = 2.0 * s
            for j in range(4):
                lo, hi = e[j], e[j + 1]
                if s > 0.0:
                    lo = z0 if z0 > lo else lo  # max(lo, z0)
                else:
                    hi = z0 if z0 < hi else hi  # min(hi, z0)
                if hi <= lo:
                    continue
                loads[j] = kb * ((u_c + s * hi) ** 2 - (u_c + s * lo) ** 2) / two_s
        total = loads[0] + loads[1] + loads[2] + loads[3]
        if total <= 0.0:
            return [0.25, 0.25, 0.25, 0.25]
        return [x / total for x in loads]

    def sample(self, contact) -> np.ndarray:
        """A fresh (16, 3) raw frame for a contact record (offsets + gain x forces + noise)."""
        return self._sample(contact, np.empty((16, 3)))[0]

    def _sample(self, contact, raw: np.ndarray) -> tuple[np.ndarray, bool]:
        """:meth:`sample` written into ``raw`` (16, 3), and whether the frame is finite (known
        from the forces, no scan).

        The same floating-point operations as ``offsets + counts_per_newton * forces(...)``
        (every row alike, the x axis unloaded), then ``+ noise``, without the (16, 3) force
        temporaries. The 16-bit clip is skipped when bounds on the offsets, the force counts and
        the noise block show (with a one-count margin) that no value can leave [0, 65535].
        """
        n, t = contact.normal_force, contact.tangential_force
        if not (math.isfinite(n) and math.isfinite(t)):
            raise NonFiniteInputError(f"contact forces must be finite, got N={n}, T={t}")
        cfg = self.config
        noise = self._next_noise(cfg.noise_sigma) if cfg.noise_sigma > 0.0 else None
        finite = True
        peak = 0.0  # largest |force count| added to an axis
        if contact.contact and n > 0.0:
            s0, s1, s2, s3 = self.column_shares(contact.penetration, contact.relative_tilt)
            # Finite shares and forces give finite (or overflowing, then clipped) counts; a NaN
            # share (NaN penetration or tilt) would make a NaN frame, rejected by TactileFrame.
            finite = math.isfinite(s0 + s1 + s2 + s3)
            gain = cfg.counts_per_newton
            row = [
                0.0,
                gain * (t * (s0 * 0.25)),
                gain * (n * (s0 * 0.25)),
                0.0,
                gain * (t * (s1 * 0.25)),
                gain * (n * (s1 * 0.25)),
                0.0,
                gain * (t * (s2 * 0.25)),
                gain * (n * (s2 * 0.25)),
                0.0,
                gain * (t * (s3 * 0.25)),
                gain * (n * (s3 * 0.25)),
            ]
            peak = max(max(row), -min(row))
            self._count_rows[:] = row  # every row of taxels alike
            np.add(self.offsets, self._counts, out=raw)
            if noise is not None:
                raw += noise
        elif noise is not None:
            np.add(self.offsets, noise, out=raw)
        else:
            np.copyto(raw, self.offsets)
        np.rint(raw, out=raw)
        lo = self._offsets_lo - peak + (self._noise_lo if noise is not None else 0.0)
        hi = self._offsets_hi + peak + (self._noise_hi if noise is not None else 0.0)
        if not (lo >= 1.0 and hi <= 65534.0):  # (NaN bounds: clip)
            np.maximum(raw, 0.0, out=raw)  # clip to 16 bits (NaN stays NaN, as with np.clip)
            np.minimum(raw, 65535.0, out=raw)
        return raw, finite

    def _next_noise(self, sigma: float) -> np.ndarray:
        """The next sample's (16, 3) noise: the values ``rng.normal(0, sigma, (16, 3))`` would
        give now, served from a block drawn ahead (the Generator's normal stream does not
        depend on how the draws are split)."""
        i = self._noise_next
        if i >= len(self._noise):
            self._noise, i = self.rng.normal(0.0, sigma, (NOISE_BLOCK, 16, 3)), 0
            self._noise_lo, self._noise_hi = float(self._noise.min()), float(self._noise.max())
        self._noise_next = i + 1
        return self._noise[i]

    def read(self, t: float, contact) -> np.ndarray:
        """The frame the sensor shows at time ``t``: resampled every 1 / rate_hz, else held."""
        if t >= self._next:
            self._resample(t, contact)
        return self._held.copy()

    def _resample(self, t: float, contact) -> None:
        # Each sample gets its own (read-only) array: the held frame's array is shared by the
        # TactileFrame :meth:`frame` hands out until the next sample, never rewritten.
        raw, self._held_finite = self._sample(contact, np.empty((16, 3)))
        raw.flags.writeable = False
        self._held = raw
        self._frame = None
        self.sample_time = t
        period = 1.0 / self.config.rate_hz
        self._next = (t if self._next == -math.inf else self._next) + period
        if self._next <= t:  # a long gap: restart the sample clock
            self._next = t + period

    def frame(self, t: float, contact) -> TactileFrame:
        """The frame :meth:`read` shows, as a :class:`~qpflip.control.tactile.TactileFrame`
        stamped with its sample time. Between samples the same (immutable) frame object is
        returned again; its ``raw`` array is read-only.

        Raises:
            NonFiniteInputError: the frame or its time is not finite (checked constructor).
        """
        if t >= self._next:
            self._resample(t, contact)
        frame = self._frame
        if frame is None:
            if self._held_finite and math.isfinite(self.sample_time):
                frame = TactileFrame.trusted(self.sample_time, self._held)  # (16, 3) finite counts
            else:
                frame = TactileFrame(self.sample_time, self._held)
            self._frame = frame
        return frame
