"""XELA server messages, the client against the loopback fake server, and the fake itself."""

from __future__ import annotations

import json
import socket
import threading
import time
from collections.abc import Callable, Iterator

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from qpflip.backends.ur.backend import TactileSource
from qpflip.backends.xela.client import (
    OffsetClock,
    XelaClient,
    XelaConfig,
    XelaConnectionError,
    XelaNoDataError,
)
from qpflip.backends.xela.protocol import encode_message, parse_message
from qpflip.errors import (
    BadJSONError,
    BadValueError,
    ConfigError,
    MissingSensorError,
    SensorError,
    TaxelCountError,
    XelaMessageError,
)
from qpflip.tactile_frame import REST_COUNT, TactileFrame
from qpflip.testing.fake_xela import LOOPBACK, FakeXela, FakeXelaConfig, Fault

#: Every count distinct: taxel k reads (1000 + k, 20000 + k, 40000 + k), so any mix-up of
#: taxels or axes shows.
PATTERN = np.array([[1000 + k, 20000 + k, 40000 + k] for k in range(16)], dtype=float)
FAST = XelaConfig(recv_timeout=0.05, backoff_min=0.02, backoff_max=0.1, first_frame_timeout=1.0)


def _until(pred: Callable[[], bool], timeout: float = 2.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.005)
    return pred()


def _pressed(k: int) -> Callable[[float], np.ndarray]:
    def values(t: float) -> np.ndarray:
        counts = np.full((16, 3), REST_COUNT)
        counts[k] += (150.0, -250.0, 4000.0)
        return counts

    return values


@pytest.fixture(autouse=True)
def no_thread_left() -> Iterator[None]:
    before = set(threading.enumerate())
    yield
    assert _until(lambda: not set(threading.enumerate()) - before, 2.0), (
        f"threads left behind: {set(threading.enumerate()) - before}"
    )


@pytest.fixture
def fake() -> Iterator[FakeXela]:
    with FakeXela(FakeXelaConfig(max_lifetime=15.0), values=lambda t: PATTERN) as server:
        yield server


@pytest.fixture
def client(fake: FakeXela) -> Iterator[XelaClient]:
    with XelaClient(fake.url, timeout=1.0, config=FAST) as xela:
        yield xela


def _free_port() -> int:
    with socket.socket() as s:
        s.bind((LOOPBACK, 0))
        return s.getsockname()[1]


# -- message format -----------------------------------------------------------------------
def _documented(entry: dict) -> str:
    """A message laid out as in the XELA manual's example (see docs/hardware.md)."""
    return json.dumps({"message": 786, "time": 1619157045.6195483, "sensors": 1, "1": entry})


def test_parse_a_documented_message() -> None:
    data = ",".join(f"{v:04X}" for k in range(16) for v in (0x100 + k, 0x8000 + k, 0xF000 + k))
    reading = parse_message(
        _documented({"data": data, "sensor": "1", "taxels": 16, "model": "uSPa44", "calibrated": None}), "1"
    )
    assert reading is not None
    assert (reading.seq, reading.server_time, reading.model) == (786, 1619157045.6195483, "uSPa44")
    assert reading.counts.shape == (16, 3)
    assert reading.counts[5].tolist() == [0x105, 0x8005, 0xF005]  # x, y, z of taxel 5
    assert parse_message(json.dumps({"message": "Welcome"}), "1") is None
    ints = parse_message(_documented({"integer": PATTERN.astype(int).ravel().tolist()}), "1")
    assert ints is not None and np.array_equal(ints.counts, PATTERN)


HEX48 = ",".join(["8000"] * 48)


@pytest.mark.parametrize(
    "payload, error",
    [
        (b"\xff\xfe", BadJSONError),
        ('{"message": 1, "1": {"data": "80', BadJSONError),
        ("[1, 2, 3]", BadJSONError),
        (_documented({"data": HEX48, "taxels": 16}).replace('"1":', '"2":'), MissingSensorError),
        (_documented({"data": ",".join(["8000"] * 72), "taxels": 24}), TaxelCountError),
        (_documented({"data": ",".join(["8000"] * 45), "taxels": 16}), TaxelCountError),
        (_documented({"data": HEX48[:-4] + "XYZ!", "taxels": 16}), BadValueError),
        (_documented({"data": HEX48[:-4] + "10000", "taxels": 16}), BadValueError),
        (_documented({"data": HEX48[:-4] + "-001", "taxels": 16}), BadValueError),
        (_documented({"data": HEX48.replace("8000", "", 1), "taxels": 16}), BadValueError),
        (_documented({"integer": [32768.5] * 48}), BadValueError),
        (_documented({"taxels": 16, "calibrated": [0.0] * 48}), BadValueError),
    ],
)
def test_parse_rejects_malformed_messages(payload: str | bytes, error: type) -> None:
    with pytest.raises(error) as info:
        parse_message(payload, "1")
    assert isinstance(info.value, SensorError) and info.value.reason
    if error not in (BadJSONError,):
        assert info.value.seq == 786  # known, so it is not also counted as a gap


@settings(max_examples=30, deadline=None)
@given(arrays(np.int64, (16, 3), elements=st.integers(0, 0xFFFF)), st.integers(0, 2**31))
def test_encode_then_parse_round_trips(counts: np.ndarray, seq: int) -> None:
    reading = parse_message(encode_message(seq, 12.5, {"1": counts}), "1")
    assert reading is not None and reading.seq == seq
    assert np.array_equal(reading.counts, counts)


# -- the client against the fake server --------------------------------------------------
@pytest.mark.realtime
def test_frames_arrive_at_100hz_in_server_order(client: XelaClient) -> None:
    source: TactileSource = client.latest
    stamps: list[float] = []
    end = time.monotonic() + 1.0
    while time.monotonic() < end:
        frame = source()
        assert isinstance(frame, TactileFrame) and np.array_equal(frame.raw, PATTERN)
        if not stamps or frame.t != stamps[-1]:
            stamps.append(frame.t)
        time.sleep(0.002)
    steps = np.diff(stamps)
    assert np.all(steps > 0)
    assert 0.008 < float(np.median(steps)) < 0.012
    assert 85 < client.rate() < 115
    s = client.stats()
    assert s.connected and s.frames >= 90 and s.rejected == s.dropped == s.reconnects == 0
    assert s.model == "uSPa44"


def test_a_pressed_taxel_arrives_at_its_server_index(fake: FakeXela, client: XelaClient) -> None:
    for k in (0, 6, 9, 15):
        fake.set_values(_pressed(k))
        assert _until(lambda: client.latest().raw[k, 0] == REST_COUNT + 150, 1.0)
        raw = client.latest().raw - REST_COUNT
        assert raw[k].tolist() == [150.0, -250.0, 4000.0]
        assert np.count_nonzero(raw) == 3


@pytest.mark.realtime
def test_frame_times_follow_the_injected_clock(fake: FakeXela) -> None:
    clock = OffsetClock()
    assert clock.sync(1000.0) == pytest.approx(1000.0 - time.monotonic(), abs=0.01)
    with XelaClient(fake.url, clock=clock, config=FAST) as xela:
        frame = xela.wait_frame(1.0)
        assert abs(clock() - frame.t) < 0.05 and frame.t > 999.0
        assert 0 <= xela.age() < 0.05


@pytest.mark.realtime
def test_a_frozen_stream_is_detectable_and_recovers(fake: FakeXela) -> None:
    config = XelaConfig(recv_timeout=0.02, silence_reconnect=0.1, backoff_min=0.02)
    with XelaClient(fake.url, config=config) as xela:
        fake.freeze()
        time.sleep(0.05)
        frozen = xela.latest()
        time.sleep(0.35)
        assert xela.latest() is frozen and xela.age() > 0.3
        assert xela.stats().reconnects >= 1  # silence -> reconnect; still no data
        fake.resume()
        fresh = xela.wait_frame(1.0, newer_than=frozen.t)
        assert xela.age() < 0.05 and np.array_equal(fresh.raw, PATTERN)


def test_malformed_messages_are_counted_never_used(fake: FakeXela, client: XelaClient) -> None:
    for fault in Fault:
        fake.inject(fault, 2)
    sent = fake.sent
    seen: set[float] = set()
    while fake.sent < sent + 2 * len(Fault) + 5:
        frame = client.latest()
        assert frame.raw.shape == (16, 3) and np.array_equal(frame.raw, PATTERN)
        seen.add(frame.t)
        time.sleep(0.002)
    assert _until(lambda: client.stats().rejected == 2 * len(Fault), 1.0)
    s = client.stats()
    assert s.rejects == {"json": 2, "taxels": 2, "values": 2, "sensor": 2, "binary": 2}
    assert s.dropped == 4  # bad JSON and binary messages: their counter is unreadable
    assert s.reconnects == 0 and s.last_error
    assert client.wait_frame(0.5, newer_than=max(seen)) is not None


def test_gaps_in_the_server_counter_are_counted_as_dropped(fake: FakeXela, client: XelaClient) -> None:
    before = client.latest().t
    fake.skip(7)
    client.wait_frame(0.5, newer_than=before)
    assert _until(lambda: client.stats().dropped == 7, 0.5)


@pytest.mark.realtime
def test_reconnects_after_the_server_drops_the_connection(fake: FakeXela, client: XelaClient) -> None:
    fake.drop_connections()
    assert _until(lambda: client.stats().reconnects == 1, 2.0)
    client.wait_frame(1.0, newer_than=client.latest().t)
    assert fake.connections == 2 and client.stats().connected
    assert "lost" in (client.stats().last_error or "")


@pytest.mark.realtime
def test_server_gone_retries_with_backoff_and_closes_fast(fake: FakeXela) -> None:
    xela = XelaClient(fake.url, config=FAST)
    fake.close()
    assert _until(lambda: "refused" in (xela.stats().last_error or ""), 2.0)
    frozen = xela.latest()
    time.sleep(0.2)
    assert xela.latest() is frozen and not xela.stats().connected
    start = time.monotonic()
    xela.close()
    xela.close()  # idempotent
    assert time.monotonic() - start < 0.5


# -- connection failures ------------------------------------------------------------------
@pytest.mark.realtime
def test_refused_connection_is_a_sensor_error_at_once() -> None:
    start = time.monotonic()
    with pytest.raises(XelaConnectionError, match="refused"):
        XelaClient(f"ws://{LOOPBACK}:{_free_port()}", timeout=1.0)
    assert time.monotonic() - start < 0.5


@pytest.mark.realtime
def test_silent_server_times_out_within_the_connect_timeout() -> None:
    with socket.create_server((LOOPBACK, 0)) as silent:  # accepts TCP, never answers
        start = time.monotonic()
        with pytest.raises(SensorError, match="no answer"):
            XelaClient(f"ws://{LOOPBACK}:{silent.getsockname()[1]}", timeout=0.3)
        assert 0.25 < time.monotonic() - start < 0.8


@pytest.mark.realtime
def test_no_frame_for_the_sensor_is_reported(fake: FakeXela) -> None:
    start = time.monotonic()
    with pytest.raises(XelaNoDataError, match="sensor '2'") as info:
        XelaClient(fake.url, sensor=2, config=XelaConfig(first_frame_timeout=0.3))
    assert time.monotonic() - start < 1.0
    assert "sensor" in str(info.value) and fake.connections == 1


@pytest.mark.parametrize(
    "url, timeout", [("http://127.0.0.1:5000", 1.0), ("ws://", 1.0), ("ws://127.0.0.1:5000", 0.0)]
)
def test_bad_arguments_are_config_errors(url: str, timeout: float) -> None:
    with pytest.raises(ConfigError):
        XelaClient(url, timeout=timeout)


def test_config_is_checked() -> None:
    with pytest.raises(ConfigError):
        XelaConfig(recv_timeout=0.0)
    with pytest.raises(ConfigError):
        XelaConfig(backoff_min=1.0, backoff_max=0.5)


# -- the fake itself ----------------------------------------------------------------------
def test_fake_listens_on_loopback_only_and_stops_after_its_lifetime() -> None:
    fake = FakeXela(FakeXelaConfig(max_lifetime=0.2))
    assert fake.url.startswith(f"ws://{LOOPBACK}:") and fake.port > 0
    assert _until(lambda: not fake.alive, 1.0)
    with pytest.raises(XelaConnectionError):
        XelaClient(fake.url, timeout=0.3)
    fake.close()


def test_fake_survives_a_client_that_is_not_a_websocket(fake: FakeXela) -> None:
    with socket.create_connection((LOOPBACK, fake.port), timeout=1.0) as raw:
        raw.sendall(b"GET / HTTP/1.1\r\nHost: x\r\n\r\n")
        assert raw.recv(64).startswith(b"HTTP/1.1 400")
    with XelaClient(fake.url, config=FAST) as xela:
        assert np.array_equal(xela.wait_frame(1.0).raw, PATTERN)
    assert _until(lambda: fake.clients == 0, 1.0)  # the close handshake was answered
    with pytest.raises(XelaMessageError):
        parse_message(b"", "1")
