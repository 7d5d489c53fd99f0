"""The UR5 backend on ur_rtde 1.6.5 (``pip install qpflip[hardware]``).

One cycle: :meth:`URBackend.read` waits for the next RTDE data package (paced by the stream,
:mod:`qpflip.backends.ur.stream`), reads the joint state and the robot's status from it;
:meth:`URBackend.command` kicks the watchdog and sends ``speedJ(qd, a, period)`` (or a clamped
``servoJ``). Any fault stops the robot *before* the typed :class:`~qpflip.errors.RobotFault` is
raised, so a controller only has to catch :class:`~qpflip.errors.BackendError` and leave. Pacing,
the stop sequence on a dead link and the watchdog: docs/hardware.md, "The UR backend's cycle".
"""

from __future__ import annotations

import gc
import logging
import math
import time
from collections import deque
from collections.abc import Callable
from contextlib import ExitStack
from typing import Any, NoReturn

import numpy as np

from qpflip.backends.base import Observation
from qpflip.backends.realtime import realtime_priority
from qpflip.backends.ur.config import URConfig
from qpflip.backends.ur.guards import call_bounded, sigint_deferred
from qpflip.backends.ur.probe import ControllerVersion, probe_controller
from qpflip.backends.ur.release import disconnect_and_retire
from qpflip.backends.ur.status import URStatus, classify
from qpflip.backends.ur.stream import POLL_SLEEP, RECEIVE_VARIABLES, WAKE_EARLY, read_joint_state, read_status
from qpflip.errors import (
    BackendError,
    CommandRejectedError,
    ConnectionLostError,
    RobotFault,
    StaleDataError,
    URConnectionError,
)
from qpflip.tactile_frame import TactileFrame

log = logging.getLogger(__name__)

TactileSource = Callable[[], TactileFrame | None]
CameraSource = Callable[[], tuple[np.ndarray, float] | None]


class URBackend:
    """A UR5 (CB3 or e-Series) driven through ur_rtde; implements :class:`~.base.Backend`.

    Use it from one thread (ur_rtde's interfaces are not thread-safe), as a context manager.
    """

    def __init__(
        self, config: URConfig, *, tactile: TactileSource | None = None, camera: CameraSource | None = None
    ) -> None:
        """Probe the controller, connect, upload the control script, arm the watchdog.

        Raises:
            URConnectionError: unreachable, refused, wrong version, not in remote control.
            RealtimeUnavailableError: ``rt_priority`` set, and this thread may not take it
                (before anything connects).
        """
        self.config = config
        self._tactile, self._camera = tactile, camera
        self._rtde_r: Any = None
        self._rtde_c: Any = None
        self._cycle: float | None = None  # when read() last saw a new package (monotonic) [s]
        self._closed = False
        self._heap_frozen = False
        self._realtime = ExitStack()  # the calling thread's SCHED_FIFO priority, undone at close()
        self._moving = False
        self._fault: RobotFault | None = None
        self._status: URStatus | None = None
        self._q: np.ndarray | None = None
        self._last_t, self._last_change = -1.0, time.monotonic()
        self._obs_t: float | None = None  # timestamp of the package read() last returned
        self.torn_reads = 0  # reads whose package changed under all attempts (diagnostics)
        self._speed_scaling_logged = -1.0
        self.dry_commands: deque[tuple[float, np.ndarray]] = deque(maxlen=10_000)
        try:
            if config.rt_priority:  # before anything connects, and before ur_rtde starts its
                # threads, which inherit it
                self._realtime.enter_context(realtime_priority(config.rt_priority))
            self.version: ControllerVersion = probe_controller(
                config.host, config.connect_timeout, control=not config.dry_run
            )
            self._connect()
        except BaseException:
            self.close()
            raise
        log.info(
            "connected to %s (controller %s, %.0f Hz%s)",
            config.host,
            self.version,
            1.0 / self.period,
            ", DRY RUN: nothing will be sent" if config.dry_run else "",
        )

    def _connect(self) -> None:
        import rtde_control
        import rtde_receive

        # ur_rtde 1.6.5 applies rt_priority only on a PREEMPT_RT kernel, and to the calling
        # thread (0 there means FIFO 90, never undone): passing ours makes that a no-op.
        host, priority = self.config.host, self.config.rt_priority
        try:
            self._rtde_r = rtde_receive.RTDEReceiveInterface(
                host, -1.0, RECEIVE_VARIABLES, rt_priority=priority
            )
            if not self.config.dry_run:
                self._rtde_c = rtde_control.RTDEControlInterface(host, rt_priority=priority)
        except RuntimeError as e:
            raise URConnectionError(f"ur_rtde could not connect to {host}: {e}") from e
        self._check_stream_period()
        _, fault = self._diagnose()
        if fault is not None:
            raise URConnectionError(f"{host} is not ready to move: {fault.reason}")
        if self.config.freeze_heap:  # the full pass now, and none over this heap in the loop
            gc.collect()
            gc.freeze()
            self._heap_frozen = True
        # Armed last: the stream-period window (up to 12 packages, ~96 ms at 125 Hz) sends no
        # input, and the 10 Hz watchdog counts from here to the first command (issue 15: armed
        # before the window, a CB3 run had ~4 ms left for the caller and was stopped on a
        # loaded host). No motion can have been commanded before this point.
        if self._rtde_c is not None and not self._rtde_c.setWatchdog(self.config.watchdog_min_frequency):
            raise URConnectionError(f"{host} did not accept the RTDE watchdog")

    def _check_stream_period(self, window: float = 0.2, patience: float = 1.0) -> None:
        """Measure the period ur_rtde streams at (timestamp steps); it must match the version.

        The period is the smallest step between successive timestamps the client sees. The window
        opens once the timestamp has moved (waited for up to ``connect_timeout``): right after the
        RTDE start the first packages can take longer than the window, above all on a loaded host,
        and that is a slow start, not a stream without data. It closes after 11 steps or
        ``window`` seconds if the smallest step is then within 30 % of the version's period. If
        not, it stays open up to ``patience`` seconds: on a loaded host the client's polls (or the
        packages themselves) come late and merge, so steps come out as multiples of the period,
        never shorter, and the first window can hold no single step. A stream at another rate
        still never shows one, and is refused when ``patience`` runs out.

        Raises:
            URConnectionError: No step at all (the timestamp stuck), or none near the period.
        """
        r = self._rtde_r
        previous, start = r.getTimestamp(), time.monotonic()
        while r.getTimestamp() == previous and time.monotonic() - start < self.config.connect_timeout:
            time.sleep(0.0005)
        opened = self._last_change = time.monotonic()
        steps, measured = 0, math.inf
        while True:
            now = time.monotonic()
            if abs(measured - self.period) <= 0.3 * self.period and (steps >= 11 or now >= opened + window):
                return
            if now >= opened + max(window, patience):
                break
            t = r.getTimestamp()
            if t != previous:
                if t > previous:
                    measured = min(measured, t - previous)
                    steps += 1
                previous = t
            time.sleep(0.0002)
        if not steps:
            raise URConnectionError(f"{self.config.host} streams no data (timestamp stuck)")
        raise URConnectionError(
            f"ur_rtde streams every {measured * 1e3:.1f} ms, but controller {self.version} "
            f"implies {self.period * 1e3:.0f} ms; refusing to servo at an unknown rate"
        )

    # -- Backend protocol ----------------------------------------------------------------
    @property
    def period(self) -> float:
        """Control period ur_rtde runs at [s]: 8 ms on CB3 (3.x), 2 ms on e-Series (5.x)."""
        return 1.0 / self.version.frequency

    @property
    def status(self) -> URStatus | None:
        """The last status sample (modes, speed scaling)."""
        return self._status

    @property
    def fault(self) -> RobotFault | None:
        """The fault that stopped the backend, if any (latched)."""
        return self._fault

    def read(self) -> Observation:
        """Wait for the next data package, return its state; RobotFault on a fault.

        The returned ``t``, ``q`` and ``qd`` come from one package, and never from the package
        the previous call returned (see the module docstring, *Pacing*).
        """
        self._check_usable()
        # No local may hold a ur_rtde object: a fault's traceback would keep it (and its
        # sockets) alive after close().
        if self._cycle is not None:  # sleep (no spin: stream.py, WAKE_EARLY) until just before it
            wake = self._cycle + self.period - min(WAKE_EARLY, 0.25 * self.period)
            pause = wake - time.monotonic()
            if pause > 0.0:
                time.sleep(pause)
        fresh = self._wait_new_package()
        self._cycle = time.monotonic()  # anchor the next period on this package
        state: tuple[float, Any, Any] | None = None
        fault: RobotFault | None = None
        if fresh:
            try:
                state = self._read_joint_state()
            except RuntimeError as e:
                fault = ConnectionLostError(f"reading the joint state failed: {e}")
        status, status_fault = self._diagnose()
        fault = fault or status_fault
        if fault is None and not fresh:
            fault = StaleDataError(
                f"no new data package within {self.config.stale_timeout:g} s (controller "
                f"timestamp stuck at {self._obs_t:.3f} s: data frozen)",
                status,
            )
        if fault is not None or status is None or state is None:
            self._fail(fault or ConnectionLostError("no status"))
        t, q, qd = state
        self._obs_t = t
        self._q = np.asarray(q, dtype=float)
        image = self._camera() if self._camera is not None else None
        return Observation(
            t=t,
            q=np.array(q, dtype=float),
            qd=np.asarray(qd, dtype=float),
            tactile=self._tactile() if self._tactile is not None else None,
            image=None if image is None else image[0],
            image_t=None if image is None else image[1],
        )

    def command(self, qd: np.ndarray) -> None:
        """Send a (6,) joint velocity [rad/s] for this cycle; a bad command is a fault."""
        self._check_usable()
        qd = np.asarray(qd, dtype=float)
        if qd.shape != (6,) or not np.all(np.isfinite(qd)):
            self._fail(
                CommandRejectedError(
                    f"joint velocity command must be 6 finite values, got {np.array2string(qd, precision=3)}"
                )
            )
        if np.any(np.abs(qd) > self.config.qd_limits):
            self._fail(
                CommandRejectedError(
                    f"joint velocity {np.array2string(qd, precision=3)} exceeds qd_limit "
                    f"{self.config.qd_limit} rad/s"
                )
            )
        if self.config.mode == "servoj" and self._q is None:
            self._fail(CommandRejectedError("servoJ needs the joint state: read() first"))
        if self._rtde_c is None:
            self.dry_commands.append((time.monotonic(), qd.copy()))
            log.debug("dry run: would send %s(%s)", self.config.mode, np.round(qd, 4).tolist())
            return
        if not self.connected:
            # Never write to a link ur_rtde has seen close: its failure path on a dead socket
            # races its own receive thread (a use-after-free in RTDE::isDataAvailable, seen with
            # ur-rtde 1.6.5 against the loopback fake: the process dies with SIGSEGV).
            self._fail(ConnectionLostError("the RTDE connection is closed; command not sent"))
        self._moving = True
        try:
            self._rtde_c.kickWatchdog()  # before the motion: the script reads the last write
            if self.config.mode == "speedj":
                sent = self._rtde_c.speedJ(qd.tolist(), self.config.acceleration, self.period)
            else:
                assert self._q is not None  # checked on entry: servoJ needs a read first
                target = np.clip(self._q + qd * self.period, self.config.q_min, self.config.q_max)
                sent = self._rtde_c.servoJ(
                    target.tolist(),
                    0.0,
                    0.0,
                    self.period,
                    self.config.servo_lookahead,
                    self.config.servo_gain,
                )
        except RuntimeError as e:
            self._fail(ConnectionLostError(f"sending the command failed: {e}"))
        if not sent:
            status, fault = self._diagnose()
            self._fail(
                fault
                or CommandRejectedError(
                    f"ur_rtde refused {self.config.mode}: {status and status.describe()}", status
                )
            )

    def stop(self) -> None:
        """Decelerate to rest (speedStop / servoStop); never raises for link problems."""
        if self._closed or self._rtde_c is None:
            if self.config.dry_run and not self._closed:
                log.info("dry run: would send %s(%g)", self._stop_name(), self.config.stop_deceleration)
            return
        with sigint_deferred():
            self._safe_stop()

    def close(self) -> None:
        """Stop, stop the control script, disconnect (idempotent, bounded in time)."""
        if self._closed:
            return
        with sigint_deferred():
            self._closed = True
            if self._rtde_c is not None:
                self._safe_stop()
                if self._link_healthy():
                    self._bounded(self._rtde_c.stopScript, "stopScript")
                    log.info("stopScript() done")
                else:
                    log.warning("stopScript skipped: link to the controller is down or frozen")
            # ur_rtde's disconnect() sleeps 0.5 s, and so would its destructors, with the GIL
            # held: both at once, off the GIL, and the objects kept (ur/release.py).
            interfaces = {"control": self._rtde_c, "receive": self._rtde_r}
            self._rtde_c = self._rtde_r = None
            disconnect_and_retire(
                {k: v for k, v in interfaces.items() if v is not None}, self.config.stop_timeout
            )
            if self._heap_frozen:
                gc.unfreeze()
                self._heap_frozen = False
            self._realtime.close()
            if self.config.dry_run:
                log.info("dry run ended: %d commands logged, none sent", len(self.dry_commands))

    def __enter__(self) -> URBackend:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- internals -----------------------------------------------------------------------
    def _check_usable(self) -> None:
        if self._closed:
            raise BackendError("URBackend is closed")
        if self._fault is not None:
            raise self._fault

    def _wait_new_package(self) -> bool:
        """Poll the timestamp until a package newer than the last returned one is there.

        False when none came within ``stale_timeout`` of the last change seen, or the link is
        down (the caller diagnoses which); link errors are left to the caller too.
        """
        r = self._rtde_r
        if self._obs_t is None:
            return True  # first read: the current package is new to the caller
        try:
            while True:
                t = r.getTimestamp()
                now = time.monotonic()
                if t != self._obs_t:  # a new package (timestamps only grow)
                    if t != self._last_t:
                        self._last_t, self._last_change = t, now
                    return True
                if now - self._last_change > self.config.stale_timeout or not r.isConnected():
                    return False
                time.sleep(POLL_SLEEP)
        except RuntimeError:
            return False

    def _read_joint_state(self) -> tuple[float, Any, Any]:
        t, q, qd, torn = read_joint_state(self._rtde_r)
        self.torn_reads += torn
        return t, q, qd

    def _stop_name(self) -> str:
        return "speedStop" if self.config.mode == "speedj" else "servoStop"

    def _poll(self) -> URStatus:
        if not self.connected:
            raise RuntimeError("RTDE connection closed")
        status = self._read_status()
        now = time.monotonic()
        if status.t != self._last_t:
            self._last_t, self._last_change = status.t, now
        elif now - self._last_change > self.config.stale_timeout:
            raise StaleDataError(
                f"controller timestamp stuck at {status.t:.3f} s for "
                f"{now - self._last_change:.3f} s (data frozen)",
                status,
            )
        if abs(status.speed_scaling - self._speed_scaling_logged) > 0.01:
            log.info("speed scaling %.2f (slider %.2f)", status.speed_scaling, status.target_speed_fraction)
            self._speed_scaling_logged = status.speed_scaling
        self._status = status
        return status

    def _read_status(self) -> URStatus:
        return read_status(self._rtde_r)

    def _diagnose(self) -> tuple[URStatus | None, RobotFault | None]:
        """Poll the status and classify it; link errors become faults too."""
        try:
            status = self._poll()
        except RobotFault as e:
            return e.status, e
        except RuntimeError as e:
            return None, ConnectionLostError(f"reading the robot status failed: {e}")
        return status, classify(status, program_expected=self._rtde_c is not None)

    def _fail(self, fault: RobotFault) -> NoReturn:
        """Latch the fault, stop the robot, raise."""
        self._fault = fault
        log.error("fault: %s", fault.reason)
        self.stop()
        raise fault

    @property
    def connected(self) -> bool:
        """Both RTDE interfaces report an open link (False after close() or a drop, or in a dry
        run without a receive link). ur_rtde notices a closed socket on its receive thread
        within a few ms."""
        r, c = self._rtde_r, self._rtde_c
        try:
            return r is not None and r.isConnected() and (c is None or c.isConnected())
        except RuntimeError:
            return False

    def _link_healthy(self) -> bool:
        if not self.connected:
            return False
        r = self._rtde_r
        try:
            if r.getTimestamp() != self._last_t:
                self._last_t, self._last_change = r.getTimestamp(), time.monotonic()
        except RuntimeError:
            return False
        return time.monotonic() - self._last_change <= self.config.stale_timeout

    def _safe_stop(self) -> None:
        if not self._moving:
            return
        self._moving = False
        if self._link_healthy():
            c = self._rtde_c
            stop = c.speedStop if self.config.mode == "speedj" else c.servoStop
            done = self._bounded(lambda: stop(self.config.stop_deceleration), self._stop_name())
            log.info("%s(%g) -> %s", self._stop_name(), self.config.stop_deceleration, done)
            return
        log.warning(
            "link to the controller is down or frozen: %s/stopScript would block, not "
            "called; the controller's RTDE watchdog (%g Hz) stops the robot",
            self._stop_name(),
            self.config.watchdog_min_frequency,
        )
        if self.config.mode == "speedj" and self._rtde_c.isConnected():
            self._bounded(
                lambda: self._rtde_c.speedJ([0.0] * 6, self.config.stop_deceleration, self.period),
                "speedJ(0)",
            )

    def _bounded(self, call: Callable[[], Any], what: str) -> Any:
        """Run a blocking ur_rtde call with the stop time bound (see :func:`call_bounded`)."""
        return call_bounded(call, what, self.config.stop_timeout)
