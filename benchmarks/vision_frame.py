"""Time marker detection + Bezier fit + eq. (7) per 640x480 frame (no assertions).

Two sets of frames, rendering not timed:
- the wide default camera (``CameraConfig()``, default noise and blur) with a 0.22 m page edge
  sweeping through bent arcs, a finger passing in front for a third of them, flickering light;
- the frames the controller used in Shape Control of Table II row 1 (book 1, the simulator's
  Shape Control camera, ``shape_camera_config()``), recorded from a closed-loop run (~20 s).

Run: ``python benchmarks/vision_frame.py [n_frames]``.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from qpflip.sim.camera import SyntheticCamera, bent_edge
from qpflip.sim.camera_config import ImagingConfig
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
            finger = np.array(
                [[y - 0.01, z + 0.006], [y + 0.01, z + 0.006], [y + 0.01, 0.5], [y - 0.01, 0.5]]
            )
        out.append(cam.render(edge, i / 30.0, rng, finger))
    return out


def _stats(us: np.ndarray) -> str:
    return f"median {np.median(us):7.1f} us   p99 {np.percentile(us, 99):7.1f} us   max {us.max():7.1f} us"


def shape_control_frames(n: int) -> list[np.ndarray]:
    """Up to n frames the controller measured in Shape Control of Table II row 1."""
    from qpflip.app.episodes import TABLE2_ROWS, run_shape_episode

    episode = run_shape_episode(TABLE2_ROWS[0], shape_duration=n / 30.0 + 1.0, record_frames=True)
    return episode.shape_sensor.recorded[:n]


def time_frames(cam: SyntheticCamera, imgs: list[np.ndarray], label: str) -> None:
    est = ShapeEstimator(VisionConfig(markers=MarkerConfig(spine_end=cam.spine_pixel())))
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
    print(f"{label}: vision per frame over {len(imgs)} frames (640x480, {ok} with ok shape)")
    print(f"  detect + fit + eq (7): {_stats(np.array(total) * 1e6)}")
    print(f"  detect only:           {_stats(np.array(detect) * 1e6)}")
    print(f"  fit + eq (7) only:     {_stats(np.array(fit) * 1e6)}")


def main(n: int = 300) -> None:
    from qpflip.sim.camera_config import shape_camera_config

    time_frames(SyntheticCamera(), frames(n), "wide camera, bent arcs")
    time_frames(
        SyntheticCamera(shape_camera_config()),
        shape_control_frames(n),
        "Shape Control camera, Table II row 1 closed loop",
    )


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 300)
