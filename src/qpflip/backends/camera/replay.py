"""Replay a folder of images or a video file at a given rate, as if a camera streamed it (offline
runs, tests, checking a recording with ``qpflip markers``)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from qpflip.backends.camera.base import CameraSource, Clock, Grab, as_bgr
from qpflip.errors import CameraError, CameraOpenError

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".ppm")


class ReplayCamera(CameraSource):
    """Frames of a folder (sorted by name) or a video file, delivered in real time at ``fps``.

    Frame k is due at ``k / fps`` after the start; a reader that falls behind skips the frames
    it missed (counted as ``dropped``) instead of playing slower. With ``loop`` the sequence
    starts again at its end, otherwise the source ends (its newest frame then ages).
    """

    def __init__(
        self,
        path: str | Path,
        fps: float | None = None,
        *,
        loop: bool = True,
        clock: Clock = time.monotonic,
        first_frame_timeout: float = 5.0,
    ) -> None:
        """Args:
        path: A folder of images (``.png``, ``.jpg``, ...) or a video file.
        fps: Replay rate [frames/s]; None: the video's own rate (30 for a folder).
        loop: Start again after the last frame.
        clock, first_frame_timeout: See :class:`CameraSource`.

        Raises:
            CameraOpenError: no such path, an empty folder, or fps <= 0.
        """
        super().__init__(f"replay:{path}", clock=clock, first_frame_timeout=first_frame_timeout, reopen=False)
        self.path = Path(path)
        if fps is not None and not fps > 0:
            raise CameraOpenError(f"replay rate must be > 0 frames/s, got {fps}")
        self.loop = loop
        self._files: list[Path] = []
        self._cap: Any = None
        self._index = 0
        self._t0: float | None = None
        self._fps = fps
        if not self.path.exists():
            raise CameraOpenError(
                f"replay source {self.path} does not exist: give a folder of images or a video"
            )
        if self.path.is_dir():
            self._files = sorted(p for p in self.path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
            if not self._files:
                raise CameraOpenError(
                    f"folder {self.path} holds no images ({', '.join(IMAGE_SUFFIXES)}); check the path"
                )
            self._fps = fps or 30.0

    @property
    def fps(self) -> float:
        """Replay rate [frames/s] (known once opened for a video without ``fps``)."""
        return self._fps or 30.0

    def __len__(self) -> int:
        """Frames in the folder (0 for a video: unknown until read)."""
        return len(self._files)

    def _open(self) -> None:
        if self._files:
            return
        import cv2

        cap = cv2.VideoCapture(str(self.path))
        if not cap.isOpened():
            cap.release()
            raise CameraOpenError(
                f"OpenCV could not open video file {self.path}: is it a video FFmpeg reads?"
            )
        if self._fps is None:
            native = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
            self._fps = native if 0 < native <= 1000 else 30.0
        self._cap = cap

    def _next_image(self) -> np.ndarray | None:
        import cv2

        if self._files:
            if self._index >= len(self._files):
                if not self.loop:
                    return None
                self._index = 0
            path = self._files[self._index]
            self._index += 1
            image = cv2.imread(str(path), cv2.IMREAD_COLOR)
            if image is None:
                raise CameraError(f"{self.name}: cannot read image {path.name}")
            return image
        cap = self._cap
        if cap is None:
            raise CameraError(f"{self.name} is not open")
        ok, image = cap.read()
        if not ok and self.loop:
            cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
            self._index = 0
            ok, image = cap.read()
        if not ok:
            return None
        self._index += 1
        return image

    def _grab(self) -> Grab | None:
        now = time.monotonic()
        if self._t0 is None:
            self._t0 = now
        k = self._frames + self._dropped  # frames due so far
        due = self._t0 + k / self.fps
        if now < due and self._stop.wait(due - now):
            return None
        behind = int((time.monotonic() - self._t0) * self.fps) - k
        for _ in range(max(behind, 0)):  # skip what the reader missed (bounded by the lag)
            if self._next_image() is None:
                break
            self._dropped += 1
        image = self._next_image()
        if image is None:
            self._stop.set()
            self.ended = f"end of {self.path.name}"
            return None
        return as_bgr(image, self.name), None, None

    def _release(self) -> None:
        cap, self._cap = self._cap, None
        if cap is not None:
            cap.release()
