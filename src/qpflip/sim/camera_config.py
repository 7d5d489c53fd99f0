"""Configuration of the synthetic camera: intrinsics, pose and scene (``CameraConfig``), the
Shape Control camera (``shape_camera_config``), image degradations (``ImagingConfig``), the
frame ground truth record (``MarkerTruth``) and the frame clock (docs/vision.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True, slots=True)
class CameraConfig:
    """Intrinsics, pose and scene of the synthetic camera.

    Intrinsics fx, fy, cx, cy [px] (pixel centres at integers); pose by ``position_m`` looking
    at ``target_m`` with ``up`` (world, [m]); the page edge lies in the plane x_W =
    ``edge_x_m``; the book block spans y_W in +-``book_half_width_m`` between ``table_z_m``
    and ``book_top_z_m``; ``n_markers`` discs of ``marker_radius_m``; colours are BGR.

    The default (RealSense-D435-like colour intrinsics at 640x480, 0.45 m in front of the
    page edge, looking along -x_W) puts the spine at (142.3, 417.7) px with 1366.7 px/m, so
    a 0.22 m page lifted up to 0.25 m high fits in the frame and its cubic control points
    land at x ~ 80-370 px, where the paper's Table II targets live (see docs/vision.md).
    """

    width: int = 640
    height: int = 480
    fx: float = 615.0
    fy: float = 615.0
    cx: float = 320.0
    cy: float = 240.0
    position_m: tuple[float, float, float] = (0.45, 0.13, 0.16)
    target_m: tuple[float, float, float] = (0.0, 0.13, 0.16)
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    edge_x_m: float = 0.0
    book_top_z_m: float = 0.03
    table_z_m: float = 0.0
    book_half_width_m: float = 0.26
    fps: float = 30.0
    n_markers: int = 7
    marker_radius_m: float = 0.004
    marker_arc_m: tuple[float, float] | None = None
    marker_bgr: tuple[int, int, int] = (40, 40, 215)
    edge_bgr: tuple[int, int, int] = (235, 240, 240)
    edge_thickness_px: int = 2
    wall_bgr: tuple[int, int, int] = (105, 85, 70)
    table_bgr: tuple[int, int, int] = (70, 95, 75)
    book_bgr: tuple[int, int, int] = (190, 212, 222)
    finger_bgr: tuple[int, int, int] = (45, 45, 50)


def shape_camera_config() -> CameraConfig:
    """The simulator's camera for Shape Control (paper sec. IV, Table II).

    A close-up of the arch the finger holds after Up: 68.3 mm in front of the page edge, looking
    along -x_W (image right = +y_W, up = +z_W), 9.0 px/mm, centred on (y, z) = (20.8, 52.2) mm;
    seven 1.2 mm markers on the page edge from 20 mm to 58 mm from the spine (the stretch
    between the spine and the pad's heel at ~60 mm, the part the finger bends). The pose is
    chosen so that the paper's two Table II targets, (183.198 deg, 780 px) and (215.0 deg,
    979 px), lie on either side of where Shape Control starts on the simulated books
    (Theta ~ 190 deg, X_c ~ 880 px): pixel values are a property of a camera, and the paper's
    camera is not known (docs/vision.md, "The Table II camera").
    """
    return CameraConfig(
        position_m=(0.0683, 0.0208, 0.0522),
        target_m=(0.0, 0.0208, 0.0522),
        marker_radius_m=0.0012,
        marker_arc_m=(0.020, 0.058),
    )


@dataclass(frozen=True, slots=True)
class ImagingConfig:
    """Image degradations: optics blur, lighting and sensor noise.

    Lighting is ``out = gain(t) * in + offset`` with ``gain(t) = gain * (1 + flicker_amplitude
    * sin(2 pi flicker_hz t))``; noise is Gaussian per pixel and channel, std ``noise_sigma``
    [grey levels], uncorrelated between pixels, channels and frames (its samples come from a
    shared pool at random offsets: see :mod:`qpflip.sim.camera`).
    """

    noise_sigma: float = 2.0
    blur_sigma_px: float = 0.7
    gain: float = 1.0
    offset: float = 0.0
    flicker_amplitude: float = 0.0
    flicker_hz: float = 0.5


@dataclass(frozen=True, slots=True)
class MarkerTruth:
    """Ground truth of one frame: projected marker centres and their visible fraction.

    Attributes:
        pixels: (n_markers, 2) projected centres (x, y) [px], spine end first; pixel centres
            are at integer coordinates (OpenCV convention).
        visible: (n_markers,) fraction of each marker's disc that is inside the frame and
            not hidden by the finger, in [0, 1].
        radius_px: Mean projected marker radius [px].
    """

    pixels: np.ndarray
    visible: np.ndarray
    radius_px: float


@dataclass(slots=True)
class FrameClock:
    """Delivers one frame per 1/fps slot of simulated time (slot k starts at k / fps)."""

    fps: float = 30.0
    last_slot: int = field(default=-1)

    def due(self, t: float) -> bool:
        """True once per slot: the first call at or after the slot's start time."""
        slot = math.floor(t * self.fps + 1e-9)
        if slot > self.last_slot:
            self.last_slot = slot
            return True
        return False

    def slot_time(self, t: float) -> float:
        """Start time [s] of the slot containing ``t`` (the frame's timestamp)."""
        return math.floor(t * self.fps + 1e-9) / self.fps
