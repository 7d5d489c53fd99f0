"""The rehearsal's image-age measurement and the MJPEG decoding of the OpenCV source: the frame
stamp (write, JPEG, read; no effect on the markers), the MJPEG server's tags and send times,
the run's frame log, the stand-in/run matching, and raw JPEG packets decoded by ``cv2.imdecode``
(bit-identical to libjpeg's decoding of the bytes sent). No timing assertion: the waits only
bound how long a test may take."""

from __future__ import annotations

import time

import cv2
import numpy as np
import pytest

from qpflip.app.rig_camera import FrameLog
from qpflip.backends.camera.base import CameraFrame
from qpflip.backends.camera.opencv import OpenCVCamera, decode_jpeg
from qpflip.backends.camera.stamp import MODULUS, read_stamp, stamp_region, write_stamp
from qpflip.errors import CameraError, CameraOpenError
from qpflip.sim.camera import SyntheticCamera, bent_edge
from qpflip.sim.camera_config import shape_camera_config
from qpflip.testing.image_age import image_age, read_rows, write_rows
from qpflip.testing.mjpeg_server import MjpegConfig, MjpegServer
from qpflip.vision.markers import MarkerConfig
from qpflip.vision.shape_features import ShapeEstimator, VisionConfig


@pytest.fixture(scope="module")
def cam() -> SyntheticCamera:
    return SyntheticCamera(shape_camera_config())


def _frames(cam: SyntheticCamera, n: int) -> list[np.ndarray]:
    """Shape Control frames: arches with their markers, camera noise on."""
    g = np.random.default_rng(3)
    out = []
    for k in range(n):
        edge = bent_edge(
            g.uniform(0.065, 0.08), g.uniform(90, 110), g.uniform(120, 200), taper=g.uniform(0, 1)
        )
        out.append(cam.render(edge, 0.01 * k, np.random.default_rng(k)))
    return out


def _jpeg(image: np.ndarray, quality: int = 90) -> bytes:
    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])
    assert ok
    return buf.tobytes()


# -- the stamp -------------------------------------------------------------------------------
@pytest.mark.parametrize("value", [0, 1, 280, 0xFF, 0x1234, MODULUS - 1, MODULUS + 5])
def test_stamp_survives_jpeg_and_reads_back(cam, value):
    img = _frames(cam, 1)[0]
    write_stamp(img, value)
    decoded = cv2.imdecode(np.frombuffer(_jpeg(img, 75), np.uint8), cv2.IMREAD_COLOR)
    assert read_stamp(decoded) == value % MODULUS


def test_stamp_sits_in_the_bottom_left_corner_on_the_jpeg_grid():
    x, y, w, h = stamp_region((480, 640, 3))
    assert (x, y, w, h) == (0, 464, 96, 16)
    assert y % 8 == 0 and w % 8 == 0 and h % 8 == 0


def test_corners_without_a_stamp_read_none(cam):
    assert read_stamp(np.zeros((480, 640, 3), np.uint8)) is None
    assert read_stamp(np.full((480, 640, 3), 255, np.uint8)) is None
    assert read_stamp(np.full((480, 640, 3), 128, np.uint8)) is None
    assert read_stamp(_frames(cam, 1)[0]) is None  # the camera's own corner (the table)
    assert read_stamp(np.zeros((10, 10, 3), np.uint8)) is None  # smaller than the stamp
    g = np.random.default_rng(0)
    noise = [read_stamp(g.integers(0, 256, (480, 640, 3), dtype=np.uint8)) for _ in range(20)]
    assert noise == [None] * 20


def test_write_stamp_refuses_an_image_smaller_than_the_stamp():
    with pytest.raises(ValueError, match="smaller than the stamp"):
        write_stamp(np.zeros((12, 200, 3), np.uint8), 1)


def test_stamp_does_not_change_the_markers_or_the_shape(cam):
    x, y, w, h = stamp_region((480, 640))
    est = ShapeEstimator(VisionConfig(markers=MarkerConfig(spine_end=cam.spine_pixel())))
    for k, img in enumerate(_frames(cam, 6)):
        det0, f0 = est.measure(img)
        assert f0.ok, f0.reason
        stamped = img.copy()
        write_stamp(stamped, 1000 + k)
        det1, f1 = est.measure(stamped)
        assert det0.count == det1.count and f0.ok == f1.ok
        np.testing.assert_array_equal(det0.centroids, det1.centroids)
        assert f0.theta_deg == f1.theta_deg and f0.x_c_px == f1.x_c_px
        near = (det0.centroids[:, 1] > y - 20) & (det0.centroids[:, 0] < x + w + 20)
        assert not near.any()  # no marker anywhere near the corner


# -- raw JPEG packets decoded by libjpeg -------------------------------------------------------
def test_decode_jpeg_rejects_what_is_not_a_jpeg():
    with pytest.raises(CameraError, match="not a decodable JPEG"):
        decode_jpeg(np.frombuffer(b"\x00\x01\x02\x03garbage", np.uint8), "test")
    with pytest.raises(CameraError):
        decode_jpeg(np.frombuffer(b"\xff\xd8\xff\xe0 torn", np.uint8), "test")


def test_bad_decode_option_is_a_clear_error():
    with pytest.raises(CameraOpenError, match="decode must be"):
        OpenCVCamera("x.mjpeg", decode="pillow")


def test_mjpeg_file_frames_are_the_jpegs_decoded_by_imdecode(tmp_path, cam):
    jpegs = [_jpeg(img) for img in _frames(cam, 5)]
    path = tmp_path / "clip.mjpeg"
    path.write_bytes(b"".join(jpegs))
    ref = [cv2.imdecode(np.frombuffer(j, np.uint8), cv2.IMREAD_COLOR) for j in jpegs]
    raw = OpenCVCamera(str(path), reopen=False)
    raw._open()
    own = OpenCVCamera(str(path), reopen=False, decode="ffmpeg")
    own._open()
    try:
        assert raw.raw_jpeg and not own.raw_jpeg
        differs = []
        for expected in ref:
            a, b = raw._grab(), own._grab()
            assert a is not None and b is not None
            np.testing.assert_array_equal(a[0], expected)  # bit-identical to libjpeg
            differs.append(not np.array_equal(b[0], expected))
        assert any(differs)  # FFmpeg's own decoder gives other pixels from the same bytes
    finally:
        raw._release()
        own._release()


def test_mjpeg_url_delivers_the_sent_jpegs_with_their_stamps_and_send_times(cam):
    images = _frames(cam, 4)
    jpegs = []
    for k, img in enumerate(images, start=1):
        write_stamp(img, k)
        jpegs.append(_jpeg(img))
    counter = iter(range(10**6))

    def frames() -> tuple[bytes, int]:
        k = next(counter) % len(jpegs)
        return jpegs[k], k + 1

    with MjpegServer(frames, MjpegConfig(fps=30, max_lifetime=30)) as server:
        source = OpenCVCamera(server.url, first_frame_timeout=10.0)
        source.tagger = read_stamp
        with source:
            seen: dict[int, CameraFrame] = {}
            deadline = time.monotonic() + 10.0
            while len(seen) < len(jpegs):
                assert time.monotonic() < deadline, sorted(seen)
                frame = source.wait_frame(1.0, newer_than=max((f.seq for f in seen.values()), default=0))
                if frame is not None and frame.tag is not None:
                    seen.setdefault(frame.tag, frame)
            assert source.raw_jpeg
            for tag, frame in seen.items():
                expected = cv2.imdecode(np.frombuffer(jpegs[tag - 1], np.uint8), cv2.IMREAD_COLOR)
                np.testing.assert_array_equal(frame.image, expected)
    sent = [r for r in server.timing if r.sent is not None]
    assert sent and all(r.tag in (1, 2, 3, 4) and r.sent >= r.produced for r in sent)
    assert [r.seq for r in server.timing] == sorted(r.seq for r in server.timing)


# -- the run's frame log and the matching ------------------------------------------------------
class _Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_frame_log_notes_arrivals_stamps_and_the_first_take(tmp_path, cam):
    clock = _Clock()
    log = FrameLog(clock)
    stamped = _frames(cam, 1)[0]
    write_stamp(stamped, 7)
    assert log.on_arrival(stamped) == 7
    assert log.on_arrival(np.zeros((480, 640, 3), np.uint8)) is None
    first = CameraFrame(stamped, 99.5, 1, 99.5, None, 7)
    log.on_take(first)
    clock.now = 101.0
    log.on_take(first)  # the same frame again: the first take counts
    rows = read_rows(log.write(tmp_path / "run_frames.csv"))
    assert [r["seq"] for r in rows] == ["1", "2"]
    assert rows[0]["stamp"] == "7" and rows[1]["stamp"] == ""
    assert float(rows[0]["t"]) == 99.5 and float(rows[0]["taken"]) == 100.0
    assert rows[1]["taken"] == ""  # never taken


def test_image_age_matches_renderings_and_taken_frames_by_stamp(tmp_path):
    # fake clock 1000 s behind time.monotonic; a frame every 1/30 s; scene fetched 2 ms after
    # its tick, encoded 5 ms later, sent 1 ms later, arrived 3 ms later, taken 4 ms later
    stand_in, run = [], []
    for k in range(1, 31):
        scene_t = k / 30
        wall = scene_t + 1000.0 + 0.002
        stand_in.append(
            {
                "stamp": k,
                "scene_t": scene_t,
                "asked": wall - 0.001,
                "scene_wall": wall,
                "encoded": wall + 0.005,
                "sent": wall + 0.006,
                "separated": k > 2,  # the first two show the page on the block: ignored
            }
        )
        arrival = wall + 0.009
        taken = None if k == 10 else arrival + 0.004  # frame 10 replaced before a cycle took it
        run.append(
            {
                "seq": k,
                "stamp": k,
                "arrival_mono": arrival,
                "t": arrival - 1000.0,
                "taken": None if taken is None else taken - 1000.0,
                "taken_mono": taken,
            }
        )
    run.append(
        {"seq": 31, "stamp": 5, "arrival_mono": 2000.0, "t": 1000.0, "taken": 1000.0, "taken_mono": 2000.0}
    )
    a = image_age(
        read_rows(write_rows(tmp_path / "s.csv", stand_in)), read_rows(write_rows(tmp_path / "r.csv", run))
    )
    assert (a.rendered, a.arrived, a.taken) == (28, 28, 27)  # the resent stamp 5 counts once
    assert a.age.median == pytest.approx(0.015) and a.age.max == pytest.approx(0.015)
    assert a.age_at_arrival.median == pytest.approx(0.011)
    assert a.scene_to_encoded.median == pytest.approx(0.005)
    assert a.encoded_to_sent.median == pytest.approx(0.001)
    assert a.sent_to_arrival.median == pytest.approx(0.003)
    assert a.arrival_to_taken.median == pytest.approx(0.004)
    assert a.fps_rendered == pytest.approx(30.0)
    assert a.clock_offset == pytest.approx(1000.002) and a.clock_drift == pytest.approx(0.0, abs=1e-9)
    assert a.age.ms() == "15.0 / 15.0 / 15.0"


def test_image_age_of_nothing_is_empty(tmp_path):
    a = image_age([], read_rows(tmp_path / "missing.csv"))
    assert (a.rendered, a.arrived, a.taken, a.age.n) == (0, 0, 0, 0)


def test_mjpeg_url_reader_skips_to_the_newest_packet_when_the_consumer_is_slow(cam):
    """A reader thread slower than the stream (0.3 s a frame against 30 fps) gets the newest
    packet each time, not the next one queued: stamps jump and the skipped ones count as dropped."""
    images = _frames(cam, 1)
    jpegs = []
    for k in range(1, 201):
        img = images[0].copy()
        write_stamp(img, k)
        jpegs.append(_jpeg(img))
    counter = iter(range(10**6))

    def frames() -> tuple[bytes, int]:
        k = next(counter) % len(jpegs)
        return jpegs[k], k + 1

    def slow_tagger(image: np.ndarray) -> int | None:
        time.sleep(0.3)
        return read_stamp(image)

    with MjpegServer(frames, MjpegConfig(fps=30, max_lifetime=30)) as server:
        source = OpenCVCamera(server.url, first_frame_timeout=10.0)
        source.tagger = slow_tagger
        with source:
            tags: list[int] = []
            seq, deadline = 0, time.monotonic() + 15.0
            while len(tags) < 5:
                assert time.monotonic() < deadline, tags
                frame = source.wait_frame(2.0, newer_than=seq)
                if frame is not None:
                    seq = frame.seq
                    if frame.tag is not None:
                        tags.append(frame.tag)
            stats = source.stats()
    steps = np.diff(tags)
    assert (steps > 0).all(), tags  # in order, never an older packet
    assert (steps > 1).any(), tags  # packets skipped, not queued
    assert stats.dropped > 0, stats
