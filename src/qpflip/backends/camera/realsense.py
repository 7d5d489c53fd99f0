"""Intel RealSense colour stream through ``pyrealsense2`` (``pip install qpflip[realsense]``; its
Linux wheels need the system's ``libusb-1.0.so.0``, Debian/Ubuntu package ``libusb-1.0-0``).

The colour sensor is opened directly (``sensor.open(profile); sensor.start(frame_queue)``) rather
than through ``rs.pipeline``: the same code then reads a real device and a ``rs.software_device``
(which is how it is tested without a camera; docs/hardware.md, "Cameras" says what was and was not
tested). Frames carry the device's timestamp, mapped onto the source's clock:

- ``global_time`` / ``system_time`` domains (host epoch, ms): shifted by ``time.time() - clock()``;
- ``hardware_clock`` (the camera's own counter, ms): ``t = device_t + offset``, with ``offset`` the
  smallest ``arrival - device_t`` seen so far (the delivery latency's floor); the estimate only
  ever grows more accurate, and a jump in the device clock (> 1 s) restarts it.
"""

from __future__ import annotations

import contextlib
import math
import time
from typing import Any

import numpy as np

from qpflip.backends.camera.base import CameraSource, Clock, Grab
from qpflip.errors import CameraError, CameraOpenError


def _import_rs() -> Any:
    try:
        import pyrealsense2 as rs  # type: ignore[import-not-found,unused-ignore]
    except ImportError as exc:
        hint = (
            "install the system library: apt-get install libusb-1.0-0"
            if "libusb" in str(exc)
            else 'install the extra: pip install "qpflip[realsense]"'
        )
        raise CameraOpenError(f"pyrealsense2 cannot be imported ({exc}); {hint}") from exc
    return rs


class RealSenseCamera(CameraSource):
    """The colour stream of a RealSense camera (or of a ``rs.software_device`` sensor)."""

    def __init__(
        self,
        width: int = 640,
        height: int = 480,
        fps: int = 30,
        *,
        serial: str | None = None,
        sensor: Any = None,
        wait_timeout: float = 0.5,
        clock: Clock = time.monotonic,
        first_frame_timeout: float = 5.0,
    ) -> None:
        """Args:
        width, height, fps: Colour stream format (bgr8, or rgb8 converted to BGR).
        serial: Serial number of the device to open (None: the first device found).
        sensor: An already built colour sensor to read instead of a device (e.g. a
            ``rs.software_device``'s sensor, for tests).
        wait_timeout: Longest wait for one frame in the reader thread [s].
        clock, first_frame_timeout: See :class:`CameraSource`.
        """
        label = f"realsense:{width}x{height}@{fps}" + (f"#{serial}" if serial else "")
        super().__init__(label, clock=clock, first_frame_timeout=first_frame_timeout, reopen=False)
        self.width, self.height, self.fps = width, height, fps
        self.serial = serial
        self.wait_timeout = wait_timeout
        self._sensor = sensor
        self._own_sensor = sensor is None
        self._queue: Any = None
        self._started = False
        self._rs: Any = None
        self._offset: float | None = None
        self._last_device_t = -math.inf
        self.domain: str | None = None
        """The timestamp domain of the last frame (``hardware_clock``, ``global_time``, ...)."""

    def _find_sensor(self, rs: Any) -> Any:
        devices = list(rs.context().query_devices())
        if not devices:
            raise CameraOpenError(
                "no RealSense device found: check the USB 3 cable and port (rs-enumerate-devices lists "
                "it), and the udev rules"
            )
        for dev in devices:
            serial = dev.get_info(rs.camera_info.serial_number)
            if self.serial is None or serial == self.serial:
                try:
                    return dev.first_color_sensor()
                except RuntimeError as exc:
                    raise CameraOpenError(f"RealSense {serial} has no colour sensor ({exc})") from exc
        found = [d.get_info(rs.camera_info.serial_number) for d in devices]
        raise CameraOpenError(f"no RealSense with serial {self.serial}; found {found}")

    def _profile(self, rs: Any, sensor: Any) -> Any:
        offered = []
        for p in sensor.get_stream_profiles():
            if p.stream_type() != rs.stream.color or not p.is_video_stream_profile():
                continue
            v = p.as_video_stream_profile()
            offered.append(f"{v.width()}x{v.height()}@{v.fps()} {v.format()}")
            if (v.width(), v.height(), v.fps()) == (self.width, self.height, self.fps) and v.format() in (
                rs.format.bgr8,
                rs.format.rgb8,
            ):
                return v
        raise CameraOpenError(
            f"the RealSense colour sensor offers no {self.width}x{self.height}@{self.fps} bgr8/rgb8 stream; "
            f"it offers {sorted(set(offered))[:12]}: choose one of those (realsense:WxH@FPS)"
        )

    def _open(self) -> None:
        rs = self._rs = _import_rs()
        if self._sensor is None:
            self._sensor = self._find_sensor(rs)
        profile = self._profile(rs, self._sensor)
        self._queue = rs.frame_queue(2)
        try:
            self._sensor.open(profile)
            self._sensor.start(self._queue)
        except RuntimeError as exc:
            raise CameraOpenError(
                f"RealSense colour stream {self.width}x{self.height}@{self.fps} did not start ({exc}); "
                "is another program (realsense-viewer, a ROS node) using the camera?"
            ) from exc
        self._started = True

    def _grab(self) -> Grab | None:
        rs, queue = self._rs, self._queue
        if queue is None:
            raise CameraError(f"{self.name} is not open")
        try:
            frame = queue.wait_for_frame(int(self.wait_timeout * 1000))
        except RuntimeError:
            return None  # "Frame did not arrive in time": the thread tries again (the frame ages)
        video = frame.as_video_frame()
        image = np.asanyarray(video.get_data())
        if video.get_profile().format() == rs.format.rgb8:
            image = image[:, :, ::-1]
        image = np.ascontiguousarray(image, dtype=np.uint8)
        self.domain = str(frame.get_frame_timestamp_domain()).rsplit(".", 1)[-1]
        return image, frame.get_timestamp() / 1000.0, int(frame.get_frame_number())

    def _frame_time(self, device_t: float | None, arrival: float) -> float:
        if device_t is None:
            return arrival
        if self.domain in ("global_time", "system_time"):
            return device_t - (time.time() - self.clock())  # host epoch -> clock
        if self._offset is None or abs(device_t - self._last_device_t) > 1.0:
            self._offset = arrival - device_t  # first frame, or the device clock jumped
        self._offset = min(self._offset, arrival - device_t)
        self._last_device_t = device_t
        return device_t + self._offset

    def _release(self) -> None:
        sensor = self._sensor
        if sensor is not None and self._started:
            self._started = False
            for call in (sensor.stop, sensor.close):
                with contextlib.suppress(RuntimeError):
                    call()
        if self._own_sensor:
            self._sensor = None
        self._queue = None
