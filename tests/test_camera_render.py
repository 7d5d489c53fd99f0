"""The fast renderer (issue 15) against the renderer before it (``benchmarks/camera_reference.py``).

Without noise the frames are identical, pixel for pixel. With noise, only the generator changed
(a shared pool of Gaussian samples at random offsets instead of fresh samples for every pixel):
the statistics of ``frame - noiseless frame`` are compared with the reference's over many frames,
and the markers measured on both agree. Tolerances are stated next to each check; the sampling
error they must cover is given there too. No timing here (``benchmarks/camera_frame.py``).
"""

from __future__ import annotations

import dataclasses
import importlib.util
import math
import os
from pathlib import Path

import numpy as np
import pytest

from qpflip.sim import camera as camera_module
from qpflip.sim.camera import SyntheticCamera, bent_edge
from qpflip.sim.camera_config import CameraConfig, ImagingConfig, shape_camera_config
from qpflip.vision.markers import MarkerConfig
from qpflip.vision.shape_features import ShapeEstimator, VisionConfig

_spec = importlib.util.spec_from_file_location(
    "camera_reference", Path(__file__).resolve().parents[1] / "benchmarks" / "camera_reference.py"
)
assert _spec is not None and _spec.loader is not None
camera_reference = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(camera_reference)
ReferenceCamera = camera_reference.ReferenceCamera

NOISE_OFF = ImagingConfig(noise_sigma=0.0)
N_FRAMES = 16  # frames per noise statistic: 16 x 921,600 samples


def _finger(edge: np.ndarray, at: float = 0.5, width: float = 0.01) -> np.ndarray:
    y, z = edge[int(at * (len(edge) - 1))]
    return np.array([[y - width, z + 0.004], [y + width, z + 0.004], [y + width, 0.5], [y - width, 0.5]])


def _shape_edges(n: int, seed: int = 0) -> list[np.ndarray]:
    """Arches in the Shape Control camera's view (markers inside the frame)."""
    g = np.random.default_rng(seed)
    return [
        bent_edge(g.uniform(0.065, 0.08), g.uniform(90, 110), g.uniform(120, 200), taper=g.uniform(0, 1))
        for _ in range(n)
    ]


def _wide_edges(n: int, seed: int = 0) -> list[np.ndarray]:
    g = np.random.default_rng(seed)
    return [bent_edge(0.22, g.uniform(80, 120), g.uniform(60, 180), taper=g.uniform(0, 1)) for _ in range(n)]


@pytest.fixture(scope="module")
def shape_cam() -> SyntheticCamera:
    return SyntheticCamera(shape_camera_config())


@pytest.fixture(scope="module")
def wide_cam() -> SyntheticCamera:
    return SyntheticCamera()


# -- deterministic content: identical without noise ------------------------------------------------
@pytest.mark.parametrize(
    "imaging",
    [
        NOISE_OFF,
        ImagingConfig(noise_sigma=0.0, blur_sigma_px=0.0),
        ImagingConfig(noise_sigma=0.0, blur_sigma_px=1.3),
        ImagingConfig(noise_sigma=0.0, gain=0.8, offset=7.5),
        ImagingConfig(noise_sigma=0.0, flicker_amplitude=0.2, flicker_hz=1.0),
    ],
    ids=["default", "no-blur", "blur-1.3", "gain-offset", "flicker"],
)
def test_noiseless_frames_identical_to_reference(shape_cam, wide_cam, imaging):
    for cam, edges in ((shape_cam, _shape_edges(4)), (wide_cam, _wide_edges(4))):
        ref = ReferenceCamera(cam)
        for i, edge in enumerate(edges):
            finger = _finger(edge, 0.7) if i % 2 else None
            t = 0.1 + 0.37 * i
            new = cam.render(edge, t, np.random.default_rng(0), finger, imaging)
            old = ref.render(edge, t, np.random.default_rng(0), finger, imaging)
            assert new.dtype == np.uint8 and new.shape == old.shape
            assert np.array_equal(new, old)  # max abs difference 0


def test_markers_on_the_frame_border_or_overlapping_identical(wide_cam):
    # markers cut by the frame border (the one-by-one path) and markers that overlap
    edge = np.array([[0.0, 0.03], [0.05, 0.2], [0.30, 0.36]])  # the free end leaves the frame
    ref = ReferenceCamera(wide_cam)
    a = wide_cam.render(edge, 0.0, np.random.default_rng(0), None, NOISE_OFF)
    b = ref.render(edge, 0.0, np.random.default_rng(0), None, NOISE_OFF)
    assert wide_cam.marker_truth(edge).visible.min() < 1.0
    assert np.array_equal(a, b)
    crowded = SyntheticCamera(dataclasses.replace(CameraConfig(), n_markers=40))
    edge = bent_edge(0.22, 100.0, 120.0)
    a = crowded.render(edge, 0.0, np.random.default_rng(0), _finger(edge), NOISE_OFF)
    b = ReferenceCamera(crowded).render(edge, 0.0, np.random.default_rng(0), _finger(edge), NOISE_OFF)
    assert np.array_equal(a, b)


needs_render = pytest.mark.skipif(camera_module._render is None, reason="qpflip.sim._render was not built")


def test_the_compiled_compositor_is_built_where_ci_requires_it():
    """.ci/run sets QPFLIP_REQUIRE_KERNEL=1: the camera's compiled discs must have built there."""
    if os.environ.get("QPFLIP_REQUIRE_KERNEL") != "1":
        pytest.skip("QPFLIP_REQUIRE_KERNEL is not set (only .ci/run requires the compiled modules)")
    assert camera_module._render is not None, "qpflip.sim._render did not build: see pip's build output"


@needs_render
def test_compiled_discs_give_the_numpy_paths_pixels_on_random_scenes():
    # 60 random scenes: marker radii from 0.3 to 25 px (sub-pixel discs, whose inner shortcut is
    # off, up to patches of 56 px), colours with fractional values, centres anywhere in a pixel,
    # both cameras, with and without a finger, blur on and off.
    g = np.random.default_rng(11)
    compiled_discs = 0
    for k in range(60):
        base = shape_camera_config() if k % 2 else CameraConfig()
        config = dataclasses.replace(
            base,
            marker_radius_m=base.marker_radius_m * g.uniform(0.1, 2.5),
            marker_bgr=tuple(float(c) for c in g.uniform(0, 255, 3).round(2)),  # type: ignore[arg-type]
            n_markers=int(g.integers(2, 9)),
        )
        fast, slow = SyntheticCamera(config), SyntheticCamera(config, compiled=False)
        edge = (_shape_edges(1, seed=k) if k % 2 else _wide_edges(1, seed=k))[0]
        finger = _finger(edge, g.uniform(0.2, 0.9)) if k % 3 else None
        imaging = ImagingConfig(noise_sigma=0.0, blur_sigma_px=float(g.choice([0.0, 0.7])))
        a = fast.render(edge, 0.0, np.random.default_rng(0), finger, imaging)
        b = slow.render(edge, 0.0, np.random.default_rng(0), finger, imaging)
        assert np.array_equal(a, b), f"scene {k}"
        img = fast._background.copy()
        calls = []
        real = camera_module._render.composite_discs
        camera_module._render.composite_discs = lambda *args: calls.append(1) or real(*args)
        try:
            fast._draw_markers(img, edge)
        finally:
            camera_module._render.composite_discs = real
        compiled_discs += len(calls)
    assert compiled_discs >= 40  # most scenes took the compiled call (the rest: cut or overlapping)


@needs_render
def test_compiled_discs_refuse_bad_arguments_without_writing():
    img = np.zeros((40, 50, 3), np.uint8)
    composite = camera_module._render.composite_discs
    good = (img, [5], [6], 12, [11.3], [12.1], [4.0], [40.0, 40.0, 215.0])
    composite(*good)
    assert img[12, 11].tolist() == [40, 40, 215] and img[0, 0].tolist() == [0, 0, 0]
    cases = [
        ((img, [45], [6], 12, [51.0], [12.0], [4.0], [1.0, 1.0, 1.0]), ValueError, "not inside"),
        ((img, [5], [6], 12, [math.nan], [12.0], [4.0], [1.0, 1.0, 1.0]), ValueError, "finite"),
        ((img, [5], [6], 12, [11.0], [12.0], [4.0], [1.0, 1.0, 300.0]), ValueError, "colour"),
        ((img, [5, 6], [6], 12, [11.0], [12.0], [4.0], [1.0, 1.0, 1.0]), ValueError, "y0 must hold 2"),
        ((img.astype(np.float32), [5], [6], 12, [11.0], [12.0], [4.0], [1.0] * 3), ValueError, "uint8"),
        ((img[:, :, :2].copy(), [5], [6], 12, [11.0], [12.0], [4.0], [1.0] * 3), ValueError, "uint8"),
        ((img[:, ::2], [5], [6], 12, [11.0], [12.0], [4.0], [1.0] * 3), TypeError, "C-contiguous"),
    ]
    before = img.copy()
    for args, error, match in cases:
        with pytest.raises(error, match=match):
            composite(*args)
    assert np.array_equal(img, before)


# -- noise statistics ------------------------------------------------------------------------------
def _residuals(render, edge, finger, imaging, seed, n=N_FRAMES):
    """``frame - noiseless frame`` (float32) for n consecutive frames from one generator."""
    clean = render(edge, 0.0, np.random.default_rng(0), finger, dataclasses.replace(imaging, noise_sigma=0.0))
    rng = np.random.default_rng(seed)
    for _ in range(n):
        yield render(edge, 0.0, rng, finger, imaging).astype(np.float32) - clean


def _corr(a: np.ndarray, b: np.ndarray) -> float:
    a, b = a - a.mean(), b - b.mean()
    return float(
        abs(np.vdot(a.ravel(), b.ravel()))
        / math.sqrt(np.vdot(a.ravel(), a.ravel()) * np.vdot(b.ravel(), b.ravel()))
    )


def _noise_stats(residuals) -> dict:
    s1 = s2 = prev = None
    corr: dict[str, list[float]] = {"x": [], "y": [], "channel": [], "frame": [], "shifted": []}
    hist = np.zeros(33)
    same = []
    n = 0
    for r in residuals:
        n += 1
        s1 = r.copy() if s1 is None else s1 + r
        s2 = r * r if s2 is None else s2 + r * r
        corr["x"].append(_corr(r[:, :-1], r[:, 1:]))
        corr["y"].append(_corr(r[:-1], r[1:]))
        corr["channel"].append(_corr(r[..., 0], r[..., 1]))
        hist += np.bincount(np.clip(r.ravel().astype(np.int64) + 16, 0, 32), minlength=33)
        if prev is not None:
            corr["frame"].append(_corr(prev, r))
            same.append(float(np.mean(prev == r)))
            # the previous frame's noise moved by up to 2 px in x and y (a near-aligned copy), on
            # a 200 x 200 patch in each of three bands of rows
            corr["shifted"].append(
                max(
                    _corr(prev[y + dy : y + 200 + dy, 200 + dx : 400 + dx], r[y : y + 200, 200:400])
                    for y in (10, 140, 270)
                    for dy in range(-2, 3)
                    for dx in range(-2, 3)
                )
            )
        prev = r
    assert s1 is not None and s2 is not None
    mean = s1 / n
    var = (s2 - n * mean * mean) / (n - 1)
    return {
        "mean": float(mean.mean()),
        "std": float(np.sqrt((s2 / n).mean())),
        "pixel_mean_spread": float(mean.std()),  # sigma / sqrt(n) for independent frames
        "pixel_var": float(var.mean()),
        "pixel_var_spread": float(var.std()),
        "corr_x": max(corr["x"]),
        "corr_y": max(corr["y"]),
        "corr_channel": max(corr["channel"]),
        "corr_frame": max(corr["frame"]),
        "corr_shifted": max(corr["shifted"]),
        "same_value": float(np.mean(same)),
        "hist": hist / hist.sum(),
    }


def _rounded_gaussian(sigma: float) -> np.ndarray:
    """P(round(sigma n) = k), k = -16..16, n standard normal."""
    k = np.arange(-16, 17)
    cdf = np.array([0.5 * (1.0 + math.erf(x / (sigma * math.sqrt(2.0)))) for x in np.r_[k - 0.5, 16.5]])
    return np.diff(cdf)


@pytest.mark.parametrize(
    "imaging", [ImagingConfig(), ImagingConfig(gain=0.9, offset=3.3)], ids=["default", "lit"]
)
def test_noise_statistics_unchanged(shape_cam, imaging):
    edges = _shape_edges(1, seed=3)
    edge, finger = edges[0], _finger(edges[0], 0.8)
    ref = ReferenceCamera(shape_cam)
    new = _noise_stats(_residuals(shape_cam.render, edge, finger, imaging, seed=11))
    old = _noise_stats(_residuals(ref.render, edge, finger, imaging, seed=11))
    sigma = imaging.noise_sigma
    # sampling error of a statistic over 16 x 921,600 samples: mean 5e-4, std 4e-4 grey levels
    assert new["mean"] == pytest.approx(old["mean"], abs=0.005)  # not 0 when x is fractional
    assert new["std"] == pytest.approx(old["std"], abs=0.005)
    if imaging.gain == 1.0 and imaging.offset == 0.0:  # integer pixels: the rounded Gaussian
        assert abs(new["mean"]) < 0.005
        assert new["std"] == pytest.approx(math.sqrt(sigma**2 + 1 / 12), abs=0.005)
        assert np.abs(new["hist"] - _rounded_gaussian(sigma)).sum() < 0.004  # total variation x 2
    assert np.abs(new["hist"] - old["hist"]).sum() < 0.006
    # per pixel over the 16 frames: mean ~ sigma / sqrt(16), variance ~ sigma^2 (its spread ~37 %)
    assert new["pixel_mean_spread"] == pytest.approx(old["pixel_mean_spread"], rel=0.01)
    assert new["pixel_var"] == pytest.approx(old["pixel_var"], rel=0.01)
    assert new["pixel_var_spread"] == pytest.approx(old["pixel_var_spread"], rel=0.03)
    # no correlation between neighbours, channels or consecutive frames beyond the reference's
    # (1 / sqrt(N) = 1e-3 a frame, 1.8e-3 between two channels: the largest of 16 frames ~4e-3;
    # with fractional lighting the residual's mean, x - round(x), follows the image, so
    # neighbours correlate by ~0.02 in both)
    for key in ("corr_x", "corr_y", "corr_channel", "corr_frame"):
        assert new[key] < old[key] + 0.004, key
        if imaging.gain == 1.0 and imaging.offset == 0.0:
            assert new[key] < 0.008, key
    # nor between a frame and the previous one moved by <= 2 px: 1 / sqrt(N) ~ 3e-3 on a patch,
    # the largest of 75 x 15 such ~0.011 for independent noise; a copied patch would give 1
    # (fractional lighting: ~0.03 in both, from the residual's mean as above)
    assert new["corr_shifted"] < old["corr_shifted"] + 0.01
    if imaging.gain == 1.0 and imaging.offset == 0.0:
        assert new["corr_shifted"] < 0.02 and old["corr_shifted"] < 0.02
    # consecutive frames repeat a pixel's noise value only as often as independent draws do
    assert new["same_value"] == pytest.approx(old["same_value"], abs=0.002)


def test_integer_and_float_noise_paths_agree(wide_cam):
    # gain 1 + 1e-12 is 1.0 in float32: the float path then adds the same pool samples to the
    # same integer pixels; the two differ only where x + sigma n rounds on a float32 tie
    edge = _wide_edges(1, seed=2)[0]
    a = wide_cam.render(edge, 0.0, np.random.default_rng(5), _finger(edge))
    b = wide_cam.render(edge, 0.0, np.random.default_rng(5), _finger(edge), ImagingConfig(gain=1.0 + 1e-12))
    diff = np.abs(a.astype(int) - b)
    assert diff.max() <= 1 and np.count_nonzero(diff) < 100  # of 921,600 values


def test_noise_depends_on_the_generator_alone(shape_cam):
    edge = _shape_edges(1)[0]
    fresh = SyntheticCamera(shape_camera_config())
    for _ in range(3):  # a used camera renders the same frame as a fresh one from the same state
        shape_cam.render(edge, 0.0, np.random.default_rng(99))
    assert np.array_equal(
        shape_cam.render(edge, 0.0, np.random.default_rng(1)),
        fresh.render(edge, 0.0, np.random.default_rng(1)),
    )
    rng = np.random.default_rng(1)
    assert not np.array_equal(shape_cam.render(edge, 0.0, rng), shape_cam.render(edge, 0.0, rng))


def test_noise_pool_is_read_only():
    pool = camera_module._normal_pool()
    up, down = camera_module._rounded_pool(2.0)
    for arr in (pool, up, down):
        with pytest.raises(ValueError, match="read-only"):
            arr[0] = 0


# -- what the vision sees --------------------------------------------------------------------------
@pytest.mark.parametrize("which", ["shape", "wide"])
def test_markers_measure_the_same_theta_and_x_c(shape_cam, wide_cam, which):
    cam, edges = (
        (shape_cam, _shape_edges(4, seed=5)) if which == "shape" else (wide_cam, _wide_edges(4, seed=5))
    )
    ref = ReferenceCamera(cam)
    est = ShapeEstimator(VisionConfig(markers=MarkerConfig(spine_end=cam.spine_pixel())))
    for k, edge in enumerate(edges):
        finger = _finger(edge, 0.9, 0.004) if k % 2 else None
        got = {}
        for name, render in (("new", cam.render), ("old", ref.render)):
            rng = np.random.default_rng(k)
            feats = [est.measure(render(edge, 0.0, rng, finger))[1] for _ in range(12)]
            assert all(f.ok for f in feats)
            got[name] = np.array([[f.theta_deg, f.x_c_px] for f in feats])
        # 12 frames each: the means must agree within 4 standard errors of their difference
        # (per-frame spread 0.03-0.15 deg and 0.04-0.15 px on these shapes, so within ~0.2 deg, px)
        se = np.sqrt((got["new"].var(0, ddof=1) + got["old"].var(0, ddof=1)) / 12)
        assert np.all(se < 0.06)
        assert np.all(np.abs(got["new"].mean(0) - got["old"].mean(0)) < 4 * se + 0.01)
        # and no single new frame is off the reference's mean by more than 0.5 deg or px
        assert np.all(np.abs(got["new"] - got["old"].mean(0)) < 0.5)
