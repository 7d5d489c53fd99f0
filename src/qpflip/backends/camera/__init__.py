"""Camera sources behind one interface (:class:`CameraSource`: newest frame + its timestamp, a
reader thread, counters): RealSense, OpenCV ``VideoCapture`` (device, file, URL), and a folder or
video replayed at a rate; ``camera_from_spec`` turns ``--camera`` strings into one
(docs/hardware.md, "Cameras")."""

from qpflip.backends.camera.base import CameraFrame, CameraSource, CameraStats, as_bgr
from qpflip.backends.camera.opencv import OpenCVCamera
from qpflip.backends.camera.realsense import RealSenseCamera
from qpflip.backends.camera.replay import ReplayCamera
from qpflip.backends.camera.spec import CameraSpec, camera_from_spec, parse_camera_spec

__all__ = [
    "CameraFrame",
    "CameraSource",
    "CameraSpec",
    "CameraStats",
    "OpenCVCamera",
    "RealSenseCamera",
    "ReplayCamera",
    "as_bgr",
    "camera_from_spec",
    "parse_camera_spec",
]
