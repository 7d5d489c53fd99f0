"""Reading the UR controller's RTDE stream: the subscribed variables, the pacing constants, one
consistent joint-state read and one status sample (docs/hardware.md, "The UR backend's cycle")."""

from __future__ import annotations

import logging
from typing import Any

from qpflip.backends.ur.status import URStatus

log = logging.getLogger("qpflip.backends.ur.backend")

#: RTDE variables the receive interface subscribes to (all are known to 3.4+ and 5.x).
RECEIVE_VARIABLES = [
    "timestamp",
    "actual_q",
    "actual_qd",
    "robot_mode",
    "safety_mode",
    "runtime_state",
    "safety_status_bits",
    "robot_status_bits",
    "speed_scaling",
    "target_speed_fraction",
]

#: read() wakes this long [s] before the next data package is due, then polls. It covers the
#: packages' arrival jitter (a package that comes earlier is only seen at the wake-up) and the
#: sleep's own lateness (Linux's timer slack, 50 us for a normal thread, none at SCHED_FIFO).
#: The wait is a plain sleep: ur_rtde's waitPeriod spins its last 1-5 ms (its estimate of the
#: sleep's error starts at 5 ms), which at 500 Hz kept 62-67 % of a core busy for nothing.
WAKE_EARLY = 0.3e-3
#: Sleep between two timestamp polls [s] (Linux rounds 50 us up to about 60-150 us).
POLL_SLEEP = 50e-6
#: Attempts at reading timestamp, q, qd and the timestamp again from one package.
_CONSISTENT_READ_ATTEMPTS = 3


def read_joint_state(r: Any) -> tuple[float, Any, Any, int]:
    """Timestamp, actual q and qd of one package from the receive interface ``r``, and 1 if the
    read was torn (the package changed under every attempt), else 0.

    ur_rtde 1.6.5 writes a whole received package under one lock (RTDE::receiveData) and each
    getter takes that lock, so one getter never sees half a package. Two getters can straddle an
    update, so the timestamp is read before and after q and qd, and the read is retried if it
    moved. After ``_CONSISTENT_READ_ATTEMPTS`` torn reads the last one is kept, stamped with the
    later time (q is then at most one package older than t says).
    """
    for _ in range(_CONSISTENT_READ_ATTEMPTS):
        t = r.getTimestamp()
        q, qd = r.getActualQ(), r.getActualQd()
        t_after = r.getTimestamp()
        if t_after == t:
            return t, q, qd, 0
    log.warning("joint state read across a package update %d times in a row", _CONSISTENT_READ_ATTEMPTS)
    return t_after, q, qd, 1


def read_status(r: Any) -> URStatus:
    """One status sample (modes, safety bits, speed scaling) from the receive interface ``r``."""
    return URStatus(
        t=r.getTimestamp(),
        robot_mode=r.getRobotMode(),
        safety_mode=r.getSafetyMode(),
        runtime_state=r.getRuntimeState(),
        safety_status_bits=r.getSafetyStatusBits(),
        speed_scaling=r.getSpeedScaling(),
        target_speed_fraction=r.getTargetSpeedFraction(),
    )
