"""Real-time priority (qpflip.backends.realtime): taken, inherited, restored, refused clearly."""

from __future__ import annotations

import gc
import os
import subprocess
import sys
import textwrap
import threading

import pytest

from qpflip.backends.realtime import (
    RealtimeUnavailableError,
    check_realtime_priority,
    realtime_available,
    realtime_priority,
)
from qpflip.backends.ur.config import URConfig
from qpflip.errors import ConfigError

needs_realtime = pytest.mark.skipif(
    not sys.platform.startswith("linux") or not realtime_available(), reason="SCHED_FIFO not permitted here"
)


def _policy(thread: int = 0) -> tuple[int, int]:
    return os.sched_getscheduler(thread), os.sched_getparam(thread).sched_priority


@needs_realtime
def test_the_block_runs_at_fifo_and_restores_the_policy_also_on_an_error() -> None:
    before = _policy()
    with realtime_priority(7):
        assert _policy() == (os.SCHED_FIFO, 7)
    assert _policy() == before
    with pytest.raises(KeyError), realtime_priority(8):
        assert _policy() == (os.SCHED_FIFO, 8)
        raise KeyError("boom")
    assert _policy() == before


@needs_realtime
def test_threads_started_inside_inherit_it_and_the_other_threads_keep_theirs() -> None:
    seen: dict[str, tuple[int, int]] = {}
    release = threading.Event()
    outside = threading.Thread(target=lambda: (release.wait(5), seen.update(outside=_policy())))
    outside.start()
    with realtime_priority(6):
        inside = threading.Thread(target=lambda: seen.update(inside=_policy()))
        inside.start()
        inside.join()
        release.set()
        outside.join()
    assert seen["inside"] == (os.SCHED_FIFO, 6)
    assert seen["outside"][0] != os.SCHED_FIFO


@needs_realtime
def test_ending_the_block_on_another_thread_restores_the_thread_that_entered() -> None:
    before = _policy()
    block = realtime_priority(5)
    block.__enter__()
    assert _policy() == (os.SCHED_FIFO, 5)
    closer = threading.Thread(target=lambda: block.__exit__(None, None, None))
    closer.start()
    closer.join()
    assert _policy() == before


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() != 0, reason="needs root to drop to nobody")
def test_without_permission_it_is_refused_with_what_to_do_and_the_backend_connects_nothing() -> None:
    code = textwrap.dedent(
        """
        import os, socket
        from qpflip.backends.realtime import RealtimeUnavailableError, realtime_available, realtime_priority
        from qpflip.backends.ur.backend import URBackend, URConfig
        os.setuid(65534)  # everything imported first: nobody may not read the interpreter's files
        assert os.geteuid() != 0
        assert not realtime_available(3)
        try:
            with realtime_priority(3):
                raise SystemExit("taken without permission")
        except RealtimeUnavailableError as e:
            print("block:", e)
        assert os.sched_getscheduler(0) != os.SCHED_FIFO
        connects = []
        real_connect = socket.socket.connect
        socket.socket.connect = lambda self, address: (connects.append(address), real_connect(self, address))
        try:
            URBackend(URConfig(host="127.0.0.1", rt_priority=3))
        except RealtimeUnavailableError as e:
            print("backend:", e, "connects:", len(connects))
        """
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd="/")
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert lines[0].startswith("block: SCHED_FIFO priority 3 refused") and "RLIMIT_RTPRIO" in lines[0]
    assert lines[1].startswith("backend: SCHED_FIFO priority 3 refused") and lines[1].endswith("connects: 0")


@pytest.mark.parametrize("priority", [0, 100, -1, True, 1.5, "5"])
def test_a_priority_outside_1_to_99_is_a_config_error(priority: object) -> None:
    with pytest.raises(ConfigError, match=r"integer in \[1, 99\]"):
        check_realtime_priority(priority)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"integer in \[1, 99\]"), realtime_priority(priority):  # type: ignore[arg-type]
        pass


@pytest.mark.parametrize("priority", [100, -1, True, 2.0])
def test_urconfig_takes_0_or_1_to_99(priority: object) -> None:
    with pytest.raises(ConfigError, match="rt_priority must be 0"):
        URConfig(host="127.0.0.1", rt_priority=priority)  # type: ignore[arg-type]
    assert URConfig(host="127.0.0.1", rt_priority=99).rt_priority == 99
    assert URConfig(host="127.0.0.1").rt_priority == 0


def test_other_systems_are_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(sys, "platform", "darwin")
    with pytest.raises(RealtimeUnavailableError, match="Linux only"), realtime_priority(5):
        pass
    assert not realtime_available(5)


# -- the suite's own use (tests/conftest.py) --------------------------------------------------
@needs_realtime
@pytest.mark.realtime
def test_a_test_marked_realtime_runs_at_fifo_above_the_port_group() -> None:
    assert _policy() == (os.SCHED_FIFO, 15)


@needs_realtime
@pytest.mark.xdist_group("loopback_ports")
def test_a_test_of_the_port_group_runs_at_fifo_10() -> None:
    assert _policy() == (os.SCHED_FIFO, 10)


def test_an_unmarked_test_runs_at_the_normal_scheduler() -> None:
    assert os.sched_getscheduler(0) != os.SCHED_FIFO


@pytest.mark.xdist_group("loopback_ports")
def test_a_test_of_the_port_group_runs_without_automatic_garbage_collection() -> None:
    assert not gc.isenabled()


@pytest.mark.realtime
def test_a_test_marked_realtime_runs_without_automatic_garbage_collection() -> None:
    assert not gc.isenabled()


def test_an_unmarked_test_runs_with_the_garbage_collector_on() -> None:
    assert gc.isenabled()
