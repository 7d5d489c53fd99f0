"""URBackend's check of the rate ur_rtde streams at, on scripted timestamps (no ports, no ur_rtde):
a loaded host merges packages for a while, which is not a wrong rate; a wrong rate is refused."""

from __future__ import annotations

import time

import pytest

from qpflip.backends.ur.backend import URBackend
from qpflip.backends.ur.config import URConfig
from qpflip.backends.ur.probe import ControllerVersion
from qpflip.errors import URConnectionError

E_SERIES = ControllerVersion(5, 11, 1, 108318)


class ScriptedStream:
    """getTimestamp() of a stream at ``period`` s of which the client sees only every
    ``merged``-th package for the first ``merged_for`` seconds (a late poller on a loaded host)."""

    def __init__(self, period: float, merged: int = 1, merged_for: float = 0.0, stuck: bool = False) -> None:
        self.period, self.merged, self.merged_for, self.stuck = period, merged, merged_for, stuck
        self.t0 = time.monotonic()

    def getTimestamp(self) -> float:  # ur_rtde's name
        if self.stuck:
            return 7.0
        elapsed = time.monotonic() - self.t0
        package = int(elapsed / self.period)
        if elapsed < self.merged_for:
            package -= package % self.merged
        return 100.0 + package * self.period


def backend_on(stream: ScriptedStream) -> URBackend:
    backend = object.__new__(URBackend)  # the check alone: no connection
    backend.config = URConfig(host="127.0.0.1", connect_timeout=0.5)
    backend.version = E_SERIES
    backend._rtde_r = stream
    return backend


def test_a_stream_at_the_versions_rate_passes_in_the_short_window() -> None:
    backend = backend_on(ScriptedStream(0.002))
    start = time.monotonic()
    backend._check_stream_period()
    assert time.monotonic() - start < 0.2 + 0.05


def test_merged_packages_at_first_are_a_slow_host_not_a_wrong_rate() -> None:
    stream = ScriptedStream(0.002, merged=2, merged_for=0.35)  # 4 ms steps for longer than the window
    backend = backend_on(stream)
    backend._check_stream_period()  # passes once single steps show
    with pytest.raises(URConnectionError, match="streams every 4.0 ms"):  # the window alone would refuse
        backend_on(ScriptedStream(0.002, merged=2, merged_for=0.35))._check_stream_period(patience=0.2)


def test_a_stream_at_another_rate_is_refused_after_the_patience() -> None:
    backend = backend_on(ScriptedStream(0.008))  # a CB3's 125 Hz where 5.x implies 500 Hz
    start = time.monotonic()
    refused = r"streams every 8\.0 ms, but controller 5\.11\.1\.108318 implies 2 ms"
    with pytest.raises(URConnectionError, match=refused):
        backend._check_stream_period(patience=0.6)
    assert time.monotonic() - start >= 0.6


def test_a_stuck_timestamp_is_no_data() -> None:
    with pytest.raises(URConnectionError, match="streams no data"):
        backend_on(ScriptedStream(0.002, stuck=True))._check_stream_period(patience=0.3)
