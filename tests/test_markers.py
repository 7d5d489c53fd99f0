"""Marker detection on rendered frames: count, order and centroid error vs the camera's truth."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from qpflip.errors import ConfigError, SensorError, ShapeError
from qpflip.sim.camera import SyntheticCamera, bent_edge, marker_points
from qpflip.sim.camera_config import ImagingConfig
from qpflip.vision.markers import HsvRange, MarkerConfig, MarkerDetector, detect_markers
from qpflip.vision.shape_features import ShapeEstimator, VisionConfig

# Bound on the centroid error of a fully visible marker [px]. Measured worst case over the
# conditions below: 0.33 px (noise sigma 6); the binary-threshold quantisation alone gives
# ~0.2 px on a 5.5 px radius marker. 0.5 px leaves a 1.5x margin.
CENTROID_TOL_PX = 0.5

CURVES = [(117.747, 170.477), (81.583, 138.597), (90.0, 10.0), (60.0, 60.0), (130.0, 200.0)]
CONDITIONS = {
    "clean": ImagingConfig(noise_sigma=0.0, blur_sigma_px=0.0),
    "default": ImagingConfig(),
    "noise": ImagingConfig(noise_sigma=6.0),
    "blur": ImagingConfig(blur_sigma_px=2.0),
    "low_light": ImagingConfig(gain=0.35, noise_sigma=3.0),
    "bright": ImagingConfig(gain=1.3, offset=20.0),
    "flicker": ImagingConfig(flicker_amplitude=0.3, flicker_hz=2.0),
}


@pytest.fixture(scope="module")
def cam() -> SyntheticCamera:
    return SyntheticCamera()


@pytest.fixture(scope="module")
def detector(cam) -> MarkerDetector:
    return MarkerDetector(MarkerConfig(spine_end=cam.spine_pixel()))


def _finger_over(edge: np.ndarray, indices: list[int], half_width: float = 0.01) -> np.ndarray:
    """A vertical finger bar from above, just wide enough to hide the given markers."""
    pts = marker_points(edge, 7)[indices]
    y0, y1 = pts[:, 0].min() - half_width, pts[:, 0].max() + half_width
    z0 = pts[:, 1].min() - half_width
    return np.array([[y0, z0], [y1, z0], [y1, 0.5], [y0, 0.5]])


@pytest.mark.parametrize("condition", list(CONDITIONS))
def test_all_markers_found_in_order_within_tolerance(cam, detector, condition):
    rng = np.random.default_rng(11)
    for curve in CURVES:
        edge = bent_edge(0.22, *curve)
        truth = cam.marker_truth(edge)
        det = detector.detect(cam.render(edge, 0.1, rng, imaging=CONDITIONS[condition]))
        assert det.ok and det.reason == "ok" and det.count == 7
        err = np.hypot(*(det.centroids - truth.pixels).T)
        assert err.max() < CENTROID_TOL_PX, (curve, err)


def test_full_resolution_path_agrees(cam):
    edge = bent_edge(0.22, 81.583, 138.597)
    img = cam.render(edge, 0.0, np.random.default_rng(0))
    det = detect_markers(img, MarkerConfig(downscale=1, spine_end=cam.spine_pixel()))
    assert det.count == 7
    assert np.hypot(*(det.centroids - cam.marker_truth(edge).pixels).T).max() < CENTROID_TOL_PX


def test_partial_occlusion_reduces_count_keeps_order(cam, detector):
    edge = bent_edge(0.22, 81.583, 138.597)
    finger = _finger_over(edge, [3])
    truth = cam.marker_truth(edge, finger)
    assert truth.visible[3] == 0.0
    det = detector.detect(cam.render(edge, 0.0, np.random.default_rng(2), finger))
    assert det.count == 6 and det.ok
    expected = truth.pixels[[0, 1, 2, 4, 5, 6]]
    assert np.hypot(*(det.centroids - expected).T).max() < CENTROID_TOL_PX


def test_partly_hidden_marker_is_dropped_or_nearly_unbiased(cam, detector):
    """Sweep a finger edge across marker 3: below ~80 % visible it is dropped (relative-area
    test), above it the centroid bias stays under PARTIAL_TOL_PX (measured 0.56 px at 80 %)."""
    partial_tol_px = 1.0
    edge = bent_edge(0.22, 81.583, 138.597)
    mid = marker_points(edge, 7)[3]
    seen = []
    for off in np.linspace(-0.003, 0.004, 8):
        finger = np.array(
            [
                [mid[0] + off, mid[1] - 0.01],
                [mid[0] + 0.03, mid[1] - 0.01],
                [mid[0] + 0.03, 0.5],
                [mid[0] + off, 0.5],
            ]
        )
        truth = cam.marker_truth(edge, finger)
        det = detector.detect(cam.render(edge, 0.0, np.random.default_rng(3), finger))
        idx = [int(np.argmin(np.hypot(*(truth.pixels - c).T))) for c in det.centroids]
        assert idx == sorted(idx)
        for c, i in zip(det.centroids, idx):
            tol = CENTROID_TOL_PX if truth.visible[i] > 0.999 else partial_tol_px
            assert np.hypot(*(c - truth.pixels[i])) < tol
        if 3 in idx:
            seen.append(truth.visible[3])
        else:
            assert truth.visible[3] < 0.85
    assert seen and min(seen) > 0.7


def test_too_few_markers_is_not_ok_and_gives_no_shape(cam):
    edge = bent_edge(0.22, 81.583, 138.597)
    finger = _finger_over(edge, [2, 3, 4])
    img = cam.render(edge, 0.0, np.random.default_rng(4), finger)
    est = ShapeEstimator(VisionConfig(markers=MarkerConfig(spine_end=cam.spine_pixel())))
    det, shape = est.measure(img)
    assert det.count == 4 and not det.ok and "too few" in det.reason
    assert not shape.ok and np.isnan(shape.theta_deg) and np.isnan(shape.x_c_px)


def test_no_markers_at_all(detector):
    det = detector.detect(np.full((480, 640, 3), 90, np.uint8))
    assert det.count == 0 and not det.ok and det.centroids.shape == (0, 2)


def test_spurious_blob_gives_too_many(cam, detector):
    edge = bent_edge(0.22, 81.583, 138.597)
    img = cam.render(edge, 0.0, np.random.default_rng(5))
    cv2.circle(img, (560, 60), 6, (40, 40, 215), -1)
    det = detector.detect(img)
    assert det.count == 8 and not det.ok and "too many" in det.reason


def test_red_wraps_around_hue_zero():
    img = np.full((120, 200, 3), 60, np.uint8)
    # pure red-orange (hue ~3) and magenta-red (hue ~175)
    for i, bgr in enumerate([(0, 30, 220), (40, 0, 220), (0, 25, 200), (35, 0, 210), (0, 20, 230)]):
        cv2.circle(img, (20 + 40 * i, 60), 7, bgr, -1)
    both = detect_markers(img, MarkerConfig(expected_count=5))
    assert both.count == 5 and both.ok
    only_low = detect_markers(
        img, MarkerConfig(hsv_ranges=(HsvRange((0, 90, 40), (10, 255, 255)),), min_count=1, expected_count=5)
    )
    assert only_low.count == 3


def test_close_markers_sharing_a_coarse_window_are_both_found():
    img = np.full((120, 240, 3), 60, np.uint8)
    centres = [(30, 60), (44, 60), (100, 60), (150, 60), (200, 60)]  # first two 3 px apart
    for c in centres:
        cv2.circle(img, c, 5, (40, 40, 215), -1)
    det = detect_markers(img, MarkerConfig(expected_count=5, max_spacing_ratio=10.0))
    assert det.count == 5 and det.ok
    assert np.abs(det.centroids - np.array(centres, float)).max() < 1e-6


def test_spine_end_sets_marker_zero(cam):
    edge = bent_edge(0.22, 81.583, 138.597)
    img = cam.render(edge, 0.0, np.random.default_rng(6))
    truth = cam.marker_truth(edge).pixels
    left = detect_markers(img, MarkerConfig(spine_end="left"))
    right = detect_markers(img, MarkerConfig(spine_end="right"))
    assert np.allclose(left.centroids, truth, atol=CENTROID_TOL_PX)
    assert np.allclose(right.centroids, truth[::-1], atol=CENTROID_TOL_PX)


def test_page_leaning_back_over_the_spine_is_ordered_right(cam):
    # marker 1 lies left of marker 0 here: "start at the leftmost" would be wrong
    edge = bent_edge(0.22, 117.747, 170.477)
    truth = cam.marker_truth(edge).pixels
    assert truth[1, 0] < truth[0, 0]
    img = cam.render(edge, 0.0, np.random.default_rng(7))
    det = detect_markers(img, MarkerConfig(spine_end="left"))
    assert np.allclose(det.centroids, truth, atol=CENTROID_TOL_PX)


@pytest.mark.parametrize(
    ("image", "error", "match"),
    [
        (None, SensorError, "None"),
        (np.zeros((0, 0, 3), np.uint8), SensorError, "empty"),
        (np.zeros((48, 64), np.uint8), ShapeError, "grey"),
        (np.zeros((48, 64, 1), np.uint8), ShapeError, "grey"),
        (np.zeros((48, 64, 3), np.float32), ShapeError, "uint8"),
        (np.zeros((48, 64, 4), np.uint8), ShapeError, "BGRA2BGR"),
        (np.zeros((4, 4, 3), np.uint8), ShapeError, "too small"),
        ([[0, 0, 0]], ShapeError, "numpy array"),
    ],
)
def test_bad_images_are_rejected(detector, image, error, match):
    with pytest.raises(error, match=match):
        detector.detect(image)


def test_bad_configs_are_rejected():
    with pytest.raises(ConfigError, match="odd"):
        MarkerDetector(MarkerConfig(open_kernel_px=2))
    with pytest.raises(ConfigError, match="spine_end"):
        MarkerDetector(MarkerConfig(spine_end="middle"))
    with pytest.raises(ConfigError, match="hsv_ranges"):
        MarkerDetector(MarkerConfig(hsv_ranges=()))
    with pytest.raises(ConfigError, match="min_count"):
        MarkerDetector(MarkerConfig(min_count=8))
