"""The vision hook of the controller: one camera frame -> timed shape features (eq. 7)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from qpflip.vision.markers import MarkerDetection
from qpflip.vision.shape_features import ShapeEstimator, ShapeFeatures, VisionConfig


@dataclass(frozen=True, slots=True)
class TimedShape:
    """Shape features of one camera frame and that frame's timestamp [s]."""

    t: float
    features: ShapeFeatures


class ShapeSensor:
    """Callable ``(image, t) -> TimedShape``, for :class:`~qpflip.control.controller.Controller`.

    Keeps the last detection and features for figures and logs (``last_detection``, ``last``);
    with ``record=True`` also every frame it measured (``recorded``; ~0.9 MB per frame).
    """

    def __init__(self, config: VisionConfig | None = None, record: bool = False) -> None:
        self.estimator = ShapeEstimator(config)
        self.last_detection: MarkerDetection | None = None
        self.last: ShapeFeatures | None = None
        self.last_image: np.ndarray | None = None
        self.recorded: list[np.ndarray] | None = [] if record else None

    def __call__(self, image: np.ndarray, t: float) -> TimedShape:
        self.last_detection, self.last = self.estimator.measure(image)
        self.last_image = image
        if self.recorded is not None:
            self.recorded.append(image)
        return TimedShape(t, self.last)
