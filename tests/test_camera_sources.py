"""Camera sources: spec parsing, folder/video replay, OpenCV on an MJPEG URL (loopback server), the
RealSense path on ``rs.software_device`` frames, errors, and the stale-camera check on each."""

from __future__ import annotations

import importlib.util
import socket
import threading
import time

import cv2
import numpy as np
import pytest

from qpflip.backends.base import Observation
from qpflip.backends.camera import (
    OpenCVCamera,
    RealSenseCamera,
    ReplayCamera,
    camera_from_spec,
    parse_camera_spec,
)
from qpflip.control.safety_guard import SafetyConfig, SafetyGuard
from qpflip.errors import CameraOpenError
from qpflip.tactile_frame import TactileFrame
from qpflip.testing.mjpeg_server import MjpegConfig, MjpegServer


def _image(k: int, w: int = 160, h: int = 120) -> np.ndarray:
    img = np.full((h, w, 3), 40, np.uint8)
    cv2.putText(img, str(k), (10, 80), cv2.FONT_HERSHEY_SIMPLEX, 2.0, (255, 255, 255), 3)
    img[:, :, 2] = (k * 37) % 256
    return img


class _Clock:
    """A monotonic clock shifted by a fixed offset (stands for the controller's clock)."""

    def __init__(self, offset: float) -> None:
        self.offset = offset

    def __call__(self) -> float:
        return time.monotonic() + self.offset


def _stale_trip(latest, clock, after: float):
    """The guard's verdict on an observation carrying the source's newest frame, ``after`` s on."""
    image, t = latest
    guard = SafetyGuard(SafetyConfig(stale_camera=0.2), 0.008)
    now = clock() + after
    obs = Observation(now, np.zeros(6), np.zeros(6), TactileFrame(now, np.full((16, 3), 32768.0)), image, t)
    return guard.check(now, obs, 0.0, None, camera_needed=True)


# -- specs -----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("spec", "kind", "target", "fps"),
    [
        ("realsense", "realsense", "", 30),
        ("realsense:1280x720@15", "realsense", "", 15),
        ("0", "device", "0", None),
        ("/dev/video2", "device", "2", None),
        ("http://127.0.0.1:8080/stream.mjpg", "url", "http://127.0.0.1:8080/stream.mjpg", None),
        ("rtsp://127.0.0.1/cam", "url", "rtsp://127.0.0.1/cam", None),
        ("folder:/tmp/frames@25", "replay", "/tmp/frames", 25),
        ("clip.mp4", "replay", "clip.mp4", None),
        ("clip.mp4@12.5", "replay", "clip.mp4", 12.5),
        ("opencv:clip.mp4", "opencv_file", "clip.mp4", None),
    ],
)
def test_specs_parse(spec, kind, target, fps):
    p = parse_camera_spec(spec)
    assert (p.kind, p.target, p.fps) == (kind, target, fps)


def test_realsense_spec_carries_format_and_serial():
    p = parse_camera_spec("realsense:848x480@60#123456")
    assert (p.width, p.height, p.fps, p.serial) == (848, 480, 60, "123456")


@pytest.mark.parametrize("spec", ["", "realsense:640-480", "folder:x@0"])
def test_bad_specs_say_what_is_expected(spec):
    with pytest.raises(CameraOpenError, match="realsense|spec|rate"):
        parse_camera_spec(spec)


def test_missing_replay_path_is_a_clear_error(tmp_path):
    with pytest.raises(CameraOpenError, match="does not exist"):
        camera_from_spec(f"folder:{tmp_path / 'nope'}@30")
    with pytest.raises(CameraOpenError, match="no images"):
        camera_from_spec(str(tmp_path))


# -- replay ----------------------------------------------------------------------------------
@pytest.mark.realtime
def test_folder_replays_at_its_rate_on_the_given_clock(tmp_path):
    for k in range(10):
        cv2.imwrite(str(tmp_path / f"f{k:03d}.png"), _image(k))
    clock = _Clock(1000.0)
    cam = camera_from_spec(f"folder:{tmp_path}@40", clock=clock)
    assert isinstance(cam, ReplayCamera) and len(cam) == 10
    with cam:
        t0 = time.monotonic()
        first = cam.latest_frame()
        assert first is not None and first.image.shape == (120, 160, 3)
        seqs, ts = [], []
        while time.monotonic() - t0 < 0.6:
            f = cam.wait_frame(0.5, newer_than=seqs[-1] if seqs else 0)
            assert f is not None
            seqs.append(f.seq)
            ts.append(f.t)
        stats = cam.stats()
    assert abs(ts[0] - clock()) < 2.0  # on the given clock, not the monotonic one
    assert np.all(np.diff(ts) > 0)
    assert 15 <= stats.frames <= 40, stats  # ~24 frames in 0.6 s at 40 fps (loops over 10 images)
    assert stats.size == (160, 120) and stats.errors == 0


@pytest.mark.realtime
def test_video_file_replays_and_ends_without_loop(tmp_path):
    path = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 50.0, (160, 120))
    assert writer.isOpened()
    for k in range(8):
        writer.write(_image(k))
    writer.release()
    with ReplayCamera(path, loop=False) as cam:
        assert cam.fps == pytest.approx(50.0)
        deadline = time.monotonic() + 3.0
        while cam.ended is None and time.monotonic() < deadline:
            time.sleep(0.02)
        stats = cam.stats()
    assert stats.frames + stats.dropped == 8
    assert cam.ended is not None and "end of" in cam.ended


# -- OpenCV on a URL -------------------------------------------------------------------------
@pytest.mark.realtime
def test_mjpeg_url_streams_then_freezes_then_recovers_from_a_drop():
    counter = iter(range(10**6))
    with MjpegServer(lambda: _image(next(counter)), MjpegConfig(fps=30, max_lifetime=30)) as server:
        clock = _Clock(-50.0)
        spec = parse_camera_spec(server.url)
        assert spec.kind == "url"
        with camera_from_spec(spec, clock=clock, first_frame_timeout=10.0) as cam:
            assert isinstance(cam, OpenCVCamera)
            time.sleep(1.0)
            s1 = cam.stats()
            assert s1.frames >= 10, s1  # ~30 fps (a loaded host gets fewer)
            latest = cam.latest()
            assert latest is not None and latest[0].shape == (120, 160, 3)
            assert _stale_trip(latest, clock, 0.0) is None  # fresh
            server.freeze()
            time.sleep(0.4)
            n = cam.stats().frames
            time.sleep(0.4)
            assert cam.stats().frames == n  # frozen: no new frame, the newest ages
            assert cam.age() > 0.3
            trip = _stale_trip(cam.latest(), clock, 0.0)
            assert trip is not None and trip.reason == "camera frame is stale"
            server.freeze(False)
            server.drop_connections(refuse_for=0.5)
            deadline = time.monotonic() + 10.0
            while cam.stats().reopens == 0 or cam.stats().frames <= n:
                assert time.monotonic() < deadline, cam.stats()
                time.sleep(0.05)
            s2 = cam.stats()
            assert s2.errors >= 1 and s2.reopens >= 1 and s2.frames > n


@pytest.mark.realtime
def test_unreachable_url_and_missing_device_are_clear_errors():
    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    t0 = time.monotonic()
    with pytest.raises(CameraOpenError, match="could not open stream"):
        OpenCVCamera(f"http://127.0.0.1:{port}/stream.mjpg", open_timeout=1.0).start()
    assert time.monotonic() - t0 < 10.0
    with pytest.raises(CameraOpenError, match="device 97"):
        OpenCVCamera(97).start()


# -- RealSense through a software device -----------------------------------------------------
needs_rs = pytest.mark.skipif(
    importlib.util.find_spec("pyrealsense2") is None,
    reason="pyrealsense2 is not installed (pip install qpflip[realsense]; needs libusb-1.0-0)",
)


def _software_sensor(fmt: str = "bgr8", w: int = 320, h: int = 240, fps: int = 30):
    import pyrealsense2 as rs

    dev = rs.software_device()
    sensor = dev.add_sensor("Color")
    intr = rs.intrinsics()
    intr.width, intr.height, intr.fx, intr.fy, intr.ppx, intr.ppy = w, h, 300.0, 300.0, w / 2, h / 2
    intr.model, intr.coeffs = rs.distortion.none, [0.0] * 5
    vs = rs.video_stream()
    vs.type, vs.index, vs.uid, vs.width, vs.height, vs.fps, vs.bpp = rs.stream.color, 0, 0, w, h, fps, 3
    vs.fmt, vs.intrinsics = getattr(rs.format, fmt), intr
    profile = sensor.add_video_stream(vs).as_video_stream_profile()
    return dev, sensor, profile


def _push(sensor, profile, img: np.ndarray, ts_ms: float, number: int, domain: str = "hardware_clock"):
    import pyrealsense2 as rs

    f = rs.software_video_frame()
    f.pixels, f.stride, f.bpp = img, img.shape[1] * 3, 3
    f.timestamp, f.domain, f.frame_number, f.profile = (
        ts_ms,
        getattr(rs.timestamp_domain, domain),
        number,
        profile,
    )
    sensor.on_video_frame(f)


def _start_with(cam, push_first) -> None:
    """start() waits for the first frame: push it from another thread once the stream runs."""
    threading.Timer(0.3, push_first).start()
    cam.start()


@needs_rs
def test_realsense_software_device_frames_timestamps_and_drops():
    dev, sensor, profile = _software_sensor()
    clock = _Clock(500.0)
    cam = RealSenseCamera(320, 240, 30, sensor=sensor, clock=clock, first_frame_timeout=3.0)
    images = [_image(k, 320, 240) for k in range(6)]
    base_ms = 7_000_000.0  # the camera's own counter: unrelated to any host clock
    numbers = [1, 2, 3, 5, 6, 9]  # gaps: 4, 7, 8 never arrive
    _start_with(cam, lambda: _push(sensor, profile, images[0], base_ms + 33.3, 1))
    try:
        for k, n in enumerate(numbers[1:], start=1):
            time.sleep(0.03)
            _push(sensor, profile, images[k], base_ms + 33.3 * n, n)
            f = cam.wait_frame(2.0, newer_than=k)
            assert f is not None and f.seq == k + 1
            assert np.array_equal(f.image, images[k])
        frame = cam.latest_frame()
        stats = cam.stats()
    finally:
        cam.close()
    assert cam.domain == "hardware_clock"
    assert frame is not None and frame.device_t == pytest.approx((base_ms + 33.3 * 9) / 1000)
    assert abs(frame.t - clock()) < 1.0  # mapped onto the given clock
    assert frame.t <= frame.arrival_t + 1e-9  # the latency's floor: never later than its arrival
    assert stats.dropped == 3 and stats.frames == 6


@needs_rs
def test_realsense_rgb8_is_converted_and_global_time_mapped():
    dev, sensor, profile = _software_sensor("rgb8")
    clock = _Clock(-20.0)
    cam = RealSenseCamera(320, 240, 30, sensor=sensor, clock=clock, first_frame_timeout=3.0)
    img = _image(3, 320, 240)
    pushed: list[float] = []

    def push() -> None:
        pushed.append(time.time())
        _push(sensor, profile, img[:, :, ::-1].copy(), pushed[-1] * 1000.0 - 40.0, 1, "global_time")

    _start_with(cam, push)
    try:
        f = cam.latest_frame()
        delivery = time.time() - pushed[-1]  # bounds push -> mapping, however loaded the machine
    finally:
        cam.close()
    assert f is not None and np.array_equal(f.image, img)
    # Stamped 40 ms before it was pushed, on the host clock: mapped onto the given clock, that is
    # 40 ms plus the delivery delay (>= 0, <= ``delivery``) before it arrived.
    assert f.arrival_t - 0.04 - delivery - 0.005 <= f.t <= f.arrival_t - 0.04 + 0.005
    assert abs(f.t - clock()) < 1.0


@needs_rs
def test_realsense_wrong_format_lists_what_is_offered():
    dev, sensor, profile = _software_sensor()
    with pytest.raises(CameraOpenError, match="offers"):
        RealSenseCamera(640, 480, 30, sensor=sensor).start()


@needs_rs
def test_realsense_without_device_is_a_clear_error():
    with pytest.raises(CameraOpenError, match="no RealSense device"):
        RealSenseCamera().start()
