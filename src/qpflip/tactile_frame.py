"""One raw frame of the XELA uSkin 4x4 three-axis pad, as the real client and the simulated pad
produce it (paper eq. 1; the server's taxel order and the axes: control/tactile.py).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from qpflip.errors import NonFiniteInputError, ShapeError

N_TAXELS = 16
GRID = 4
REST_COUNT = 32768.0
"""Raw XELA reading of an unloaded taxel (16-bit mid-scale)."""


@dataclass(frozen=True, slots=True)
class TactileFrame:
    """One raw frame from the 4x4 three-axis pad.

    Attributes:
        t: Sensor timestamp [s].
        raw: (16, 3) raw counts (x, y, z) per taxel, in the XELA server's order: row-major
            from the top-left taxel as seen looking at the pad.

    Raises:
        ShapeError: ``raw`` is not (16, 3) numbers.
        NonFiniteInputError: ``t`` or a raw value is NaN or inf.
    """

    t: float
    raw: np.ndarray

    def __post_init__(self) -> None:
        try:
            raw = np.asarray(self.raw, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ShapeError(f"tactile raw values must be numbers, got {self.raw!r:.80}") from exc
        if raw.shape != (N_TAXELS, 3):
            raise ShapeError(
                f"tactile frame must be (16, 3) counts (x, y, z per taxel), got shape {raw.shape}; "
                "use TactileFrame.from_flat for the server's flat list of 48 values"
            )
        if not math.isfinite(self.t):
            raise NonFiniteInputError(f"tactile frame timestamp must be finite, got {self.t}")
        bad = ~np.isfinite(raw)
        if bad.any():
            taxels = sorted(set(np.nonzero(bad)[0].tolist()))
            raise NonFiniteInputError(
                f"tactile frame at t={self.t} has NaN/inf counts at server taxels {taxels}; "
                "drop the frame and check the XELA stream"
            )
        object.__setattr__(self, "raw", raw)

    @classmethod
    def trusted(cls, t: float, raw: np.ndarray) -> TactileFrame:
        """Wrap a (16, 3) float64 array of finite counts and a finite timestamp without
        re-checking them: for producers that guarantee both (the simulated pad, per cycle).
        Anything from outside (a server, a file, a user) goes through the checked constructor."""
        frame = object.__new__(cls)
        object.__setattr__(frame, "t", t)
        object.__setattr__(frame, "raw", raw)
        return frame

    @classmethod
    def from_flat(cls, t: float, values: Sequence[float] | np.ndarray) -> TactileFrame:
        """Build a frame from the server's flat list ``[x0, y0, z0, x1, ..., z15]`` (48 values)."""
        flat = np.asarray(values, dtype=float)
        if flat.shape != (3 * N_TAXELS,):
            raise ShapeError(f"expected 48 flat values (16 taxels x, y, z), got shape {flat.shape}")
        return cls(t, flat.reshape(N_TAXELS, 3))
