"""Types of the compiled ``qpflip.sim._render`` (src/qpflip/sim/_render.c)."""

from collections.abc import Sequence

import numpy as np

def composite_discs(
    image: np.ndarray,
    x0: Sequence[int],
    y0: Sequence[int],
    size: int,
    u: Sequence[float],
    v: Sequence[float],
    radii: Sequence[float],
    colour: Sequence[float],
    /,
) -> None:
    """Blend anti-aliased discs into a (height, width, 3) uint8 frame in place."""
