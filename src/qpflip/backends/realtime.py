"""Real-time (SCHED_FIFO) priority for the calling thread, for the span of a ``with`` block.

A UR e-Series streams a data package every 2 ms and drops the program when no command comes for
1 / ``watchdog_min_frequency``; under Linux's default scheduler a control loop shares its core
with every other runnable task, and on a loaded host its wake-ups come late by whole periods
(docs/hardware.md, "Cycle timing": a median 228 packages skipped in 1 s at 500 Hz beside three
nice-19 CPU hogs on 2 cores, 6 at SCHED_FIFO; ``benchmarks/realtime_stream.py``). ur_rtde's own
guide runs its receive threads and the application's loop at SCHED_FIFO.
:class:`~qpflip.backends.ur.backend.URBackend` with ``rt_priority`` enters this block before it
connects, so ur_rtde's threads, which it starts then, run at the same priority.

Linux keeps the policy per thread, and a thread or process started from a SCHED_FIFO thread
inherits it: ur_rtde's threads, a ``call_bounded`` worker, a child process. Getting it needs
``CAP_SYS_NICE`` (root) or an ``RLIMIT_RTPRIO`` at least as high as the priority (``ulimit -r``;
``/etc/security/limits.conf``: ``@realtime - rtprio 99``).
"""

from __future__ import annotations

import os
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager

from qpflip.errors import ConfigError

__all__ = ["RealtimeUnavailableError", "check_realtime_priority", "realtime_available", "realtime_priority"]

MAX_PRIORITY = 99
"""Highest SCHED_FIFO priority on Linux (``sched_get_priority_max(SCHED_FIFO)``)."""


class RealtimeUnavailableError(ConfigError):
    """The calling thread may not take the real-time priority asked for (no permission, or not
    Linux)."""


def check_realtime_priority(priority: int) -> None:
    """Refuse a priority outside 1..99.

    Raises:
        ConfigError: ``priority`` is not an integer in [1, 99].
    """
    if isinstance(priority, bool) or not isinstance(priority, int) or not 1 <= priority <= MAX_PRIORITY:
        raise ConfigError(f"real-time priority must be an integer in [1, {MAX_PRIORITY}], got {priority!r}")


@contextmanager
def realtime_priority(priority: int) -> Iterator[None]:
    """Run the calling thread at ``SCHED_FIFO`` ``priority`` inside the block; restore its policy
    and priority after, also on an exception.

    Threads and processes started inside the block inherit the policy and keep it after the block.
    The block may end on another thread than it began (``URBackend.close``): what is restored is
    the thread that entered it.

    Args:
        priority: SCHED_FIFO priority, 1 (lowest) to 99.

    Raises:
        ConfigError: ``priority`` outside [1, 99].
        RealtimeUnavailableError: not Linux, or the thread lacks the permission (the message says
            how to grant it).
    """
    check_realtime_priority(priority)
    if not sys.platform.startswith("linux"):
        raise RealtimeUnavailableError(
            f"real-time priority is implemented for Linux only, not {sys.platform}"
        )
    thread = threading.get_native_id()
    policy, param = os.sched_getscheduler(thread), os.sched_getparam(thread)
    try:
        os.sched_setscheduler(thread, os.SCHED_FIFO, os.sched_param(priority))
    except PermissionError as e:
        raise RealtimeUnavailableError(
            f"SCHED_FIFO priority {priority} refused ({e.strerror}): run as root, grant CAP_SYS_NICE "
            f"(setcap cap_sys_nice+ep on the interpreter) or raise RLIMIT_RTPRIO to >= {priority} "
            "(ulimit -r; /etc/security/limits.conf), or leave the priority at 0"
        ) from e
    try:
        yield
    finally:
        os.sched_setscheduler(thread, policy, param)


def realtime_available(priority: int = 1) -> bool:
    """True if the calling thread could take SCHED_FIFO ``priority`` (tried, then undone)."""
    try:
        with realtime_priority(priority):
            return True
    except RealtimeUnavailableError:
        return False
