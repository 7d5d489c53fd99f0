"""Synthetic camera: geometry, rendering, occlusion, timing and the Table II target curves."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from qpflip.errors import ConfigError, ShapeError
from qpflip.sim.camera import SyntheticCamera, bent_edge, marker_points
from qpflip.sim.camera_config import CameraConfig, FrameClock, ImagingConfig
from qpflip.vision.bezier import BezierFitter
from qpflip.vision.markers import MarkerConfig
from qpflip.vision.shape_features import ShapeEstimator, VisionConfig, polygon_features

# Circular-arc page edges (bent_edge, taper 0, L = 0.22 m) whose default (chord-length,
# anchored, cubic) fit hits the paper's Table II targets with the default camera.
TABLE_II = [
    ((117.747, 170.477), (183.198, 780.0)),
    ((81.583, 138.597), (215.0, 979.0)),
]


@pytest.fixture(scope="module")
def cam() -> SyntheticCamera:
    return SyntheticCamera()


def test_default_geometry_spine_left_and_scale(cam):
    x, y = cam.spine_pixel()
    assert (x, y) == pytest.approx((142.333, 417.667), abs=1e-3)
    px = cam.project_yz([[0.0, 0.03], [0.1, 0.03], [0.0, 0.13]])
    assert px[1, 0] - px[0, 0] == pytest.approx(615.0 / 0.45 * 0.1)  # +y_W -> image right
    assert px[2, 1] < px[0, 1]  # +z_W -> image up
    assert px[1, 1] == pytest.approx(px[0, 1])
    # a 0.22 m page standing up to 0.25 m high stays inside the frame
    top = cam.project_yz([[0.0, 0.28], [0.22, 0.03]])
    assert np.all((top >= 0) & (top < [640, 480]))


def test_render_shape_dtype_and_seeded_noise(cam):
    edge = bent_edge()
    a = cam.render(edge, 0.0, np.random.default_rng(3))
    b = cam.render(edge, 0.0, np.random.default_rng(3))
    c = cam.render(edge, 0.0, np.random.default_rng(4))
    assert a.shape == (480, 640, 3) and a.dtype == np.uint8
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_markers_at_equal_arc_length_including_both_ends():
    edge = bent_edge(0.22, 90.0, 120.0)
    pts = marker_points(edge, 7)
    assert pts[0] == pytest.approx(edge[0])
    assert pts[-1] == pytest.approx(edge[-1])
    seg = np.hypot(*np.diff(edge, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    s_at = [s[np.argmin(np.hypot(*(edge - p).T))] for p in pts]
    assert np.diff(s_at) == pytest.approx(np.full(6, s[-1] / 6), abs=1e-3)


def test_marker_truth_pixels_are_drawn_red(cam):
    edge = bent_edge(0.22, 81.583, 138.597)
    img = cam.render(edge, 0.0, np.random.default_rng(0), imaging=ImagingConfig(0.0, 0.0))
    truth = cam.marker_truth(edge)
    assert truth.pixels.shape == (7, 2) and np.all(truth.visible == 1.0)
    for x, y in np.round(truth.pixels).astype(int):
        b, g, r = img[y, x].astype(int)
        assert r > 180 and g < 80 and b < 80


def test_finger_occludes_markers_and_truth_reports_it(cam):
    edge = bent_edge(0.22, 81.583, 138.597)
    mid = marker_points(edge, 7)[3]
    finger = np.array(
        [
            [mid[0] - 0.01, mid[1] - 0.01],
            [mid[0] + 0.01, mid[1] - 0.01],
            [mid[0] + 0.01, 0.4],
            [mid[0] - 0.01, 0.4],
        ]
    )
    truth = cam.marker_truth(edge, finger)
    assert truth.visible[3] == 0.0
    assert truth.visible[[0, 1, 5, 6]] == pytest.approx(1.0)
    img = cam.render(edge, 0.0, np.random.default_rng(0), finger, ImagingConfig(0.0, 0.0))
    x, y = np.round(truth.pixels[3]).astype(int)
    assert tuple(img[y, x]) == cam.config.finger_bgr


def test_lighting_gain_offset_and_flicker(cam):
    edge = bent_edge()
    rng = np.random.default_rng(0)
    base = cam.render(edge, 0.0, rng, imaging=ImagingConfig(0.0, 0.0)).mean()
    dark = cam.render(edge, 0.0, rng, imaging=ImagingConfig(0.0, 0.0, gain=0.5)).mean()
    lifted = cam.render(edge, 0.0, rng, imaging=ImagingConfig(0.0, 0.0, offset=20.0)).mean()
    assert dark == pytest.approx(base * 0.5, rel=0.02)
    assert lifted == pytest.approx(base + 20.0, abs=1.0)
    flick = ImagingConfig(0.0, 0.0, flicker_amplitude=0.2, flicker_hz=1.0)
    peak = cam.render(edge, 0.25, rng, imaging=flick).mean()  # sin = 1
    assert peak == pytest.approx(base * 1.2, rel=0.02)


def test_frame_clock_delivers_30_fps():
    clock = FrameClock(30.0)
    times = np.arange(0.0, 1.0, 0.002)  # 2 ms servo cycles for one second
    due = [t for t in times if clock.due(float(t))]
    assert len(due) == 30
    assert clock.slot_time(0.05) == pytest.approx(1 / 30)
    cam = SyntheticCamera()
    assert cam.frame_due(0.0) and not cam.frame_due(0.01) and cam.frame_due(0.034)


def test_bad_inputs_raise_clear_errors(cam):
    with pytest.raises(ShapeError, match=r"\(N, 2\)"):
        cam.render(np.zeros((5, 3)), 0.0, np.random.default_rng(0))
    with pytest.raises(ShapeError, match="NaN"):
        cam.marker_truth(np.array([[0.0, 0.0], [np.nan, 1.0]]))
    with pytest.raises(ShapeError, match="zero length"):
        marker_points(np.zeros((4, 2)), 7)
    with pytest.raises(ConfigError, match="coincide"):
        SyntheticCamera(CameraConfig(target_m=CameraConfig().position_m))
    with pytest.raises(ShapeError, match="behind the camera"):
        cam.project([[1.0, 0.0, 0.0]])


@pytest.mark.parametrize(("curve", "target"), TABLE_II)
def test_table_ii_targets_reached_by_documented_curves(cam, curve, target):
    edge = bent_edge(0.22, *curve)
    truth = cam.marker_truth(edge)
    theta, x_c = polygon_features(BezierFitter().fit(truth.pixels).control_points)
    assert (theta, x_c) == pytest.approx(target, abs=0.05)
    # the same from rendered, noisy frames through the whole pipeline
    est = ShapeEstimator(VisionConfig(markers=MarkerConfig(spine_end=cam.spine_pixel())))
    rng = np.random.default_rng(7)
    got = np.array(
        [[f.theta_deg, f.x_c_px] for f in (est.measure(cam.render(edge, 0.0, rng))[1] for _ in range(5))]
    )
    assert np.all(np.abs(got - target) < [2.0, 3.0])  # 3x the measured spread, see docs


def test_table_ii_curves_stay_above_the_book(cam):
    for curve, _ in TABLE_II:
        edge = bent_edge(0.22, *curve)
        assert edge[:, 1].min() >= cam.config.book_top_z_m - 1e-9
        px = cam.project_yz(edge)
        assert np.all((px >= 0) & (px < [640, 480]))


def test_look_at_allows_other_poses():
    cfg = dataclasses.replace(CameraConfig(), position_m=(0.45, 0.13, 0.30))
    cam = SyntheticCamera(cfg)  # looking slightly down at the page edge
    px = cam.project_yz([[0.0, 0.03], [0.0, 0.16]])
    assert px[0, 1] > px[1, 1]


def test_marker_arc_puts_the_markers_on_a_stretch_of_the_edge():
    edge = bent_edge(0.22, 90.0, 120.0)
    pts = marker_points(edge, 7, arc_m=(0.02, 0.08))
    seg = np.hypot(*np.diff(edge, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    s_at = [s[np.argmin(np.hypot(*(edge - p).T))] for p in pts]
    assert s_at[0] == pytest.approx(0.02, abs=1e-3) and s_at[-1] == pytest.approx(0.08, abs=1e-3)
    assert np.diff(s_at) == pytest.approx(np.full(6, 0.01), abs=1e-3)
    assert marker_points(edge, 7, arc_m=(0.0, 1.0)) == pytest.approx(marker_points(edge, 7))  # capped
    cam = SyntheticCamera(CameraConfig(marker_arc_m=(0.02, 0.08)))
    assert cam.marker_truth(edge).pixels == pytest.approx(cam.project_yz(pts))
    for bad in [(0.0, 0.0), (0.05, 0.02), (-0.01, 0.02)]:
        with pytest.raises(ConfigError, match="marker_arc_m"):
            SyntheticCamera(CameraConfig(marker_arc_m=bad))
