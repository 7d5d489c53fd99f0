"""Marker detection, Bezier fit and shape features of the page edge (paper sec. IV, eq. 7).

``shape(image)`` is the one-call path: markers -> ordered centroids -> cubic Bezier fit ->
(Theta, X_c). Keep a :class:`ShapeEstimator` per camera to reuse its precomputed state.
"""

from qpflip.vision.bezier import BezierFit, BezierFitConfig, BezierFitter, bezier_points, fit_bezier
from qpflip.vision.debug import draw_shape_debug
from qpflip.vision.markers import (
    HsvRange,
    MarkerConfig,
    MarkerDetection,
    MarkerDetector,
    check_image,
    detect_markers,
    red_ranges,
)
from qpflip.vision.shape_features import (
    ShapeEstimator,
    ShapeFeatures,
    VisionConfig,
    interior_angles_deg,
    polygon_features,
    shape,
)

__all__ = [
    "BezierFit",
    "BezierFitConfig",
    "BezierFitter",
    "HsvRange",
    "MarkerConfig",
    "MarkerDetection",
    "MarkerDetector",
    "ShapeEstimator",
    "ShapeFeatures",
    "VisionConfig",
    "bezier_points",
    "check_image",
    "detect_markers",
    "draw_shape_debug",
    "fit_bezier",
    "interior_angles_deg",
    "polygon_features",
    "red_ranges",
    "shape",
]
