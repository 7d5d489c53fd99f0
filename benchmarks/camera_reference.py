"""The synthetic camera's renderer as it was before issue 15 (commit c385c44): the reference.

Kept out of the library, for ``tests/test_camera_render.py`` and ``benchmarks/camera_frame.py``
only: the same scene, blur, lighting and noise model, drawn on the whole frame in float32 with
fresh ``Generator.standard_normal`` noise for every pixel and channel (~20 ms a frame). The
geometry (projection, marker placement) is the library's own; the drawing, blur, lighting and
noise below are that commit's code, unchanged.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from qpflip.sim.camera import SyntheticCamera, marker_points
from qpflip.sim.camera_config import ImagingConfig

_SHIFT = 4
_SCALE = float(1 << _SHIFT)


def _fixed(px: np.ndarray) -> np.ndarray:
    return np.round(px * _SCALE).astype(np.int32).reshape(-1, 1, 2)


def _disc_coverage(
    centre: np.ndarray, radius: float, shape: tuple[int, int]
) -> tuple[slice, slice, np.ndarray, float]:
    u, v = centre
    x0, x1 = math.floor(u - radius - 2), math.ceil(u + radius + 2) + 1
    y0, y1 = math.floor(v - radius - 2), math.ceil(v + radius + 2) + 1
    xs = np.arange(x0, x1, dtype=np.float32)
    ys = np.arange(y0, y1, dtype=np.float32)
    dist = np.hypot(xs[None, :] - u, ys[:, None] - v)
    cov = np.clip(radius + 0.5 - dist, 0.0, 1.0)
    total = float(cov.sum())
    cx0, cy0 = max(x0, 0), max(y0, 0)
    cx1, cy1 = min(x1, shape[1]), min(y1, shape[0])
    if cx0 >= cx1 or cy0 >= cy1:
        return slice(0, 0), slice(0, 0), np.zeros((0, 0), np.float32), total
    cov = cov[cy0 - y0 : cy1 - y0, cx0 - x0 : cx1 - x0]
    return slice(cy0, cy1), slice(cx0, cx1), cov, total


class ReferenceCamera:
    """The pre-issue-15 ``SyntheticCamera.render`` for the scene of ``camera``."""

    def __init__(self, camera: SyntheticCamera):
        self.camera = camera
        self.config = camera.config
        self.imaging = camera.imaging
        self._background = self._render_background()

    def _markers(self, edge_yz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        c = self.config
        px, depth = self.camera._project_yz(marker_points(edge_yz, c.n_markers, c.marker_arc_m))
        f = math.sqrt(c.fx * c.fy)
        return px, c.marker_radius_m * f / depth

    def render(
        self,
        edge_yz: np.ndarray,
        t: float,
        rng: np.random.Generator,
        finger_yz: np.ndarray | None = None,
        imaging: ImagingConfig | None = None,
    ) -> np.ndarray:
        """One (height, width, 3) BGR uint8 frame, exactly as before issue 15."""
        c, im = self.config, imaging or self.imaging
        edge = np.asarray(edge_yz, dtype=float)
        img = self._background.copy()
        cv2.polylines(
            img,
            [_fixed(self.camera.project_yz(edge))],
            False,
            c.edge_bgr,
            c.edge_thickness_px,
            cv2.LINE_AA,
            _SHIFT,
        )
        colour = np.asarray(c.marker_bgr, np.float32)
        for centre, r in zip(*self._markers(edge)):
            ys, xs, cov, _ = _disc_coverage(centre, r, img.shape[:2])
            patch = img[ys, xs].astype(np.float32)
            a = cov[..., None]
            img[ys, xs] = np.round(patch * (1.0 - a) + colour * a).astype(np.uint8)
        if finger_yz is not None:
            poly = _fixed(self.camera.project_yz(np.asarray(finger_yz, dtype=float)))
            cv2.fillPoly(img, [poly], c.finger_bgr, cv2.LINE_AA, _SHIFT)
        if im.blur_sigma_px > 0.0:
            img = cv2.GaussianBlur(img, (0, 0), im.blur_sigma_px)
        gain = im.gain * (1.0 + im.flicker_amplitude * math.sin(2.0 * math.pi * im.flicker_hz * t))
        out = img.astype(np.float32) * np.float32(gain) + np.float32(im.offset)
        if im.noise_sigma > 0.0:
            out += rng.standard_normal(out.shape, dtype=np.float32) * np.float32(im.noise_sigma)
        return np.clip(out, 0.0, 255.0, out=out).round().astype(np.uint8)

    def _render_background(self) -> np.ndarray:
        c = self.config
        img = np.empty((c.height, c.width, 3), np.uint8)
        shade = np.linspace(0.8, 1.1, c.height, dtype=np.float32)[:, None, None]
        img[:] = np.clip(np.asarray(c.wall_bgr, np.float32) * shade, 0, 255).astype(np.uint8)
        horizon = float(self.camera.project_yz(np.array([[0.0, c.table_z_m]]))[0, 1])
        img[max(math.ceil(horizon), 0) :] = c.table_bgr
        w = c.book_half_width_m
        block = [[-w, c.table_z_m], [w, c.table_z_m], [w, c.book_top_z_m], [-w, c.book_top_z_m]]
        cv2.fillPoly(img, [_fixed(self.camera.project_yz(np.array(block)))], c.book_bgr, cv2.LINE_AA, _SHIFT)
        return img
