"""A frame number written into a corner of an image, readable after JPEG: the rig rehearsal's
way to match a frame the stand-in sent with the frame the controller used (docs/hardware.md,
"Image age through the rehearsal").

OpenCV's FFmpeg MJPEG reader gives the client nothing of the HTTP part headers, so the camera
stand-in (:mod:`qpflip.testing.rig`) writes its frame number into the pixels: 24 black or white
8x8 blocks, aligned to the JPEG grid, in two rows of 12 in the bottom-left corner (96 x 16 px):
16 bits of the number, then 8 check bits (the complement of its low byte). Grey blocks have no
saturation, so no marker colour range (:mod:`qpflip.vision.markers`) can take them for a marker;
in the stand-in's camera that corner shows the table, never the page. A real camera's corner
(uniform, or any picture) fails the check: :func:`read_stamp` returns None.
"""

from __future__ import annotations

import numpy as np

BLOCK = 8
"""Side of one bit's block [px] (the JPEG block, so quality 90 keeps it black or white)."""
COLUMNS, ROWS = 12, 2
BITS = 16
MODULUS = 1 << BITS
"""Stamps are frame numbers modulo this."""


def stamp_region(shape: tuple[int, ...]) -> tuple[int, int, int, int]:
    """(x, y, width, height) of the stamp in an image of ``shape`` (H, W[, C]): bottom-left,
    with its top on the JPEG block grid."""
    h = int(shape[0])
    y = (h - ROWS * BLOCK) // BLOCK * BLOCK
    return 0, y, COLUMNS * BLOCK, ROWS * BLOCK


def _bits(value: int) -> list[int]:
    n = value % MODULUS
    check = ~n & 0xFF
    word = n | (check << BITS)
    return [(word >> i) & 1 for i in range(COLUMNS * ROWS)]


def write_stamp(image: np.ndarray, value: int) -> None:
    """Write ``value % MODULUS`` into ``image`` (H, W, 3 or H, W, uint8) in place.

    Raises:
        ValueError: the image is smaller than the stamp (96 x 16 px).
    """
    x0, y0, w, h = stamp_region(image.shape)
    if image.shape[0] < h or image.shape[1] < w or y0 < 0:
        raise ValueError(f"image {image.shape[:2]} is smaller than the stamp ({h} x {w} px)")
    for i, bit in enumerate(_bits(value)):
        r, c = divmod(i, COLUMNS)
        y, x = y0 + r * BLOCK, x0 + c * BLOCK
        image[y : y + BLOCK, x : x + BLOCK] = 255 if bit else 0


def read_stamp(image: np.ndarray) -> int | None:
    """The stamp in ``image`` (after JPEG, decoding, BGR conversion), or None when the corner
    holds no valid stamp (wrong check bits, blocks neither dark nor bright, image too small)."""
    x0, y0, w, h = stamp_region(image.shape)
    if image.shape[0] < h or image.shape[1] < w or y0 < 0:
        return None
    word = 0
    m = BLOCK // 4
    for i in range(COLUMNS * ROWS):
        r, c = divmod(i, COLUMNS)
        y, x = y0 + r * BLOCK + m, x0 + c * BLOCK + m
        level = float(np.mean(image[y : y + BLOCK - 2 * m, x : x + BLOCK - 2 * m]))
        if 64.0 < level < 192.0:
            return None  # a grey block: not a stamp
        if level >= 192.0:
            word |= 1 << i
    n = word & (MODULUS - 1)
    if (word >> BITS) & 0xFF != ~n & 0xFF:
        return None
    return n
