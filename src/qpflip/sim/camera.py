"""Synthetic pinhole camera viewing the page's cross-section along the spine (paper sec. IV).

World frame W (docs/design.md sec. 2): spine along x_W at y_W = 0, the page lies along +y_W, z_W up.
The camera sits in front of the page edge nearest to it (the plane x_W = ``edge_x_m``) and
looks back along -x_W, so image right is +y_W (the spine end is on the left) and image up is +z_W.

Each frame shows a static background (wall, table, the open book's page block), the lifted
page's edge as a line, and ``n_markers`` round red markers -- the paper's data points 0-6 --
at equal arc-length fractions of the edge, **both ends included** (marker 0 sits on the spine,
marker 6 at the free edge). A finger silhouette, when given, is drawn in front of everything.
Then come optics blur, lighting gain/offset and Gaussian sensor noise, its realisation chosen by
a caller-seeded ``numpy.random.Generator``. :meth:`SyntheticCamera.marker_truth` returns the
exact projected marker centres and how much of each marker is visible, so detectors can be tested
against it.

Sensor noise (issue 15). Each pixel and channel gets ``sigma n`` with ``n`` standard normal, as
before, but the samples are no longer drawn afresh for every frame (921,600 normals cost ~15 ms):
they come from a pool of ``_POOL_SIZE`` standard normals built once per process from a fixed seed
(standardised to mean 0, std 1). A frame is cut into ``_NOISE_BANDS`` bands of rows, and each band
takes a contiguous run of the pool at an offset drawn from the caller's generator, so a frame's
noise is a function of that generator alone. Within a frame every sample is a different pool
entry (i.i.d.); from frame to frame the offsets are independent, so a pixel's noise is
uncorrelated between frames. What is given up: a band's pattern is a run of the pool and
recurs elsewhere, shifted, in other frames (two frames share a band at a shift within a few
pixels with probability ~1e-4); the vision measures each frame alone and cannot tell
(``tests/test_camera_render.py``). With the default lighting (gain 1, offset 0) the pool is used
rounded, as saturating uint8 additions; otherwise ``gain v + sigma n + offset`` is rounded in
float32. Without noise the frames are those of the renderer before, pixel for pixel.
"""

from __future__ import annotations

import functools
import math

import cv2
import numpy as np

from qpflip.errors import ConfigError, ShapeError
from qpflip.sim.camera_config import CameraConfig, FrameClock, ImagingConfig, MarkerTruth

try:  # the marker discs compiled (sim/_render.c); optional: the numpy path gives the same pixels
    from qpflip.sim import _render
except ImportError:  # pragma: no cover - where the C build failed
    _render = None  # type: ignore[assignment]

_SHIFT = 4  # fractional bits for sub-pixel cv2 drawing
_SCALE = float(1 << _SHIFT)

_POOL_SIZE = 1 << 21
"""Samples in the sensor-noise pool (float32 standard normals, ~8 MB; see :func:`_normal_pool`)."""
_POOL_SEED = 15
"""Seed of the pool: fixed, so that a frame's noise is a function of the caller's generator alone."""
_NOISE_BANDS = 8
"""Bands of rows per frame, each taking its noise from the pool at its own random offset."""


@functools.cache
def _normal_pool() -> np.ndarray:
    """The read-only pool of ``_POOL_SIZE`` i.i.d. float32 standard normals behind the sensor noise.

    Built once per process (~0.1-0.5 s on this VM) from a fixed seed, like the elastica tables: drawing
    640 x 480 x 3 fresh normals cost ~15 ms a frame, while an offset into the pool costs nothing.
    """
    pool = np.random.default_rng(_POOL_SEED).standard_normal(_POOL_SIZE, dtype=np.float32)
    mean, std = pool.mean(dtype=np.float64), pool.std(dtype=np.float64)
    pool -= np.float32(mean)  # the sample's mean 0 and std 1 (to float32 rounding)
    pool *= np.float32(1.0 / std)
    pool.flags.writeable = False
    return pool


@functools.lru_cache(maxsize=8)
def _rounded_pool(sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """The pool scaled by ``sigma`` and rounded, split into its positive and negative parts as
    uint8 (each saturated at 255): ``clip(v + k) = (v +sat k+) -sat k-`` for a uint8 ``v``."""
    k = np.rint(_normal_pool() * np.float32(sigma))  # round half to even, as np.round
    up = np.clip(k, 0.0, 255.0).astype(np.uint8)
    down = np.clip(-k, 0.0, 255.0).astype(np.uint8)
    up.flags.writeable = False
    down.flags.writeable = False
    return up, down


def _as_yz(points: np.ndarray, name: str, min_len: int) -> np.ndarray:
    arr = np.asarray(points, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] < min_len:
        raise ShapeError(
            f"{name} must be an (N, 2) array of (y, z) world points [m] with N >= {min_len}; "
            f"got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise ShapeError(f"{name} contains NaN or inf; pass finite (y, z) points [m]")
    return arr


def _look_at(position: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Rotation world -> camera (rows: camera x right, y down, z forward)."""
    z = target - position
    if np.linalg.norm(z) < 1e-9:
        raise ConfigError("camera position_m and target_m coincide; move the target")
    z = z / np.linalg.norm(z)
    x = np.cross(-up, z)
    if np.linalg.norm(x) < 1e-9:
        raise ConfigError("camera 'up' is parallel to the viewing direction; choose another up")
    x = x / np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z])


def _disc_coverage(
    centre: np.ndarray, radius: float, shape: tuple[int, int]
) -> tuple[slice, slice, np.ndarray, float]:
    """Anti-aliased coverage of a disc on its pixel patch, clipped to the frame."""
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


def _overlap(x0: list[int], y0: list[int], size: int) -> bool:
    """Whether any two ``size`` x ``size`` squares with corners (x0, y0) [px] share a pixel."""
    n = len(x0)
    return any(
        abs(x0[i] - x0[j]) < size and abs(y0[i] - y0[j]) < size for i in range(n) for j in range(i + 1, n)
    )


def _fixed(px: np.ndarray) -> np.ndarray:
    """Pixel coordinates to cv2's fixed-point int32 points for sub-pixel drawing."""
    return np.round(px * _SCALE).astype(np.int32).reshape(-1, 1, 2)


def marker_points(
    edge_yz: np.ndarray, n_markers: int, arc_m: tuple[float, float] | None = None
) -> np.ndarray:
    """(n_markers, 2) points at equal arc-length steps along the edge: from its start to its end,
    or from arc length ``arc_m[0]`` to ``arc_m[1]`` [m] from the spine (markers stuck on the part
    of the edge that the finger shapes; clipped to the edge's length)."""
    edge = _as_yz(edge_yz, "edge_yz", 2)
    seg = np.hypot(*np.diff(edge, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 0.0:
        raise ShapeError("edge_yz has zero length; pass distinct points from spine to free edge")
    start, end = (0.0, s[-1]) if arc_m is None else (min(arc_m[0], s[-1]), min(arc_m[1], s[-1]))
    targets = np.linspace(start, end, n_markers)
    return np.column_stack([np.interp(targets, s, edge[:, 0]), np.interp(targets, s, edge[:, 1])])


class SyntheticCamera:
    """Renders 30 fps BGR frames of the page edge, its markers and the finger."""

    def __init__(
        self, config: CameraConfig | None = None, imaging: ImagingConfig | None = None, compiled: bool = True
    ):
        """Args:
        config: Intrinsics, pose, scene and markers. imaging: Blur, lighting and noise.
        compiled: Composite the marker discs with the compiled ``qpflip.sim._render`` where it
            was built (the same pixels as the numpy path, which ``False`` forces).
        """
        self.compiled = compiled
        self.config = config or CameraConfig()
        self.imaging = imaging or ImagingConfig()
        c = self.config
        if c.n_markers < 2 or c.width <= 0 or c.height <= 0 or c.fps <= 0:
            raise ConfigError("CameraConfig needs n_markers >= 2, a positive frame size and fps")
        arc = c.marker_arc_m
        if arc is not None and not (len(arc) == 2 and 0.0 <= arc[0] < arc[1]):
            raise ConfigError(f"marker_arc_m must be (start, end) with 0 <= start < end [m], got {arc}")
        self._pos = np.asarray(c.position_m, float)
        self._rot = _look_at(self._pos, np.asarray(c.target_m, float), np.asarray(c.up, float))
        self._focal = np.array([c.fx, c.fy])
        self._centre = np.array([c.cx, c.cy])
        self.clock = FrameClock(c.fps)
        self._background = self._render_background()
        rows = max(1, min(-(-c.height // _NOISE_BANDS), _POOL_SIZE // (4 * 3 * c.width)))
        self._bands = [(r, min(r + rows, c.height)) for r in range(0, c.height, rows)]
        self._band_len = rows * c.width * 3
        if self._band_len > _POOL_SIZE // 4:
            raise ConfigError(f"CameraConfig width {c.width} px is too large for the noise pool")

    def project(self, points_w: np.ndarray) -> np.ndarray:
        """Project (N, 3) world points [m] to (N, 2) pixels (x, y)."""
        return self._project(points_w)[0]

    def _project(self, points_w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixels (N, 2) and depths (N,) [m] along the optical axis."""
        pts = np.asarray(points_w, dtype=float).reshape(-1, 3)
        cam = (pts - self._pos) @ self._rot.T
        if np.any(cam[:, 2] <= 1e-6):
            raise ShapeError("a point lies behind the camera; check CameraConfig.position_m")
        px = cam[:, :2] * self._focal / cam[:, 2:] + self._centre  # fx x / z + cx, fy y / z + cy
        return px, cam[:, 2]

    def project_yz(self, yz: np.ndarray) -> np.ndarray:
        """Project (N, 2) (y, z) points of the edge plane x = edge_x_m to (N, 2) pixels."""
        return self._project_yz(yz)[0]

    def _project_yz(self, yz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        yz = np.asarray(yz, dtype=float).reshape(-1, 2)
        return self._project(np.column_stack([np.full(len(yz), self.config.edge_x_m), yz]))

    def spine_pixel(self) -> tuple[float, float]:
        """Pixel (x, y) of the spine on the book's top surface (for ``MarkerConfig.spine_end``)."""
        x, y = self.project_yz(np.array([[0.0, self.config.book_top_z_m]]))[0]
        return float(x), float(y)

    def _markers(self, edge_yz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Marker centres (n, 2) [px] and radii (n,) [px]: discs drawn as circles of radius
        f r / depth (exact when the camera looks along x_W, as by default)."""
        px, depth = self._project_yz(marker_points(edge_yz, self.config.n_markers, self.config.marker_arc_m))
        f = math.sqrt(self.config.fx * self.config.fy)
        return px, self.config.marker_radius_m * f / depth

    def marker_truth(self, edge_yz: np.ndarray, finger_yz: np.ndarray | None = None) -> MarkerTruth:
        """Exact projected marker centres (spine first) and their visible fractions."""
        px, radii = self._markers(edge_yz)
        shape = (self.config.height, self.config.width)
        finger = self._finger_mask(finger_yz)
        visible = np.empty(len(px))
        for i, (centre, r) in enumerate(zip(px, radii)):
            ys, xs, cov, total = _disc_coverage(centre, r, shape)
            hidden = finger[ys, xs] if finger is not None else 0.0
            visible[i] = float((cov * (1.0 - hidden)).sum()) / total
        return MarkerTruth(px, visible, float(np.mean(radii)))

    def frame_due(self, t: float) -> bool:
        """True once per 1/fps slot of simulated time [s]; render a frame when it is."""
        return self.clock.due(t)

    def render(
        self,
        edge_yz: np.ndarray,
        t: float,
        rng: np.random.Generator,
        finger_yz: np.ndarray | None = None,
        imaging: ImagingConfig | None = None,
    ) -> np.ndarray:
        """Render one (height, width, 3) BGR uint8 frame at time ``t`` [s].

        The same as ``develop(edge_yz, t, noise_starts(rng, imaging), finger_yz, imaging)``.

        Args:
            edge_yz: (N, 2) page-edge points (y, z) [m] from the spine to the free edge.
            t: Simulated time [s] (drives lighting flicker).
            rng: Seeded generator for the sensor noise.
            finger_yz: Optional (M, 2) finger silhouette polygon (y, z) [m], drawn in front.
            imaging: Optional override of the camera's :class:`ImagingConfig`.
        """
        return self.develop(edge_yz, t, self.noise_starts(rng, imaging), finger_yz, imaging)

    def noise_starts(
        self, rng: np.random.Generator, imaging: ImagingConfig | None = None
    ) -> np.ndarray | None:
        """What a frame draws from ``rng``: the offsets into the noise pool of its bands of rows
        (None, drawing nothing, when the imaging has no noise).

        A frame's noise is a function of these alone, so a frame can be taken now (the draw,
        which keeps the generator's stream in step) and its pixels made later, or never, by
        :meth:`develop` (the simulator renders only the frames that are looked at).
        """
        if (imaging or self.imaging).noise_sigma <= 0.0:
            return None
        return rng.integers(0, _POOL_SIZE - self._band_len + 1, size=len(self._bands))

    def develop(
        self,
        edge_yz: np.ndarray,
        t: float,
        noise_starts: np.ndarray | None,
        finger_yz: np.ndarray | None = None,
        imaging: ImagingConfig | None = None,
    ) -> np.ndarray:
        """The pixels of the frame taken at ``t`` [s] whose noise offsets are ``noise_starts``
        (:meth:`noise_starts`; arguments otherwise as :meth:`render`).

        Raises:
            ShapeError: bad ``edge_yz`` / ``finger_yz``.
            ValueError: ``noise_starts`` is None while the imaging has noise, or has the wrong
                length.
        """
        c, im = self.config, imaging or self.imaging
        if im.noise_sigma > 0.0 and (noise_starts is None or len(noise_starts) != len(self._bands)):
            raise ValueError(
                f"this imaging has noise: pass the {len(self._bands)} offsets of noise_starts(rng), "
                f"got {noise_starts!r}"
            )
        edge = _as_yz(edge_yz, "edge_yz", 2)
        finger = None if finger_yz is None else _as_yz(finger_yz, "finger_yz", 3)
        img = self._background.copy()
        cv2.polylines(
            img, [_fixed(self.project_yz(edge))], False, c.edge_bgr, c.edge_thickness_px, cv2.LINE_AA, _SHIFT
        )
        self._draw_markers(img, edge)
        if finger is not None:
            cv2.fillPoly(img, [_fixed(self.project_yz(finger))], c.finger_bgr, cv2.LINE_AA, _SHIFT)
        if im.blur_sigma_px > 0.0:
            img = cv2.GaussianBlur(img, (0, 0), im.blur_sigma_px)
        gain = im.gain * (1.0 + im.flicker_amplitude * math.sin(2.0 * math.pi * im.flicker_hz * t))
        return self._expose(img, gain, im.offset, im.noise_sigma, noise_starts)

    def _draw_markers(self, img: np.ndarray, edge: np.ndarray) -> None:
        """Composite the anti-aliased marker discs into ``img`` (in place).

        All discs in one set of array operations on equal square patches (each the largest
        disc's patch of :func:`_disc_coverage`; the extra pixels have zero coverage and keep
        their value exactly) when the patches lie inside the frame and do not overlap, or in one
        compiled call (``qpflip.sim._render``, the same arithmetic element by element); else one
        disc after the other. All give the same pixels.
        """
        colour = np.asarray(self.config.marker_bgr, np.float32)
        px, radii = self._markers(edge)
        # Patch corners on floats (the same floor / ceil of the same float64 sums as on arrays).
        x0l, y0l, size = [], [], 0
        for (u, v), r in zip(px.tolist(), radii.tolist()):
            x, y = math.floor(u - r - 2), math.floor(v - r - 2)
            x0l.append(x)
            y0l.append(y)
            size = max(size, math.ceil(u + r + 2) + 1 - x, math.ceil(v + r + 2) + 1 - y)
        h, w = img.shape[:2]
        inside = min(x0l) >= 0 and min(y0l) >= 0 and max(x0l) + size <= w and max(y0l) + size <= h
        if inside and not _overlap(x0l, y0l, size):
            if self.compiled and _render is not None and img.flags.c_contiguous:
                u, v = px.T.tolist()
                _render.composite_discs(img, x0l, y0l, size, u, v, radii.tolist(), colour.tolist())
                return
            n = len(x0l)
            steps = np.arange(size, dtype=np.float32)
            dx = (np.array(x0l, np.float64)[:, None] + steps)[:, None, :] - px[:, 0, None, None]
            dy = (np.array(y0l, np.float64)[:, None] + steps)[:, :, None] - px[:, 1, None, None]
            a = np.clip((radii + 0.5)[:, None, None] - np.hypot(dx, dy), 0.0, 1.0)
            # Channels interleaved along one contiguous axis (n, size, 3 size): the same products
            # and sums per element as the (n, size, size, 3) broadcast, ~1.5x faster.
            a3 = np.repeat(a.reshape(n, size, size), 3, axis=2)
            boxes = [(slice(y, y + size), slice(x, x + size)) for x, y in zip(x0l, y0l)]
            blend = np.stack([img[b] for b in boxes]).reshape(n, size, 3 * size).astype(np.float64)
            blend *= 1.0 - a3
            blend += np.tile(colour.astype(np.float64), size) * a3
            blended = np.round(blend, out=blend).astype(np.uint8).reshape(n, size, size, 3)
            for b, values in zip(boxes, blended):
                img[b] = values
            return
        for centre, r in zip(px, radii):
            ys, xs, cov, _ = _disc_coverage(centre, r, img.shape[:2])
            patch = img[ys, xs].astype(np.float32)
            a = cov[..., None]
            img[ys, xs] = np.round(patch * (1.0 - a) + colour * a).astype(np.uint8)

    def _expose(
        self, img: np.ndarray, gain: float, offset: float, sigma: float, starts: np.ndarray | None
    ) -> np.ndarray:
        """Lighting ``gain img + offset``, sensor noise, rounding and clipping to uint8.

        ``img`` is this frame's own (blurred) buffer and may be overwritten. The noise of each band
        of rows is a run of the shared pool (:func:`_normal_pool`) at its offset in ``starts``
        (:meth:`noise_starts`; unused when ``sigma`` is 0).
        """
        identity = gain == 1.0 and offset == 0.0
        if sigma <= 0.0:
            if identity:
                return img
            lut = np.arange(256, dtype=np.float32) * np.float32(gain) + np.float32(offset)
            return cv2.LUT(img, np.clip(lut, 0.0, 255.0).round().astype(np.uint8))
        assert starts is not None  # (develop checks it)
        if identity:  # out = clip(img + round(sigma n)): two saturating uint8 passes, exact
            up, down = _rounded_pool(float(sigma))
            for (r0, r1), o in zip(self._bands, starts):
                band = img[r0:r1]
                n = band.size
                cv2.add(band, up[o : o + n].reshape(band.shape), dst=band)
                cv2.subtract(band, down[o : o + n].reshape(band.shape), dst=band)
            return img
        # gain v + sigma n + offset by cv2 in one pass per band, rounded half to even and
        # saturated (as np.clip + np.round); the sum is formed in another order than the float32
        # one before, so a pixel can differ by 1 where the sum lands on a rounding tie (~1e-5)
        pool = _normal_pool()
        for (r0, r1), o in zip(self._bands, starts):
            band = img[r0:r1]
            noise = pool[o : o + band.size].reshape(band.shape)
            cv2.addWeighted(band, gain, noise, float(sigma), offset, dst=band, dtype=cv2.CV_8U)
        return img

    def _finger_mask(self, finger_yz: np.ndarray | None) -> np.ndarray | None:
        if finger_yz is None:
            return None
        mask = np.zeros((self.config.height, self.config.width), np.uint8)
        poly = _fixed(self.project_yz(_as_yz(finger_yz, "finger_yz", 3)))
        cv2.fillPoly(mask, [poly], 255, cv2.LINE_AA, _SHIFT)
        return mask.astype(np.float32) / 255.0

    def _render_background(self) -> np.ndarray:
        c = self.config
        img = np.empty((c.height, c.width, 3), np.uint8)
        shade = np.linspace(0.8, 1.1, c.height, dtype=np.float32)[:, None, None]
        img[:] = np.clip(np.asarray(c.wall_bgr, np.float32) * shade, 0, 255).astype(np.uint8)
        horizon = float(self.project_yz(np.array([[0.0, c.table_z_m]]))[0, 1])
        img[max(math.ceil(horizon), 0) :] = c.table_bgr
        w = c.book_half_width_m
        block = [[-w, c.table_z_m], [w, c.table_z_m], [w, c.book_top_z_m], [-w, c.book_top_z_m]]
        cv2.fillPoly(img, [_fixed(self.project_yz(np.array(block)))], c.book_bgr, cv2.LINE_AA, _SHIFT)
        return img


def bent_edge(
    length_m: float = 0.22,
    start_deg: float = 90.0,
    turn_deg: float = 180.0,
    *,
    taper: float = 0.0,
    root_yz: tuple[float, float] = (0.0, 0.03),
    n: int = 400,
) -> np.ndarray:
    """An elastica-like page edge: (n, 2) (y, z) points [m] from the spine to the free edge.

    Curvature falls from the spine to the free edge as kappa(s) ~ (1 - s/L)^taper: taper = 0
    is a circular arc (the elastica under a pure bending moment), taper = 1 a cantilever
    loaded at its tip (moment, hence curvature, linear in the distance to the tip). The
    tangent angle (from +y_W toward +z_W) is psi(s) = start - turn (1 - (1 - s/L)^(taper + 1)):
    the edge leaves the spine at
    ``start_deg`` and has turned by ``turn_deg`` (clockwise, toward +y) at the free edge.
    A demo/test input for the camera; the page model in ``qpflip.sim`` produces real ones.
    """
    if length_m <= 0.0 or n < 2 or taper < 0.0:
        raise ConfigError("bent_edge needs length_m > 0, n >= 2 and taper >= 0")
    sigma = np.linspace(0.0, 1.0, n)
    psi = np.radians(start_deg - turn_deg * (1.0 - (1.0 - sigma) ** (taper + 1.0)))
    ds = length_m / (n - 1)
    d = np.column_stack([np.cos(psi), np.sin(psi)])
    steps = 0.5 * (d[1:] + d[:-1]) * ds
    return np.asarray(root_yz, float) + np.vstack([[0.0, 0.0], np.cumsum(steps, axis=0)])
