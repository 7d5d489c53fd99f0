"""The vision hook of the controller: one camera frame -> timed shape features (eq. 7)."""

from __future__ import annotations

import numpy as np

from ..shape import TimedShape
from .shape_features import ShapeEstimator, VisionConfig


class ShapeSensor:
    """Callable ``(image, t) -> TimedShape``, for :class:`~qpflip.controller.Controller`.

    Keeps the last detection and features for figures and logs (``last_detection``, ``last``).
    """

    def __init__(self, config: VisionConfig | None = None) -> None:
        self.estimator = ShapeEstimator(config)
        self.last_detection = None
        self.last = None
        self.last_image: np.ndarray | None = None

    def __call__(self, image: np.ndarray, t: float) -> TimedShape:
        self.last_detection, self.last = self.estimator.measure(image)
        self.last_image = image
        return TimedShape(t, self.last)
