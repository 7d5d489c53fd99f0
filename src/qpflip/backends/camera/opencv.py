"""OpenCV ``VideoCapture`` sources: a device index (V4L2), a video file, or a URL (MJPEG over
HTTP, RTSP) through FFmpeg. Frames are timestamped on arrival (OpenCV gives no device time that
is comparable across backends)."""

from __future__ import annotations

import logging
import time
from typing import Any

from qpflip.backends.camera.base import CameraSource, Clock, Grab, as_bgr
from qpflip.errors import CameraError, CameraOpenError

log = logging.getLogger(__name__)


class OpenCVCamera(CameraSource):
    """A ``cv2.VideoCapture`` read by the reader thread.

    A stream that ends or fails (a dropped HTTP connection, an unplugged device) is opened again
    with back-off, so the newest frame ages meanwhile and the SafetyGuard's stale-camera check
    trips in Shape Control. A video *file* is read as fast as it decodes unless ``pace`` is set:
    to replay one at its rate use :class:`~qpflip.backends.camera.replay.ReplayCamera`.
    """

    def __init__(
        self,
        source: int | str,
        *,
        width: int | None = None,
        height: int | None = None,
        fps: float | None = None,
        open_timeout: float = 5.0,
        read_timeout: float = 2.0,
        clock: Clock = time.monotonic,
        first_frame_timeout: float = 5.0,
        reopen: bool = True,
    ) -> None:
        """Args:
        source: Device index (``0`` is ``/dev/video0``), a video file path, or a URL
            (``http://...``, ``rtsp://...``).
        width, height, fps: Requested capture format (devices only; None leaves the default).
        open_timeout, read_timeout: FFmpeg's open and read timeouts for URLs [s].
        clock, first_frame_timeout, reopen: See :class:`CameraSource`.
        """
        super().__init__(
            f"opencv:{source}", clock=clock, first_frame_timeout=first_frame_timeout, reopen=reopen
        )
        self.source = source
        self.width, self.height, self.fps = width, height, fps
        self.open_timeout, self.read_timeout = open_timeout, read_timeout
        self._cap: Any = None

    def _open(self) -> None:
        import cv2

        src = self.source
        if isinstance(src, int):
            cap = cv2.VideoCapture(src)
            what = f"camera device {src} (/dev/video{src})"
            hint = "is it plugged in, and not held by another program? (v4l2-ctl --list-devices)"
        else:
            params = [
                cv2.CAP_PROP_OPEN_TIMEOUT_MSEC,
                int(self.open_timeout * 1000),
                cv2.CAP_PROP_READ_TIMEOUT_MSEC,
                int(self.read_timeout * 1000),
            ]
            cap = cv2.VideoCapture(src, cv2.CAP_FFMPEG, params)
            is_url = "://" in src
            what = f"stream {src}" if is_url else f"video file {src}"
            hint = (
                "is the server up and the URL right (open it in a browser)?"
                if is_url
                else "does the file exist and is it a video FFmpeg reads?"
            )
        if not cap.isOpened():
            cap.release()
            raise CameraOpenError(f"OpenCV could not open {what}: {hint}")
        if isinstance(src, int):
            for prop, value in (
                (cv2.CAP_PROP_FRAME_WIDTH, self.width),
                (cv2.CAP_PROP_FRAME_HEIGHT, self.height),
                (cv2.CAP_PROP_FPS, self.fps),
            ):
                if value is not None:
                    cap.set(prop, value)
        self._cap = cap

    def _grab(self) -> Grab | None:
        cap = self._cap
        if cap is None:
            raise CameraError(f"{self.name} is not open")
        ok, image = cap.read()
        if not ok or image is None:
            raise CameraError(f"{self.name}: no frame (stream ended or failed)")
        return as_bgr(image, self.name), None, None

    def _release(self) -> None:
        cap, self._cap = self._cap, None
        if cap is not None:
            try:
                cap.release()
            except Exception as exc:
                log.debug("camera %s: release failed: %s", self.name, exc)
