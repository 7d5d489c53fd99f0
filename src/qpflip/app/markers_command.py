"""``qpflip markers SOURCE``: the rig's calibration helper for the page-edge markers (docs/vision.md).

From an image file or one frame of a camera (any ``--camera`` spec) it detects the markers, fits
the Bezier curve, writes the overlay PNG (markers numbered from the spine, the curve, the control
polygon, Theta and X_c; rejected candidates outlined in red with why) and prints what it found,
with hints when markers were missed: the colour range, the size limits, the circularity.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from qpflip.app.vision_options import add_vision_arguments, mask_outside, vision_settings
from qpflip.errors import CameraOpenError, ConfigError
from qpflip.vision.debug import draw_shape_debug
from qpflip.vision.markers import MarkerConfig, check_image
from qpflip.vision.shape_features import ShapeEstimator, ShapeFeatures

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".ppm", ".webp")


@dataclass(frozen=True, slots=True)
class Candidate:
    """One blob of the colour mask, and whether the detector's size/shape limits keep it."""

    x: float
    y: float
    area: float
    circularity: float
    rejected: str | None  # None: kept by the size and shape limits


def candidates(image: np.ndarray, cfg: MarkerConfig) -> tuple[list[Candidate], int]:
    """Every blob of the colour mask at full resolution, with the limit that rejects it, and the
    number of mask pixels."""
    hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV)
    mask: np.ndarray = np.zeros(image.shape[:2], np.uint8)
    for r in cfg.hsv_ranges:
        mask = cv2.bitwise_or(
            mask, cv2.inRange(hsv, np.array(r.lower, np.uint8), np.array(r.upper, np.uint8))
        )
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    out = []
    for c in contours:
        m = cv2.moments(c)
        area = m["m00"]
        if area <= 0.5:  # single pixels: noise, not worth listing
            continue
        perim = cv2.arcLength(c, True)
        circ = 4 * math.pi * area / perim**2 if perim > 0 else 0.0
        why = None
        if area < cfg.min_area_px:
            why = f"area {area:.0f} < min {cfg.min_area_px:g}"
        elif area > cfg.max_area_px:
            why = f"area {area:.0f} > max {cfg.max_area_px:g}"
        elif circ < cfg.min_circularity:
            why = f"circularity {circ:.2f} < min {cfg.min_circularity:g}"
        out.append(Candidate(m["m10"] / area, m["m01"] / area, area, circ, why))
    return out, int(np.count_nonzero(mask))


def hints(
    image: np.ndarray, cfg: MarkerConfig, found: int, cands: list[Candidate], mask_px: int
) -> list[str]:
    """What to change when fewer (or more) markers than expected were found."""
    out: list[str] = []
    expected = cfg.expected_count
    if found == expected:
        return out
    if mask_px == 0:
        hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV)
        sat = hsv[..., 1] >= 90
        if np.count_nonzero(sat) > 20:
            hue = int(np.median(hsv[..., 0][sat]))
            lo, hi = max(hue - 10, 0), min(hue + 10, 179)
            out.append(
                f"colour: no pixel is inside the HSV range(s); the saturated pixels have hue ~{hue}: "
                f"try --hsv {lo},90,40:{hi},255,255"
            )
        else:
            out.append(
                "colour: no pixel is inside the HSV range(s) and almost none is saturated: markers too "
                "pale or the image too dark/over-exposed; lower the S/V floors (e.g. "
                "--hsv 0,50,30:10,255,255 --hsv 170,50,30:179,255,255) or fix the lighting"
            )
        return out
    small = [c for c in cands if c.rejected and c.rejected.startswith("area") and c.area < cfg.min_area_px]
    if len(small) > 5 * expected:
        share = mask_px / image.shape[0] / image.shape[1]
        out.append(
            f"colour: {len(small)} small blobs ({100 * share:.1f} % of the image) are inside the HSV range: "
            "the background or the lighting has the marker colour; raise the S/V floors (e.g. "
            "--hsv 0,150,80:10,255,255 --hsv 170,150,80:179,255,255) or set --roi around the page edge"
        )
        small = []
    large = [c for c in cands if c.rejected and c.rejected.startswith("area") and c.area > cfg.max_area_px]
    round_ = [c for c in cands if c.rejected and c.rejected.startswith("circularity")]
    if small and found < expected:
        biggest = max(c.area for c in small)
        out.append(
            f"size: {len(small)} blob(s) smaller than --min-area {cfg.min_area_px:g} px^2 (largest "
            f"{biggest:.0f}); if these are markers, lower --min-area to ~{0.7 * biggest:.0f}"
        )
        r_px = math.sqrt(biggest / math.pi)
        if r_px < cfg.downscale:
            out.append(
                f"size: markers of radius ~{r_px:.1f} px are below the coarse pass's {cfg.downscale} px "
                "sampling; use larger markers or move the camera closer (or downscale = 1 in the file)"
            )
    if large and found < expected:
        out.append(
            f"size: {len(large)} blob(s) larger than --max-area {cfg.max_area_px:g} px^2 (up to "
            f"{max(c.area for c in large):.0f}): markers merged with something of their colour, or "
            "closer than expected; raise --max-area or narrow --hsv"
        )
    if round_ and found < expected:
        out.append(
            f"circularity: {len(round_)} blob(s) below --min-circularity {cfg.min_circularity:g} (as low as "
            f"{min(c.circularity for c in round_):.2f}): partly hidden, blurred or touching; lower it, "
            "or check focus and occlusions"
        )
    kept = [c for c in cands if c.rejected is None]
    if found < len(kept):
        out.append(
            f"relative size: {len(kept) - found} blob(s) passed the limits but are smaller than "
            f"{cfg.min_relative_area:g} x the median marker (partly hidden markers are dropped on purpose)"
        )
    if found < expected and not out:
        out.append(
            f"only {found} of {expected} markers in the colour range: a marker may be hidden (finger, "
            "frame border) or off the colour; widen --hsv (lower S/V floors) and look at the overlay"
        )
    if found > expected:
        out.append(
            f"{found} blobs pass but {expected} are expected: something else has the marker colour; "
            "narrow --hsv, raise --min-area, or set --roi to the page edge"
        )
    return out


def _load(source: str, first_frame_timeout: float) -> tuple[np.ndarray, str]:
    path = Path(source)
    if path.suffix.lower() in IMAGE_SUFFIXES:
        if not path.is_file():
            raise ConfigError(f"image {source} does not exist")
        image = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if image is None:
            raise ConfigError(f"cannot read image {source} (not an image OpenCV reads)")
        return image, f"image {source}"
    from qpflip.backends.camera.spec import camera_from_spec

    cam = camera_from_spec(source, first_frame_timeout=first_frame_timeout)
    with cam:
        frame = cam.latest_frame()
    if frame is None:
        raise CameraOpenError(f"camera {source} delivered no frame")
    return frame.image, f"camera {source} (frame {frame.seq})"


def draw_candidates(overlay: np.ndarray, cands: list[Candidate]) -> np.ndarray:
    """Outline the rejected blobs in red and write why next to them."""
    shown = sorted((c for c in cands if c.rejected is not None), key=lambda c: -c.area)[:40]
    for c in shown:  # the largest rejected blobs only: a background in the colour range has thousands
        r = max(int(math.sqrt(c.area / math.pi)) + 3, 4)
        cv2.circle(overlay, (round(c.x), round(c.y)), r, (0, 0, 255), 1, cv2.LINE_AA)
        cv2.putText(
            overlay,
            str(c.rejected),
            (round(c.x) + r + 2, round(c.y)),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.35,
            (0, 0, 255),
            1,
        )
    return overlay


def _cmd_markers(args: argparse.Namespace) -> int:
    settings = vision_settings(args)
    image, what = _load(args.source, args.timeout)
    image = check_image(image)
    cfg = settings.vision.markers
    view = mask_outside(image, settings.roi)
    estimator = ShapeEstimator(settings.vision)
    detection, features = estimator.measure(view)
    cands, mask_px = candidates(view, cfg)
    overlay = draw_candidates(draw_shape_debug(image, detection, features), cands)
    if settings.roi is not None:
        x, y, w, h = settings.roi
        cv2.rectangle(overlay, (x, y), (x + w - 1, y + h - 1), (255, 200, 0), 1)
    out = args.out or Path(f"{Path(args.source).stem if Path(args.source).suffix else 'camera'}_markers.png")
    out.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(out), overlay):
        raise ConfigError(f"cannot write the overlay to {out}")
    h, w = image.shape[:2]
    print(f"{what}: {w}x{h}; spine end {cfg.spine_end}")
    print(
        f"markers: {detection.count} of {cfg.expected_count} expected "
        f"({'ok' if detection.ok else detection.reason})"
    )
    for i, (xy, area, circ) in enumerate(zip(detection.centroids, detection.areas, detection.circularities)):
        print(f"  {i}: x={xy[0]:7.1f} y={xy[1]:7.1f} px  area {area:6.0f} px^2  circularity {circ:.2f}")
    _print_shape(features)
    for hint in hints(view, cfg, detection.count, cands, mask_px):
        print(f"hint: {hint}")
    print(f"overlay: {out}")
    return 0 if features.ok else 1


def _print_shape(f: ShapeFeatures) -> None:
    if f.ok:
        print(
            f"shape: Theta = {f.theta_deg:.2f} deg, X_c = {f.x_c_px:.1f} px "
            f"(fit residual {f.residual_rms_px:.2f} px)"
        )
    else:
        print(f"shape: none ({f.reason})")


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register ``markers``."""
    p = sub.add_parser(
        "markers",
        help="find the page-edge markers in an image or a camera frame; write the overlay PNG",
        description="Calibration helper: detect the markers (colour, size, circularity), order them from "
        "the spine, fit the Bezier curve, print Theta and X_c (eq. 7) and hints for missed markers, and "
        "write the overlay. Exit 0 when the shape is usable, 1 when not.",
    )
    p.add_argument("source", help="an image file, or a camera spec (realsense, 0, http://..., folder:DIR@30)")
    p.add_argument("--out", type=Path, default=None, help="overlay PNG (default <image>_markers.png)")
    p.add_argument(
        "--timeout", type=float, default=5.0, help="wait for a camera's first frame [s] (default 5)"
    )
    add_vision_arguments(p)
    p.set_defaults(func=_cmd_markers)
