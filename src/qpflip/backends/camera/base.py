"""The camera source interface: a reader thread keeps the newest frame and its timestamp.

Every source (RealSense, OpenCV ``VideoCapture``, a replayed folder or video) is a
:class:`CameraSource`: :meth:`~CameraSource.start` opens it (a :class:`~qpflip.errors.CameraOpenError`
that says what to check when it cannot), a daemon thread reads frames as they come, and
:meth:`~CameraSource.latest` returns ``(bgr_image, t)`` of the newest one, or None. That is the
``camera=`` callable of :class:`~qpflip.backends.ur.backend.URBackend`, so the frame reaches the
controller as ``Observation.image`` / ``image_t`` and the SafetyGuard's stale-camera check
(``SafetyConfig.stale_camera``) applies to every source alike.

Time base. ``t`` is on the source's ``clock`` (``time.monotonic`` by default). Pass the same
:class:`~qpflip.backends.xela.config.OffsetClock` as the XELA client and ``sync()`` it to the
controller's time once: then ``t`` is on the controller's clock (docs/hardware.md, "Cameras").
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from qpflip.errors import CameraError, CameraOpenError

log = logging.getLogger(__name__)

Clock = Callable[[], float]


@dataclass(frozen=True, slots=True)
class CameraFrame:
    """One frame as the reader thread delivered it.

    Attributes:
        image: (H, W, 3) BGR uint8.
        t: Frame time on the source's clock [s] (the device's timestamp mapped onto the clock
            when the source has one, else the arrival time).
        seq: Frames delivered by this source so far, this one included (1, 2, ...).
        arrival_t: Clock reading when the frame reached the reader thread [s].
        device_t: The device's own timestamp [s], or None.
        tag: What the source's ``tagger`` read from the image (the rehearsal's frame stamp,
            :mod:`qpflip.backends.camera.stamp`), or None.
    """

    image: np.ndarray
    t: float
    seq: int
    arrival_t: float
    device_t: float | None = None
    tag: int | None = None


@dataclass(frozen=True, slots=True)
class CameraStats:
    """Counters of a source since it started.

    Attributes:
        source: What was opened (spec, device, path or URL).
        frames: Frames delivered.
        dropped: Frames the source produced that were never delivered (gaps in a device's frame
            counter; replayed frames skipped because the reader fell behind; MJPEG packets an
            ``OpenCVCamera`` on a URL skipped to decode the newest).
        overwritten: Delivered frames replaced by a newer one before :meth:`CameraSource.latest`
            returned them (the consumer only ever sees the newest).
        errors: Failed reads.
        reopens: Times the source was opened again after a failure.
        fps: Frames per second over the last second.
        size: (width, height) of the last frame, or None.
        last_error: The latest failure, or None.
    """

    source: str
    frames: int
    dropped: int
    overwritten: int
    errors: int
    reopens: int
    fps: float
    size: tuple[int, int] | None
    last_error: str | None


Grab = tuple[np.ndarray, float | None, int | None]
"""What a source's ``_grab`` returns: (BGR image, device time [s] or None, device frame number or None)."""


class CameraSource:
    """Base of the camera sources: the reader thread, the newest frame, counters, life cycle.

    Subclasses implement :meth:`_open`, :meth:`_grab` and :meth:`_release`. Use a source as a
    context manager (``with OpenCVCamera(0) as cam: ...``) or call :meth:`start` and
    :meth:`close`.
    """

    def __init__(
        self,
        name: str,
        *,
        clock: Clock = time.monotonic,
        first_frame_timeout: float = 5.0,
        reopen: bool = True,
        backoff_min: float = 0.05,
        backoff_max: float = 1.0,
    ) -> None:
        """Args:
        name: What is opened, for messages and :class:`CameraStats`.
        clock: Time base of the frames' ``t`` (see the module docstring).
        first_frame_timeout: :meth:`start` waits this long for a first frame [s].
        reopen: After a failed read, open the source again (with back-off) instead of ending.
        backoff_min, backoff_max: First and longest wait between reopen attempts [s].
        """
        if first_frame_timeout <= 0 or backoff_min <= 0 or backoff_max < backoff_min:
            raise CameraOpenError(
                "first_frame_timeout and backoff_min must be > 0, backoff_max >= backoff_min"
            )
        self.name = name
        self.clock = clock
        self.first_frame_timeout = first_frame_timeout
        self.reopen = reopen
        self.backoff_min, self.backoff_max = backoff_min, backoff_max
        self._lock = threading.Condition()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._frame: CameraFrame | None = None
        self._read_seq = 0
        self._arrivals: deque[float] = deque(maxlen=256)
        self._frames = self._dropped = self._overwritten = self._errors = self._reopens = 0
        self._last_device_no: int | None = None
        self._last_error: str | None = None
        self.ended: str | None = None
        """Why the reader thread ended (None while it runs)."""
        self.tagger: Callable[[np.ndarray], int | None] | None = None
        """Optional: read by the reader thread from every frame into ``CameraFrame.tag`` (e.g.
        :func:`~qpflip.backends.camera.stamp.read_stamp`, to measure the image age)."""

    # -- subclass hooks ------------------------------------------------------------------
    def _open(self) -> None:
        """Open the device, file or stream; CameraOpenError saying what to check."""
        raise NotImplementedError

    def _grab(self) -> Grab | None:
        """Block (bounded) for the next frame; None if none came in time; CameraError on a failure."""
        raise NotImplementedError

    def _release(self) -> None:
        """Release the device (idempotent, never raises)."""

    def _frame_time(self, device_t: float | None, arrival: float) -> float:
        """Frame time on ``clock``: the arrival time unless the subclass maps the device's."""
        return arrival

    # -- life cycle ----------------------------------------------------------------------
    def start(self) -> CameraSource:
        """Open the source, start the reader thread, wait for the first frame.

        Returns:
            self.

        Raises:
            CameraOpenError: the source cannot be opened, or delivered no frame within
                ``first_frame_timeout``.
        """
        if self._thread is not None:
            raise CameraOpenError(f"camera {self.name} is already started")
        self._open()
        self._thread = threading.Thread(target=self._run, name=f"camera-{self.name}", daemon=True)
        self._thread.start()
        if self.wait_frame(self.first_frame_timeout) is None:
            why = self._last_error or self.ended or "no frame"
            self.close()
            raise CameraOpenError(
                f"camera {self.name} opened but delivered no frame within {self.first_frame_timeout:g} s "
                f"({why}); check that it streams (another program holding it, a wrong format or rate)"
            )
        return self

    def close(self, timeout: float = 2.0) -> None:
        """Stop the reader thread and release the source (idempotent, bounded in time)."""
        self._stop.set()
        thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout)
            if thread.is_alive():  # never release under a blocked read: the thread does it
                log.warning(
                    "camera %s: reader thread still blocked after %g s (daemon, left)", self.name, timeout
                )
                return
        self._release()
        with self._lock:
            self._lock.notify_all()

    def __enter__(self) -> CameraSource:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the consumer's side -------------------------------------------------------------
    def latest(self) -> tuple[np.ndarray, float] | None:
        """``(bgr_image, t)`` of the newest frame, or None before the first (URBackend's ``camera=``)."""
        frame = self.latest_frame()
        return None if frame is None else (frame.image, frame.t)

    def latest_frame(self) -> CameraFrame | None:
        """The newest :class:`CameraFrame`, or None before the first."""
        with self._lock:
            frame = self._frame
            if frame is not None:
                self._read_seq = frame.seq
            return frame

    def wait_frame(self, timeout: float, newer_than: int = 0) -> CameraFrame | None:
        """Block until a frame with ``seq > newer_than`` is there (or ``timeout`` s pass)."""
        deadline = time.monotonic() + timeout
        with self._lock:
            while self._frame is None or self._frame.seq <= newer_than:
                left = deadline - time.monotonic()
                if left <= 0 or self._stop.is_set() or (self.ended is not None and self._thread is not None):
                    return None
                self._lock.wait(min(left, 0.05))
            self._read_seq = self._frame.seq
            return self._frame

    def age(self) -> float:
        """Clock time since the newest frame's ``t`` [s] (inf before the first)."""
        frame = self._frame
        return float("inf") if frame is None else self.clock() - frame.t

    def rate(self) -> float:
        """Frames per second over the last second of arrivals."""
        now = self.clock()
        with self._lock:
            return float(sum(1 for a in self._arrivals if now - a <= 1.0))

    def stats(self) -> CameraStats:
        """The counters (:class:`CameraStats`)."""
        frame = self._frame
        size = None if frame is None else (int(frame.image.shape[1]), int(frame.image.shape[0]))
        return CameraStats(
            self.name,
            self._frames,
            self._dropped,
            self._overwritten,
            self._errors,
            self._reopens,
            self.rate(),
            size,
            self._last_error,
        )

    # -- the reader thread ---------------------------------------------------------------
    def _deliver(self, image: np.ndarray, device_t: float | None, device_no: int | None) -> None:
        arrival = self.clock()
        if device_no is not None:
            last = self._last_device_no
            if last is not None and device_no > last + 1:
                self._dropped += device_no - last - 1
            self._last_device_no = device_no
        tagger = self.tagger
        tag = tagger(image) if tagger is not None else None
        with self._lock:
            if self._frame is not None and self._frame.seq > self._read_seq:
                self._overwritten += 1
            self._frames += 1
            self._frame = CameraFrame(
                image, self._frame_time(device_t, arrival), self._frames, arrival, device_t, tag
            )
            self._arrivals.append(arrival)
            self._lock.notify_all()

    def _run(self) -> None:
        backoff = self.backoff_min
        try:
            while not self._stop.is_set():
                try:
                    grabbed = self._grab()
                except CameraError as exc:
                    self._errors += 1
                    if self._last_error != str(exc):
                        log.warning("camera %s: %s", self.name, exc)
                    self._last_error = str(exc)
                    if not self.reopen:
                        self.ended = str(exc)
                        return
                    self._release()
                    if self._stop.wait(backoff):
                        return
                    backoff = min(2 * backoff, self.backoff_max)
                    try:
                        self._open()
                        self._reopens += 1
                        log.info("camera %s: reopened", self.name)
                    except CameraOpenError as exc2:
                        self._last_error = str(exc2)
                    continue
                if grabbed is None:
                    continue
                backoff = self.backoff_min
                image, device_t, device_no = grabbed
                self._deliver(image, device_t, device_no)
        finally:
            if self._stop.is_set():
                self._release()  # (close() leaves it to this thread when a read was blocked)
            if self.ended is None:
                self.ended = "closed" if self._stop.is_set() else (self._last_error or "ended")
            with self._lock:
                self._lock.notify_all()


def as_bgr(image: np.ndarray, source: str) -> np.ndarray:
    """A frame as a contiguous (H, W, 3) BGR uint8 array (grey and BGRA converted).

    Raises:
        CameraError: not a uint8 image of 1, 3 or 4 channels.
    """
    import cv2

    img = np.asarray(image)
    if img.dtype != np.uint8 or img.ndim not in (2, 3):
        raise CameraError(f"camera {source}: frame is {img.dtype} {img.shape}, expected a uint8 image")
    if img.ndim == 2 or img.shape[2] == 1:
        return cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    if img.shape[2] == 4:
        return cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
    if img.shape[2] != 3:
        raise CameraError(f"camera {source}: frame has {img.shape[2]} channels, expected 3 (BGR)")
    return np.ascontiguousarray(img)
