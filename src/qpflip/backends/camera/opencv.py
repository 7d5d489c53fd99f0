"""OpenCV ``VideoCapture`` sources: a device index (V4L2), a video file, or a URL (MJPEG over
HTTP, RTSP) through FFmpeg. Frames are timestamped on arrival (OpenCV gives no device time that
is comparable across backends).

MJPEG streams and files are decoded with ``cv2.imdecode`` (libjpeg), not by FFmpeg: the capture
is switched to raw packets (``CAP_PROP_FORMAT = -1``), so each read returns the JPEG as sent.
FFmpeg's MJPEG decoder and its YUV 4:2:0 -> BGR conversion upsample the chroma without
interpolation: the edge of a saturated colour marker becomes a 2-pixel staircase (up to 47
levels from libjpeg's decoding of the same bytes), its circularity falls from ~0.88 to ~0.63-0.75,
around ``MarkerConfig.min_circularity`` (0.6), and markers drop in and out from frame to frame
(docs/hardware.md, "Why Theta oscillated on the rig"). ``decode="ffmpeg"`` restores FFmpeg's own
decoding."""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np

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
        decode: str = "imdecode",
    ) -> None:
        """Args:
        source: Device index (``0`` is ``/dev/video0``), a video file path, or a URL
            (``http://...``, ``rtsp://...``).
        width, height, fps: Requested capture format (devices only; None leaves the default).
        open_timeout, read_timeout: FFmpeg's open and read timeouts for URLs [s].
        clock, first_frame_timeout, reopen: See :class:`CameraSource`.
        decode: ``"imdecode"``: an MJPEG stream or file is read as raw JPEG packets and decoded
            with ``cv2.imdecode`` (see the module doc; other codecs and devices are decoded by
            OpenCV as before); ``"ffmpeg"``: always OpenCV's own decoding.

        Raises:
            CameraOpenError: an unknown ``decode``.
        """
        if decode not in ("imdecode", "ffmpeg"):
            raise CameraOpenError(f"decode must be 'imdecode' or 'ffmpeg', got {decode!r}")
        super().__init__(
            f"opencv:{source}", clock=clock, first_frame_timeout=first_frame_timeout, reopen=reopen
        )
        self.source = source
        self.width, self.height, self.fps = width, height, fps
        self.open_timeout, self.read_timeout = open_timeout, read_timeout
        self.decode = decode
        self._cap: Any = None
        self.decode_errors = 0
        """Raw packets ``cv2.imdecode`` could not decode (skipped)."""
        self.raw_jpeg = False
        """True while the capture returns raw JPEG packets (decoded by ``cv2.imdecode``)."""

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
        self.raw_jpeg = False
        if not isinstance(src, int) and self.decode == "imdecode" and _fourcc(cap) == "MJPG":
            # raw packets: each read is one JPEG as sent (decoded by libjpeg in _grab)
            self.raw_jpeg = bool(cap.set(cv2.CAP_PROP_FORMAT, -1))
        self._cap = cap

    def _grab(self) -> Grab | None:
        cap = self._cap
        if cap is None:
            raise CameraError(f"{self.name} is not open")
        ok, image = cap.read()
        if not ok or image is None:
            raise CameraError(f"{self.name}: no frame (stream ended or failed)")
        if self.raw_jpeg:
            try:
                image = decode_jpeg(image, self.name)
            except CameraError as exc:  # one bad part: skip it, keep the stream
                self.decode_errors += 1
                if self.decode_errors == 1:
                    log.warning("camera %s: %s (skipped)", self.name, exc)
                self._last_error = str(exc)
                return None
        return as_bgr(image, self.name), None, None

    def _release(self) -> None:
        cap, self._cap = self._cap, None
        if cap is not None:
            try:
                cap.release()
            except Exception as exc:
                log.debug("camera %s: release failed: %s", self.name, exc)


def _fourcc(cap: Any) -> str:
    """The capture's codec as four characters ("MJPG", "H264", ...; "" if unknown)."""
    import cv2

    code = int(cap.get(cv2.CAP_PROP_FOURCC))
    return "".join(chr((code >> (8 * i)) & 0xFF) for i in range(4)) if code > 0 else ""


def decode_jpeg(packet: np.ndarray, source: str) -> np.ndarray:
    """A raw JPEG packet (uint8 bytes, any shape) decoded to BGR by ``cv2.imdecode``.

    Raises:
        CameraError: the packet is not a JPEG libjpeg can decode (a torn or partial part).
    """
    import cv2

    data = np.ascontiguousarray(packet, dtype=np.uint8).reshape(-1)
    image = cv2.imdecode(data, cv2.IMREAD_COLOR) if data.size >= 4 and data[0] == 0xFF else None
    if image is None:
        raise CameraError(f"{source}: a packet of {data.size} bytes is not a decodable JPEG")
    return image
