"""Time marker detection + Bezier fit + eq. (7) per 640x480 frame (no assertions).

Frames come from the synthetic camera (default noise and blur) with the page edge sweeping
through bent shapes, a finger passing in front for a third of them, and flickering light.
Rendering is not timed. Run: ``python benchmarks/vision_frame.py [n_frames]``.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from qpflip.sim.camera import ImagingConfig, SyntheticCamera, bent_edge
from qpflip.vision.markers import MarkerConfig
from qpflip.vision.shape_features import ShapeEstimator, VisionConfig


def frames(n: int, seed: int = 0) -> list[np.ndarray]:
    """n rendered frames of a page bending from flat-ish to curled, some with a finger."""
    cam = SyntheticCamera(imaging=ImagingConfig(flicker_amplitude=0.2, flicker_hz=1.0))
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        phase = i / max(n - 1, 1)
        edge = bent_edge(0.22, 120.0 - 40.0 * phase, 60.0 + 120.0 * phase)
        finger = None
        if i % 3 == 0:
            y, z = edge[len(edge) // 2]
            finger = np.array([[y - 0.01, z + 0.006], [y + 0.01, z + 0.006],
                               [y + 0.01, 0.5], [y - 0.01, 0.5]])
        out.append(cam.render(edge, i / 30.0, rng, finger))
    return out


def _stats(us: np.ndarray) -> str:
    return (f"median {np.median(us):7.1f} us   p99 {np.percentile(us, 99):7.1f} us   "
            f"max {us.max():7.1f} us")


def main(n: int = 300) -> None:
    cam = SyntheticCamera()
    est = ShapeEstimator(VisionConfig(markers=MarkerConfig(spine_end=cam.spine_pixel())))
    imgs = frames(n)
    for img in imgs[:20]:  # warm-up
        est.measure(img)
    total, detect, fit, ok = [], [], [], 0
    for img in imgs:
        t0 = time.perf_counter()
        det = est.detector.detect(img)
        t1 = time.perf_counter()
        shape = est.from_markers(det)
        t2 = time.perf_counter()
        total.append(t2 - t0)
        detect.append(t1 - t0)
        fit.append(t2 - t1)
        ok += shape.ok
    print(f"vision per frame over {n} frames (640x480, {ok} with ok shape)")
    print(f"  detect + fit + eq (7): {_stats(np.array(total) * 1e6)}")
    print(f"  detect only:           {_stats(np.array(detect) * 1e6)}")
    print(f"  fit + eq (7) only:     {_stats(np.array(fit) * 1e6)}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 300)
