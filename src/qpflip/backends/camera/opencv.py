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
decoding.

On an MJPEG *URL* a second thread (:class:`PacketPump`) reads the raw packets as fast as they
arrive and keeps only the newest; the reader thread decodes that one. A stream never queues up
in the socket behind a slow decoder or a starved reader thread, and a frame is not stamped
"now" on arrival after it waited there. The packets skipped this way count as ``dropped``.
"""

from __future__ import annotations

import logging
import threading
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
        self._pump: PacketPump | None = None
        self._last_packet = 0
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
        if self.raw_jpeg and "://" in str(src):
            self._pump, self._last_packet = PacketPump(cap, self.name), 0  # the pump owns cap
            return
        self._cap = cap

    def _grab(self) -> Grab | None:
        pump = self._pump
        device_no: int | None = None
        if pump is not None:
            got = pump.take(self._last_packet, self.read_timeout)
            if got is None:
                return None
            image, device_no = got
            self._last_packet = device_no
        else:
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
        return as_bgr(image, self.name), None, device_no

    def _release(self) -> None:
        pump, self._pump = self._pump, None
        if pump is not None:
            pump.close()
        cap, self._cap = self._cap, None
        if cap is not None:
            try:
                cap.release()
            except Exception as exc:
                log.debug("camera %s: release failed: %s", self.name, exc)


class PacketPump:
    """Reads a capture's raw packets in a daemon thread and keeps only the newest.

    The pump owns the capture: it releases it when its thread ends (after :meth:`close`, or when
    a read fails), never while a read is blocked in another thread.
    """

    def __init__(self, cap: Any, name: str) -> None:
        self._cap = cap
        self.name = name
        self._cond = threading.Condition()
        self._packet: np.ndarray | None = None
        self.count = 0
        """Packets read so far (1, 2, ...)."""
        self.error: str | None = None
        """Why the pump stopped reading (None while it reads)."""
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"camera-pump-{name}", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                ok, packet = self._cap.read()
                if not ok or packet is None:
                    with self._cond:
                        self.error = f"{self.name}: no frame (stream ended or failed)"
                        self._cond.notify_all()
                    return
                with self._cond:
                    self._packet = np.array(packet, dtype=np.uint8, copy=True)
                    self.count += 1
                    self._cond.notify_all()
        except Exception as exc:  # an OpenCV failure must end the pump, not the process
            with self._cond:
                self.error = f"{self.name}: {type(exc).__name__}: {exc}"
                self._cond.notify_all()
        finally:
            try:
                self._cap.release()
            except Exception as exc:
                log.debug("camera %s: release failed: %s", self.name, exc)

    def take(self, newer_than: int, timeout: float) -> tuple[np.ndarray, int] | None:
        """The newest packet and its number once it is newer than ``newer_than``; None after
        ``timeout`` s without one.

        Raises:
            CameraError: the pump stopped (the stream ended or failed) with nothing newer left.
        """
        deadline = time.monotonic() + timeout
        with self._cond:
            while self.count <= newer_than or self._packet is None:
                if self.error is not None:
                    raise CameraError(self.error)
                left = deadline - time.monotonic()
                if left <= 0 or self._stop.is_set():
                    return None
                self._cond.wait(min(left, 0.05))
            return self._packet, self.count

    def close(self, timeout: float = 0.1) -> None:
        """Ask the thread to stop; wait ``timeout`` s (a blocked read ends on its own timeout and
        the thread then releases the capture)."""
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        self._thread.join(timeout)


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
