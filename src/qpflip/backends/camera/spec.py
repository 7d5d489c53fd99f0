"""``--camera SPEC`` strings -> camera sources.

| SPEC | Source |
|---|---|
| ``realsense``, ``realsense:640x480@30``, ``realsense:640x480@30#SERIAL`` | :class:`RealSenseCamera` |
| ``0``, ``2``, ``/dev/video0`` | :class:`OpenCVCamera` on a device index |
| ``http://HOST:PORT/stream.mjpg``, ``rtsp://...`` | :class:`OpenCVCamera` on a URL (FFmpeg) |
| ``folder:DIR@30``, ``DIR`` (an existing folder) | :class:`ReplayCamera` of the images at 30 fps |
| ``file.mp4``, ``file.mp4@15``, ``replay:file.mp4@15`` | :class:`ReplayCamera` of a video (own rate) |
| ``opencv:PATH`` | :class:`OpenCVCamera` reading a file unpaced (as fast as it decodes) |
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass
from pathlib import Path

from qpflip.backends.camera.base import CameraSource, Clock
from qpflip.errors import CameraOpenError

_FORMAT = re.compile(r"^(?P<w>\d+)x(?P<h>\d+)(?:@(?P<fps>\d+))?(?:#(?P<serial>\w+))?$")
_RATE = re.compile(r"^(?P<path>.+?)@(?P<fps>\d+(?:\.\d+)?)$")
_URL = re.compile(r"^(https?|rtsp|rtmp|udp|tcp)://", re.I)


@dataclass(frozen=True, slots=True)
class CameraSpec:
    """A parsed ``--camera`` string.

    Attributes:
        kind: ``realsense``, ``device``, ``url``, ``replay`` or ``opencv_file``.
        target: Device index, URL or path (as a string; empty for RealSense).
        width, height, fps: Requested format / replay rate (None: the source's default).
        serial: RealSense serial number, or None.
    """

    kind: str
    target: str
    width: int | None = None
    height: int | None = None
    fps: float | None = None
    serial: str | None = None

    def describe(self) -> str:
        """A one-line description for messages."""
        fmt = f" {self.width}x{self.height}" if self.width else ""
        rate = f" @ {self.fps:g} fps" if self.fps else ""
        return f"{self.kind} {self.target}{fmt}{rate}".strip()


def parse_camera_spec(spec: str) -> CameraSpec:
    """Parse a ``--camera`` string (no device is touched).

    Raises:
        CameraOpenError: the string matches no form (the message lists them).
    """
    s = spec.strip()
    forms = (
        "realsense[:WxH@FPS[#SERIAL]], a device index (0), /dev/videoN, a URL "
        "(http://127.0.0.1:PORT/stream.mjpg), folder:DIR@FPS, a video file[@FPS], opencv:PATH"
    )
    if not s:
        raise CameraOpenError(f"empty --camera spec; give one of: {forms}")
    low = s.lower()
    if low == "realsense" or low.startswith("realsense:"):
        rest = s.split(":", 1)[1] if ":" in s else ""
        if not rest:
            return CameraSpec("realsense", "", 640, 480, 30)
        m = _FORMAT.match(rest)
        if m is None:
            raise CameraOpenError(
                f"bad RealSense spec {spec!r}: expected realsense:WIDTHxHEIGHT@FPS, e.g. 640x480@30"
            )
        return CameraSpec("realsense", "", int(m["w"]), int(m["h"]), float(m["fps"] or 30), m["serial"])
    if s.isdigit():
        return CameraSpec("device", s)
    m_dev = re.match(r"^/dev/video(\d+)$", s)
    if m_dev:
        return CameraSpec("device", m_dev.group(1))
    if _URL.match(s):
        return CameraSpec("url", s)
    if low.startswith("opencv:"):
        return CameraSpec("opencv_file", s.split(":", 1)[1])
    for prefix in ("folder:", "replay:"):
        if low.startswith(prefix):
            s = s[len(prefix) :]
            break
    m = _RATE.match(s)
    path, fps = (m["path"], float(m["fps"])) if m and not Path(s).exists() else (s, None)
    if fps is not None and fps <= 0:
        raise CameraOpenError(f"replay rate in {spec!r} must be > 0 frames/s")
    return CameraSpec("replay", path, fps=fps)


def camera_from_spec(
    spec: str | CameraSpec, *, clock: Clock = time.monotonic, **kwargs: object
) -> CameraSource:
    """The (not yet started) source a ``--camera`` string names.

    Args:
        spec: The string, or a parsed :class:`CameraSpec`.
        clock: Time base of the frames (see :class:`~qpflip.backends.camera.base.CameraSource`).
        **kwargs: Passed to the source's constructor (e.g. ``first_frame_timeout``).

    Raises:
        CameraOpenError: a bad spec, or a replay path that does not exist.
    """
    from qpflip.backends.camera.opencv import OpenCVCamera
    from qpflip.backends.camera.realsense import RealSenseCamera
    from qpflip.backends.camera.replay import ReplayCamera

    p = parse_camera_spec(spec) if isinstance(spec, str) else spec
    kw: dict = dict(kwargs)
    if p.kind == "realsense":
        return RealSenseCamera(
            p.width or 640, p.height or 480, int(p.fps or 30), serial=p.serial, clock=clock, **kw
        )
    if p.kind == "device":
        return OpenCVCamera(int(p.target), width=p.width, height=p.height, fps=p.fps, clock=clock, **kw)
    if p.kind in ("url", "opencv_file"):
        return OpenCVCamera(p.target, clock=clock, **kw)
    return ReplayCamera(p.target, p.fps, clock=clock, **kw)
