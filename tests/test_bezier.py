"""Bezier fit and the shape features of eq. (7)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qpflip.errors import ConfigError, ShapeError
from qpflip.vision.bezier import (
    BezierFitConfig,
    BezierFitter,
    bezier_points,
    chord_length_params,
    fit_bezier,
)
from qpflip.vision.markers import MarkerDetection
from qpflip.vision.shape_features import (
    ShapeEstimator,
    interior_angles_deg,
    polygon_features,
)

# Arch-like cubic control polygons in pixels (the shapes of a lifted page).
ARCHES = [
    np.array([[142.0, 418.0], [81.0, 250.0], [245.0, 180.0], [312.0, 330.0]]),
    np.array([[142.0, 418.0], [152.0, 260.0], [315.0, 230.0], [370.0, 380.0]]),
    np.array([[100.0, 400.0], [120.0, 150.0], [330.0, 160.0], [360.0, 410.0]]),
]
PARAMS_7 = np.array([0.0, 0.15, 0.31, 0.5, 0.66, 0.84, 1.0])

coords = st.floats(0.0, 640.0, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(
    degree=st.integers(1, 5),
    anchor=st.booleans(),
    flat=st.lists(coords, min_size=12, max_size=12),
)
def test_exact_recovery_with_known_parameters(degree, anchor, flat):
    ctrl = np.array(flat[: 2 * (degree + 1)]).reshape(-1, 2)
    t = np.linspace(0.0, 1.0, degree + 4)
    fitter = BezierFitter(BezierFitConfig(degree=degree, anchor_ends=anchor))
    fit = fitter.fit(fitter.evaluate(ctrl, t), params=t)
    assert np.abs(fit.control_points - ctrl).max() < 1e-6
    assert fit.residual_rms_px < 1e-6


@pytest.mark.parametrize("ctrl", ARCHES)
def test_exact_recovery_from_chord_length_with_gauss_newton(ctrl):
    fitter = BezierFitter(BezierFitConfig(reparam="gauss_newton", reparam_iterations=20))
    fit = fitter.fit(fitter.evaluate(ctrl, PARAMS_7))
    assert np.abs(fit.control_points - ctrl).max() < 1e-6
    assert fit.params == pytest.approx(PARAMS_7, abs=1e-8)


@pytest.mark.parametrize("ctrl", ARCHES)
def test_hoschek_lowers_residual_toward_the_orthogonal_fit(ctrl):
    q = bezier_points(ctrl, PARAMS_7)
    rms = [
        BezierFitter(BezierFitConfig(reparam="hoschek", reparam_iterations=k, reparam_tol=0.0))
        .fit(q)
        .residual_rms_px
        for k in (0, 2, 8, 30)
    ]
    assert all(b <= a + 1e-12 for a, b in zip(rms, rms[1:]))
    assert rms[-1] < 0.5 * rms[0]


def test_chord_length_fit_is_close_but_not_exact():
    q = bezier_points(ARCHES[0], PARAMS_7)
    fit = fit_bezier(q)
    assert fit.iterations == 0
    assert 0.1 < fit.residual_rms_px < 6.0  # 5.9 px: this cubic is sampled unevenly
    assert np.array_equal(fit.control_points[[0, -1]], q[[0, -1]])  # anchored ends


def test_noise_error_matches_derived_covariance():
    """Known parameters: the fit is linear in the data, so each inner control point has
    std sigma * ||L_j|| per axis (L: the data -> control-point map); with 7 markers at
    PARAMS_7 and sigma = 0.3 px that is ~0.6 px, and no error exceeds 5 std."""
    sigma, ctrl = 0.3, ARCHES[1]
    fitter = BezierFitter()
    a = fitter.basis(PARAMS_7)
    # anchored: inner = pinv(A_inner) (Q - a_0 Q_0 - a_3 Q_6), a linear map L (2 x 7) per axis
    e = np.eye(7)
    lin = np.linalg.lstsq(a[:, 1:3], e - np.outer(a[:, 0], e[0]) - np.outer(a[:, 3], e[6]), rcond=None)[0]
    predicted = sigma * np.sqrt(np.sum(lin * lin, axis=1))  # std of each inner point, per axis
    rng = np.random.default_rng(0)
    clean = fitter.evaluate(ctrl, PARAMS_7)
    errs = np.array(
        [
            fitter.fit(clean + rng.normal(0.0, sigma, clean.shape), params=PARAMS_7).control_points[1:3]
            - ctrl[1:3]
            for _ in range(2000)
        ]
    )
    measured = errs.std(axis=0)  # (2 inner points, 2 axes)
    assert measured == pytest.approx(np.column_stack([predicted, predicted]), rel=0.1)
    assert np.abs(errs).max() < 5.0 * predicted.max()


def test_noise_bound_on_theta_and_x_c_of_default_fit():
    """Default (chord-length) fit, 0.3 px marker noise: measured std(Theta) ~0.7 deg and
    std(X_c) ~0.8 px on Table-II-like arches; bounds asserted with margin: 1.2 deg, 1.5 px."""
    rng = np.random.default_rng(1)
    fitter = BezierFitter()
    for ctrl in ARCHES[:2]:
        q = bezier_points(ctrl, np.linspace(0.0, 1.0, 7))
        base = np.array(polygon_features(fitter.fit(q).control_points))
        feats = np.array(
            [polygon_features(fitter.fit(q + rng.normal(0, 0.3, q.shape)).control_points) for _ in range(400)]
        )
        assert np.all(feats.std(axis=0) < [1.2, 1.5])
        assert np.all(np.abs(feats.mean(axis=0) - base) < [0.3, 0.3])


def test_eq7_features_of_simple_polygons():
    straight = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0]])
    assert polygon_features(straight) == pytest.approx((360.0, 6.0))
    box = np.array([[0.0, 0.0], [0.0, 1.0], [1.0, 1.0], [1.0, 0.0]])
    assert interior_angles_deg(box) == pytest.approx([90.0, 90.0])
    assert polygon_features(box) == pytest.approx((180.0, 2.0))
    quad = np.array([[0.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
    assert polygon_features(quad) == pytest.approx((90.0, 1.0))
    with pytest.raises(ShapeError, match="coincide"):
        interior_angles_deg(np.array([[0.0, 0.0], [1.0, 1.0], [1.0, 1.0], [2.0, 0.0]]))


def test_basis_is_a_partition_of_unity_and_evaluates_like_bezier_points():
    fitter = BezierFitter(BezierFitConfig(degree=4))
    t = np.linspace(0.0, 1.0, 11)
    assert fitter.basis(t).sum(axis=1) == pytest.approx(np.ones(11))
    ctrl = np.arange(10.0).reshape(5, 2) ** 1.5
    assert fitter.evaluate(ctrl, t) == pytest.approx(bezier_points(ctrl, t))
    assert chord_length_params(np.array([[0.0, 0.0], [1.0, 0.0], [3.0, 0.0]])) == pytest.approx(
        [0.0, 1 / 3, 1.0]
    )


def test_estimator_reports_no_shape_for_bad_markers():
    est = ShapeEstimator()
    bad = MarkerDetection(np.zeros((3, 2)), np.zeros(3), np.zeros(3), 3, False, "too few", np.nan)
    shape = est.from_markers(bad)
    assert not shape.ok and np.isnan(shape.theta_deg) and "too few" in shape.reason
    q = bezier_points(ARCHES[0], np.linspace(0.0, 1.0, 7))
    good = MarkerDetection(q, np.full(7, 80.0), np.full(7, 0.9), 7, True, "ok", 1.0)
    shape = est.from_markers(good)
    assert shape.ok and shape.control_points.shape == (4, 2)
    scattered = MarkerDetection(
        q + [[0, 0], [30, 0], [0, -30], [0, 0], [-30, 0], [0, 30], [0, 0]],
        np.full(7, 80.0),
        np.full(7, 0.9),
        7,
        True,
        "ok",
        1.0,
    )
    shape = est.from_markers(scattered)
    assert not shape.ok and "residual" in shape.reason


def test_fit_input_and_config_errors():
    fitter = BezierFitter()
    with pytest.raises(ShapeError, match="at least 4"):
        fitter.fit(np.zeros((3, 2)))
    with pytest.raises(ShapeError, match=r"\(N, 2\)"):
        fitter.fit(np.zeros((7, 3)))
    with pytest.raises(ShapeError, match="NaN"):
        fitter.fit(np.full((7, 2), np.nan))
    with pytest.raises(ShapeError, match="coincide"):
        fitter.fit(np.ones((7, 2)))
    with pytest.raises(ShapeError, match="params"):
        fitter.fit(np.random.default_rng(0).random((7, 2)), params=np.zeros(6))
    with pytest.raises(ConfigError, match="degree"):
        BezierFitter(BezierFitConfig(degree=0))
    with pytest.raises(ConfigError, match="reparam"):
        BezierFitter(BezierFitConfig(reparam="magic"))


def test_debug_overlay_draws_on_a_copy():
    from qpflip.sim.camera import SyntheticCamera, bent_edge
    from qpflip.vision import MarkerConfig, VisionConfig, draw_shape_debug

    cam = SyntheticCamera()
    img = cam.render(bent_edge(0.22, 81.583, 138.597), 0.0, np.random.default_rng(0))
    before = img.copy()
    est = ShapeEstimator(VisionConfig(MarkerConfig(spine_end=cam.spine_pixel())))
    det, feats = est.measure(img)
    out = draw_shape_debug(img, det, feats)
    assert np.array_equal(img, before)
    assert out.shape == img.shape and np.count_nonzero(np.any(out != img, axis=2)) > 500
    bad = ShapeEstimator().from_markers(
        det.__class__(det.centroids[:2], det.areas[:2], det.circularities[:2], 2, False, "too few", np.nan)
    )
    assert draw_shape_debug(img, det, bad).shape == img.shape
