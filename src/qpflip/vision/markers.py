"""Coloured markers on the page edge: detection and ordering (paper sec. IV, fig. 5).

The paper tracks markers ("data points 0-6") attached along the page edge and fits a Bezier
curve to them. Detection here: HSV colour threshold (several ranges, so red can wrap around
hue 0), morphological opening, external contours, contour moments for sub-pixel centroids,
rejection by area, circularity and area relative to the other markers. For speed the
threshold runs on a frame downscaled by ``downscale``; each blob found there is re-measured
in a small full-resolution window, so centroids keep full-resolution accuracy.

Ordering: nearest-neighbour chaining (each marker links to the nearest unvisited one), which
follows a curled page where sorting by x fails. The chain is grown from every marker and the
shortest is kept, then oriented so that the end nearer the spine end (an image side or an
image point) comes first; this stays right when the page leans back over the spine.
Too few (or too many) markers give ``ok=False`` with a reason, never a guessed shape.
"""

from __future__ import annotations

import math
import statistics
from dataclasses import dataclass, field

import cv2
import numpy as np

from qpflip.errors import ConfigError, SensorError, ShapeError

_SIDES = ("left", "right", "top", "bottom")
Blob = tuple[float, float, float, float]  # x, y [px], area [px^2], circularity


@dataclass(frozen=True, slots=True)
class HsvRange:
    """Inclusive OpenCV HSV box: H in [0, 179], S and V in [0, 255]."""

    lower: tuple[int, int, int]
    upper: tuple[int, int, int]


def red_ranges(hue_half_width: int = 10, s_min: int = 90, v_min: int = 40) -> tuple[HsvRange, ...]:
    """The two HSV boxes of red, which wraps around hue 0 (OpenCV hue 0..179)."""
    return (
        HsvRange((0, s_min, v_min), (hue_half_width, 255, 255)),
        HsvRange((180 - hue_half_width, s_min, v_min), (179, 255, 255)),
    )


@dataclass(frozen=True, slots=True)
class MarkerConfig:
    """Marker detection settings. Areas are contour (polygon) areas in full-resolution px^2.

    Attributes:
        hsv_ranges: Colour boxes; a pixel is a marker pixel if it is inside any of them.
        downscale: Integer factor of the coarse threshold pass (1 = full resolution). The
            coarse pass samples every ``downscale``-th pixel, so markers need a radius of at
            least ~``downscale`` px (the default camera's are 5.5 px).
        coarse_interpolation: cv2 interpolation of the coarse image (INTER_NEAREST: ~20 us;
            INTER_AREA averages noise but costs ~100-300 us).
        open_kernel_px: Odd size of the elliptic opening kernel that removes speckle from the
            threshold mask [coarse px]; 0 = none (speckle is rejected by area instead).
        min_area_px, max_area_px: Accepted blob area range.
        min_circularity: Lower bound of 4 pi area / perimeter^2 (1 for a disc).
        min_relative_area: Reject blobs smaller than this fraction of the median blob area:
            drops markers less than ~80 % visible (finger, frame border), whose centroids
            would be biased by more than ~0.6 px.
        expected_count: Markers on the page (the paper's 7); more detections -> ok=False.
        min_count: Fewest markers for a usable shape (>= degree + 1 of the fit).
        max_spacing_ratio: ok=False if the longest chain step exceeds this many times the
            median step (an ordering jump or a spurious blob far from the edge).
        spine_end: Where the spine end is: "left", "right", "top", "bottom", or an (x, y)
            image point (best: the spine's pixel, e.g. ``SyntheticCamera.spine_pixel()``);
            the end of the marker chain nearer to it becomes marker 0.
        roi_margin_px: Extra full-resolution pixels around each coarse blob when refining
            (on top of ``downscale``, which the coarse sampling may miss on each side).
    """

    hsv_ranges: tuple[HsvRange, ...] = field(default_factory=red_ranges)
    downscale: int = 4
    open_kernel_px: int = 0
    min_area_px: float = 20.0
    max_area_px: float = 2000.0
    min_circularity: float = 0.6
    min_relative_area: float = 0.8
    expected_count: int = 7
    min_count: int = 5
    max_spacing_ratio: float = 3.5
    spine_end: str | tuple[float, float] = "left"
    roi_margin_px: int = 4
    coarse_interpolation: int = cv2.INTER_NEAREST


@dataclass(frozen=True, slots=True)
class MarkerDetection:
    """Markers found in one frame, ordered from the spine end.

    Attributes:
        centroids: (N, 2) sub-pixel centroids (x, y) [px]; pixel centres at integers.
        areas: (N,) contour areas [px^2].
        circularities: (N,) 4 pi area / perimeter^2.
        count: N.
        ok: True if the set is usable for a shape fit (count and spacing checks passed).
        reason: "ok" or what failed, in words.
        spacing_ratio: Longest over median chain step (nan with fewer than 3 markers).
    """

    centroids: np.ndarray
    areas: np.ndarray
    circularities: np.ndarray
    count: int
    ok: bool
    reason: str
    spacing_ratio: float


def check_image(image: object) -> np.ndarray:
    """Validate a camera frame: a non-empty (H, W, 3) BGR uint8 array, else a clear error."""
    if image is None:
        raise SensorError("no camera frame (image is None); wait for the first frame")
    if not isinstance(image, np.ndarray):
        raise ShapeError(f"image must be a numpy array (H, W, 3) BGR uint8, got {type(image)!r}")
    if image.size == 0:
        raise SensorError(f"empty camera frame (shape {image.shape}); check the camera stream")
    if image.dtype != np.uint8:
        raise ShapeError(
            f"image dtype is {image.dtype}, expected uint8 (0..255); convert e.g. with "
            "np.clip(img * 255, 0, 255).astype(np.uint8) for [0, 1] floats"
        )
    if image.ndim == 2 or (image.ndim == 3 and image.shape[2] == 1):
        raise ShapeError(
            f"image is grey (shape {image.shape}); colour markers need a BGR (H, W, 3) frame "
            "-- configure the camera for colour"
        )
    if image.ndim != 3 or image.shape[2] != 3:
        raise ShapeError(
            f"image shape {image.shape} is not (H, W, 3) BGR; drop alpha with "
            "cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)"
        )
    if min(image.shape[:2]) < 8:
        raise ShapeError(f"image {image.shape[:2]} is too small to hold markers (>= 8x8 px)")
    return image


class MarkerDetector:
    """Detects and orders page-edge markers; kernels and colour bounds are built once."""

    def __init__(self, config: MarkerConfig | None = None):
        self.config = cfg = config or MarkerConfig()
        if not cfg.hsv_ranges:
            raise ConfigError("MarkerConfig.hsv_ranges is empty; give at least one HSV box")
        if cfg.downscale < 1 or cfg.min_count < 1 or cfg.expected_count < cfg.min_count:
            raise ConfigError("MarkerConfig needs downscale >= 1 and 1 <= min_count <= expected_count")
        if isinstance(cfg.spine_end, str) and cfg.spine_end not in _SIDES:
            raise ConfigError(f"MarkerConfig.spine_end must be one of {_SIDES} or an (x, y) point")
        self._bounds = [(np.array(r.lower, np.uint8), np.array(r.upper, np.uint8)) for r in cfg.hsv_ranges]
        k = cfg.open_kernel_px
        if k < 0 or (k > 0 and k % 2 == 0):
            raise ConfigError(f"MarkerConfig.open_kernel_px must be 0 or odd (centred), got {k}")
        self._kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)) if k > 0 else None

    def detect(self, image: np.ndarray) -> MarkerDetection:
        """Find, filter and order the markers in a BGR uint8 frame (paper sec. IV)."""
        img = check_image(image)
        cfg = self.config
        d = cfg.downscale
        if d == 1:
            return self._select_and_order(self._measure(self._mask(img, True)), img.shape[:2])
        h, w = img.shape[:2]
        small = cv2.resize(img, (max(w // d, 1), max(h // d, 1)), interpolation=cfg.coarse_interpolation)
        contours, _ = cv2.findContours(self._mask(small, True), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        blobs = []
        m = cfg.roi_margin_px + d  # sampling every d px may miss up to d - 1 px of a blob
        for c in contours:
            x, y, bw, bh = cv2.boundingRect(c)
            x0, y0 = max(x * d - m, 0), max(y * d - m, 0)
            x1, y1 = min((x + bw) * d + m, w), min((y + bh) * d + m, h)
            roi = self._mask(img[y0:y1, x0:x1], False)
            # a blob cut by an inner window edge belongs to a neighbouring window
            cut = (x0 > 0, y0 > 0, x1 < w, y1 < h)
            blobs += self._measure(roi, x0, y0, cut)
        return self._select_and_order(blobs, img.shape[:2])

    def _mask(self, bgr: np.ndarray, opening: bool) -> np.ndarray:
        hsv = cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV)
        mask = cv2.inRange(hsv, *self._bounds[0])
        for lo, hi in self._bounds[1:]:
            mask = cv2.bitwise_or(mask, cv2.inRange(hsv, lo, hi))
        if opening and self._kernel is not None:
            mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, self._kernel)
        return mask

    @staticmethod
    def _measure(
        mask: np.ndarray,
        x0: int = 0,
        y0: int = 0,
        cut: tuple[bool, bool, bool, bool] = (False, False, False, False),
    ) -> list[Blob]:
        """(x, y, area, circularity) of each external contour, in frame coordinates;
        contours touching a window edge flagged in ``cut`` (left, top, right, bottom) are
        skipped."""
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        h, w = mask.shape
        out = []
        for c in contours:
            bx, by, bw, bh = cv2.boundingRect(c)
            if (
                (cut[0] and bx == 0)
                or (cut[1] and by == 0)
                or (cut[2] and bx + bw == w)
                or (cut[3] and by + bh == h)
            ):
                continue
            mom = cv2.moments(c)
            area = mom["m00"]
            if area <= 0.0:
                continue
            perim = cv2.arcLength(c, True)
            circ = 4.0 * math.pi * area / (perim * perim) if perim > 0 else 0.0
            out.append((mom["m10"] / area + x0, mom["m01"] / area + y0, area, circ))
        return out

    def _select_and_order(self, blobs: list[Blob], shape: tuple[int, int]) -> MarkerDetection:
        cfg = self.config
        good = [
            b for b in blobs if cfg.min_area_px <= b[2] <= cfg.max_area_px and b[3] >= cfg.min_circularity
        ]
        if good:
            floor = cfg.min_relative_area * statistics.median(b[2] for b in good)
            good = _dedupe([b for b in good if b[2] >= floor])
            good = _chain_order(good, self._spine_point(shape))
        steps = [math.dist(p[:2], q[:2]) for p, q in zip(good, good[1:])]
        ratio = max(steps) / statistics.median(steps) if len(steps) >= 2 else math.nan
        n = len(good)
        if n < cfg.min_count:
            ok, reason = False, f"too few markers: found {n}, need at least {cfg.min_count}"
        elif n > cfg.expected_count:
            ok, reason = (
                False,
                (
                    f"too many markers: found {n} > expected {cfg.expected_count}; "
                    "tighten hsv_ranges or the area limits"
                ),
            )
        elif ratio > cfg.max_spacing_ratio:
            ok, reason = (
                False,
                (
                    f"irregular marker spacing: longest step {ratio:.1f}x the median "
                    f"(> {cfg.max_spacing_ratio}); the ordering is not trustworthy"
                ),
            )
        else:
            ok, reason = True, "ok"
        arr = np.array(good, float).reshape(-1, 4)
        return MarkerDetection(arr[:, :2], arr[:, 2], arr[:, 3], n, ok, reason, ratio)

    def _spine_point(self, shape: tuple[int, int]) -> tuple[float, float]:
        """Reference point for the spine end: the configured point, or far out on a side."""
        s, (h, w) = self.config.spine_end, shape
        if not isinstance(s, str):
            return float(s[0]), float(s[1])
        big = 1e6  # a point far beyond the side: "nearest" becomes "most extreme along it"
        return {
            "left": (-big, h / 2),
            "right": (w + big, h / 2),
            "top": (w / 2, -big),
            "bottom": (w / 2, h + big),
        }[s]


def _dedupe(blobs: list[Blob], min_dist_px: float = 2.0) -> list[Blob]:
    """Drop blobs whose centroid is within ``min_dist_px`` of a larger one."""
    kept: list[Blob] = []
    for b in sorted(blobs, key=lambda b: -b[2]):
        if all(math.dist(b[:2], k[:2]) >= min_dist_px for k in kept):
            kept.append(b)
    return kept


def _grow_chain(dist: list[list[float]], start: int) -> tuple[list[int], float]:
    """Nearest-neighbour chain from ``start`` through all points, and its length."""
    order, free, length = [start], set(range(len(dist))) - {start}, 0.0
    while free:
        row = dist[order[-1]]
        nxt = min(free, key=row.__getitem__)
        length += row[nxt]
        order.append(nxt)
        free.remove(nxt)
    return order, length


def _chain_order(blobs: list[Blob], spine_ref: tuple[float, float]) -> list[Blob]:
    """Nearest-neighbour chain through the blobs, spine end first.

    The chain grows from the blob nearest ``spine_ref``, then once more from the far end of
    that chain; the shorter of the two is kept and oriented so that its end nearer
    ``spine_ref`` comes first. Starting only at the blob nearest the spine fails when the
    page leans back over the spine (marker 1 is then further "left" than marker 0): that
    chain ends with a long jump back to marker 0, and the regrown one from marker 0 is
    shorter. Few blobs, so plain Python beats numpy here.
    """
    pts = [b[:2] for b in blobs]
    dist = [[math.dist(p, q) for q in pts] for p in pts]
    first = min(range(len(pts)), key=lambda i: math.dist(pts[i], spine_ref))
    order, length = _grow_chain(dist, first)
    other, other_length = _grow_chain(dist, order[-1])
    if other_length < length - 1e-9:
        order = other
    if math.dist(pts[order[-1]], spine_ref) < math.dist(pts[order[0]], spine_ref):
        order.reverse()
    return [blobs[i] for i in order]


def detect_markers(image: np.ndarray, config: MarkerConfig | None = None) -> MarkerDetection:
    """Convenience: ``MarkerDetector(config).detect(image)``."""
    return MarkerDetector(config).detect(image)
