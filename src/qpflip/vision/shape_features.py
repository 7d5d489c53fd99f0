"""Shape features of the page edge, paper eq. (7): Theta and X_c of the Bezier control polygon.

    Theta = sum_i theta_i,   X_c = sum_i x_ci                                   (eq. 7)

theta_i is the interior angle of the control polygon at inner control point i (between the
segments to its neighbours, in [0, 180] deg; a straight polygon has 180 deg at each of its
n - 1 inner points, so a straight cubic gives Theta = 360 deg and bending lowers it). x_ci is
the image abscissa (pixel x) of control point i, summed over **all** n + 1 control points
including the two end points, in pixels. With the paper's cubic fit, Table II's targets
(183.198 deg, 780 px) and (215.0 deg, 979 px) mean two strongly bent corners and a mean
control-point x of 195 px and 245 px.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from qpflip.errors import ShapeError
from qpflip.vision.bezier import BezierFitConfig, BezierFitter
from qpflip.vision.markers import MarkerConfig, MarkerDetection, MarkerDetector


@dataclass(frozen=True, slots=True)
class VisionConfig:
    """Detection, fit and acceptance settings of the shape measurement.

    Attributes:
        markers: Marker detection and ordering.
        fit: Bezier fit (degree 3, anchored ends by default).
        max_residual_px: ok=False if the fit's RMS residual exceeds this [px] (markers that
            do not lie on one smooth curve: a spurious blob or a wrong ordering). A cubic
            chord-length fit of 7 markers on a real bent page leaves up to ~5 px (a 240 deg
            arc, or a 180 deg tip-loaded cantilever, in the default camera).
    """

    markers: MarkerConfig = field(default_factory=MarkerConfig)
    fit: BezierFitConfig = field(default_factory=BezierFitConfig)
    max_residual_px: float = 8.0


@dataclass(frozen=True, slots=True)
class ShapeFeatures:
    """The paper's shape pair (Theta, X_c) of eq. (7) and where it came from.

    Attributes:
        theta_deg: Theta, sum of the control polygon's interior angles [deg]; nan if no fit.
        x_c_px: X_c, sum of the control points' pixel abscissas [px]; nan if no fit.
        control_points: (n + 1, 2) control points [px] (spine end first); (0, 2) if no fit.
        residual_rms_px: RMS fit residual [px]; nan if no fit.
        ok: True if the values can drive the shape controller (eq. 8-9).
        reason: "ok" or what failed.
    """

    theta_deg: float
    x_c_px: float
    control_points: np.ndarray
    residual_rms_px: float
    ok: bool
    reason: str


def interior_angles_deg(control_points: np.ndarray) -> np.ndarray:
    """(n - 1,) interior angles theta_i [deg] of the control polygon at its inner points."""
    p = np.asarray(control_points, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2 or len(p) < 3:
        raise ShapeError(f"control_points must be (n + 1, 2) with n >= 2; got shape {p.shape}")
    angles = []
    pts = p.tolist()
    for (ax, ay), (bx, by), (cx, cy) in zip(pts, pts[1:], pts[2:]):
        ux, uy, vx, vy = ax - bx, ay - by, cx - bx, cy - by
        if math.hypot(ux, uy) <= 1e-9 or math.hypot(vx, vy) <= 1e-9:
            raise ShapeError("two neighbouring control points coincide; the interior angle is undefined")
        angles.append(abs(math.degrees(math.atan2(ux * vy - uy * vx, ux * vx + uy * vy))))
    return np.array(angles)


def polygon_features(control_points: np.ndarray) -> tuple[float, float]:
    """(Theta [deg], X_c [px]) of a control polygon, eq. (7)."""
    p = np.asarray(control_points, dtype=float)
    return float(np.sum(interior_angles_deg(p))), float(np.sum(p[:, 0]))


def _no_shape(reason: str) -> ShapeFeatures:
    return ShapeFeatures(math.nan, math.nan, np.zeros((0, 2)), math.nan, False, reason)


class ShapeEstimator:
    """Image -> markers -> Bezier fit -> (Theta, X_c) (paper sec. IV, eq. 7)."""

    def __init__(self, config: VisionConfig | None = None):
        self.config = config or VisionConfig()
        self.detector = MarkerDetector(self.config.markers)
        self.fitter = BezierFitter(self.config.fit)

    def from_markers(self, detection: MarkerDetection) -> ShapeFeatures:
        """Fit the ordered markers and compute eq. (7); never guesses when markers are bad."""
        if not detection.ok:
            return _no_shape(f"markers: {detection.reason}")
        if detection.count < self.fitter.min_points:
            return _no_shape(
                f"markers: {detection.count} is too few for a degree-"
                f"{self.config.fit.degree} fit (need {self.fitter.min_points})"
            )
        fit = self.fitter.fit(detection.centroids)
        try:
            theta, x_c = polygon_features(fit.control_points)
        except ShapeError as exc:
            return _no_shape(f"degenerate control polygon: {exc}")
        ok = fit.residual_rms_px <= self.config.max_residual_px
        reason = (
            "ok"
            if ok
            else (
                f"fit residual {fit.residual_rms_px:.2f} px > "
                f"{self.config.max_residual_px} px: markers are not one "
                "smooth edge"
            )
        )
        return ShapeFeatures(theta, x_c, fit.control_points, fit.residual_rms_px, ok, reason)

    def measure(self, image: np.ndarray) -> tuple[MarkerDetection, ShapeFeatures]:
        """Detect markers in a BGR uint8 frame and compute its shape features."""
        detection = self.detector.detect(image)
        return detection, self.from_markers(detection)


def shape(image: np.ndarray, config: VisionConfig | None = None) -> ShapeFeatures:
    """Convenience: Theta and X_c (eq. 7) of one BGR uint8 frame."""
    return ShapeEstimator(config).measure(image)[1]
