"""Configuration of the UR5 backend (validated when built)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from qpflip.errors import ConfigError

_UR5_Q_LIMIT = 2 * math.pi


@dataclass(frozen=True)
class URConfig:
    """How to drive the real UR5.

    On the rig, build it with :func:`~.ur_from_robot.ur_config_from_robot`: the robot file is
    then the single source of ``q_min``/``q_max``, ``qd_limit``, ``acceleration`` and
    ``stop_deceleration``. The defaults below serve a ``URConfig`` built by hand (tests); they
    do not describe the rig.

    Attributes:
        host: Controller IP address.
        dry_run: Read the robot and log the commands it would send; send none (no control
            script is uploaded).
        mode: "speedj" (joint velocity) or "servoj" (joint target q + qd * period, clamped).
        acceleration: speedJ acceleration [rad/s^2] (of the leading axis); >= the servo's own
            acceleration limits so the arm follows the commanded profile
            (``ur_config_from_robot``: the largest ``acceleration_max``).
        stop_deceleration: speedStop / servoStop deceleration [rad/s^2] of the leading axis
            (``ur_config_from_robot``: the smallest ``acceleration_max``).
        qd_limit: A command strictly above this speed [rad/s] is refused as a fault (last-line
            guard behind the QP's own caps); a command equal to it is sent. One value for all
            joints, or six. ``ur_config_from_robot`` sets it *equal* to the robot file's
            ``velocity_max``, joint by joint: the servo never commands more, so anything above
            is a bug upstream. Setting it lower than ``velocity_max`` makes the servo's faster
            commands faults; lower ``velocity_max`` to run slower.
        q_min, q_max: Joint box [rad] the servoJ targets are clamped to
            (``ur_config_from_robot``: the robot file's limits inside ``position_margin``).
        servo_lookahead: servoJ lookahead time [s], in [0.03, 0.2].
        servo_gain: servoJ gain, in [100, 2000].
        watchdog_min_frequency: The controller stops the program when no command arrives for
            1 / this [Hz].
        connect_timeout: Bound on each connection step of the pre-connection probe [s].
        stale_timeout: Fault when no new data package (the controller timestamp has not
            advanced) came for this long [s]; also the bound on each read's wait for one.
        stop_timeout: Bound on a blocking speedStop / stopScript [s].
        freeze_heap: Once connected, before the watchdog is armed, run a full garbage
            collection and ``gc.freeze()`` what is left; ``gc.unfreeze()`` at close. Python's
            full collections walk every tracked object of the process: in a process with a large
            heap (a pytest worker: 106 ms for one pass) one inside the loop outlasts the
            watchdog's 100 ms and the 50 ms stale check. Frozen objects are skipped by later
            passes, which then walk only what was allocated since the connection. The setting
            is process-wide: with two backends open, the first to close unfreezes for both
            (docs/benchmarks.md, "Garbage collection inside the UR loop").
        rt_priority: 0 (default) leaves scheduling alone. From 1 to 99: the thread that builds
            the backend (the control loop's) runs at ``SCHED_FIFO`` this priority until
            ``close()``, and so do ur_rtde's receive threads, which it starts and which inherit
            it (ur_rtde's real-time guide; on a loaded host the default scheduler wakes a 500
            Hz loop whole periods late). Needs root, ``CAP_SYS_NICE`` or ``RLIMIT_RTPRIO`` >=
            the priority: the backend refuses to connect without
            (:mod:`qpflip.backends.realtime`, docs/hardware.md "Cycle timing").
    """

    host: str
    dry_run: bool = False
    mode: Literal["speedj", "servoj"] = "speedj"
    acceleration: float = 4.0
    stop_deceleration: float = 4.0
    qd_limit: float | tuple[float, ...] = 1.5
    q_min: tuple[float, ...] = (-_UR5_Q_LIMIT,) * 6
    q_max: tuple[float, ...] = (_UR5_Q_LIMIT,) * 6
    servo_lookahead: float = 0.1
    servo_gain: float = 300.0
    watchdog_min_frequency: float = 10.0
    connect_timeout: float = 2.0
    stale_timeout: float = 0.05
    stop_timeout: float = 5.0
    freeze_heap: bool = True
    rt_priority: int = 0

    def __post_init__(self) -> None:
        def need(ok: bool, what: str) -> None:
            if not ok:
                raise ConfigError(f"URConfig: {what}")

        need(bool(self.host), "host is empty")
        need(self.mode in ("speedj", "servoj"), f"mode {self.mode!r} is not 'speedj' or 'servoj'")
        need(0.0 < self.acceleration <= 40.0, "acceleration must be in (0, 40] rad/s^2")
        need(0.0 < self.stop_deceleration <= 40.0, "stop_deceleration must be in (0, 40] rad/s^2")
        limits = self.qd_limits
        need(
            len(limits) == 6 and all(0.0 < v <= 3.14 for v in limits),
            "qd_limit must be one value or six, each in (0, 3.14] rad/s",
        )
        need(len(self.q_min) == len(self.q_max) == 6, "q_min and q_max need 6 values")
        need(all(lo < hi for lo, hi in zip(self.q_min, self.q_max)), "q_min must be below q_max")
        need(0.03 <= self.servo_lookahead <= 0.2, "servo_lookahead must be in [0.03, 0.2] s")
        need(100.0 <= self.servo_gain <= 2000.0, "servo_gain must be in [100, 2000]")
        need(
            not isinstance(self.rt_priority, bool)
            and isinstance(self.rt_priority, int)
            and 0 <= self.rt_priority <= 99,
            f"rt_priority must be 0 (off) or an integer in [1, 99], got {self.rt_priority!r}",
        )
        for name in ("watchdog_min_frequency", "connect_timeout", "stale_timeout", "stop_timeout"):
            need(getattr(self, name) > 0.0, f"{name} must be positive")

    @property
    def qd_limits(self) -> tuple[float, ...]:
        """``qd_limit`` per joint [rad/s]."""
        if isinstance(self.qd_limit, (int, float)):
            return (float(self.qd_limit),) * 6
        return tuple(float(v) for v in self.qd_limit)
