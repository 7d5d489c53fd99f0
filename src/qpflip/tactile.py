"""XELA uSkin 4x4 tactile frames and the paper's features (eq. 1-2).

(Only the frame record is defined so far; features, tare and the p1..p16 mapping follow.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class TactileFrame:
    """One raw frame from the 4x4 three-axis pad.

    Attributes:
        t: Sensor timestamp [s].
        raw: (16, 3) raw counts (x, y, z) per taxel, in the XELA server's order: row-major
            from the top-left taxel as seen looking at the pad.
    """

    t: float
    raw: np.ndarray
