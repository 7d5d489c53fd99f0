"""Debug overlay of the shape measurement (markers, fitted Bezier curve, control polygon, eq. 7)."""

from __future__ import annotations

import math

import cv2
import numpy as np

from qpflip.vision.bezier import bezier_points
from qpflip.vision.markers import MarkerDetection, check_image
from qpflip.vision.shape_features import ShapeFeatures

_SHIFT = 4
_SCALE = float(1 << _SHIFT)


def _pts(px: np.ndarray) -> np.ndarray:
    return np.round(np.asarray(px, float) * _SCALE).astype(np.int32).reshape(-1, 1, 2)


def draw_shape_debug(
    image: np.ndarray,
    detection: MarkerDetection,
    features: ShapeFeatures,
    samples: int = 60,
) -> np.ndarray:
    """A copy of the BGR frame with the markers (numbered from the spine), the fitted curve
    (green), the control polygon (yellow) and Theta / X_c of eq. (7) written in a corner."""
    out = check_image(image).copy()
    for i, (x, y) in enumerate(detection.centroids):
        cv2.circle(out, (round(x), round(y)), 7, (255, 255, 255), 1, cv2.LINE_AA)
        cv2.putText(
            out,
            str(i),
            (int(x) + 8, int(y) - 8),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.4,
            (255, 255, 255),
            1,
            cv2.LINE_AA,
        )
    ctrl = features.control_points
    if len(ctrl) >= 2:
        curve = bezier_points(ctrl, np.linspace(0.0, 1.0, samples))
        cv2.polylines(out, [_pts(curve)], False, (0, 220, 0), 1, cv2.LINE_AA, _SHIFT)
        cv2.polylines(out, [_pts(ctrl)], False, (0, 220, 255), 1, cv2.LINE_AA, _SHIFT)
        for p in _pts(ctrl):
            cv2.circle(out, tuple(int(v) for v in p[0]), 4 << _SHIFT, (0, 220, 255), 1, cv2.LINE_AA, _SHIFT)
    if math.isfinite(features.theta_deg):
        text = f"Theta={features.theta_deg:.1f} deg  X_c={features.x_c_px:.0f} px"
    else:
        text = "no shape"
    colour = (0, 220, 0) if features.ok else (0, 0, 255)
    cv2.putText(out, text, (10, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, colour, 1, cv2.LINE_AA)
    if not features.ok:
        cv2.putText(
            out, features.reason[:70], (10, 44), cv2.FONT_HERSHEY_SIMPLEX, 0.45, colour, 1, cv2.LINE_AA
        )
    return out
