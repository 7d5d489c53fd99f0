"""The UR backend on the real ur_rtde 1.6.5 client, against the loopback fake controller."""

from __future__ import annotations

import gc
import logging
import socket
import time
from collections.abc import Callable

import numpy as np
import pytest

from qpflip.backends.base import Backend, Observation
from qpflip.backends.loop import run_loop
from qpflip.backends.ur.backend import URBackend, URConfig
from qpflip.backends.ur.probe import ControllerVersion, check_supported
from qpflip.backends.ur.status import URStatus, classify
from qpflip.errors import (
    CommandRejectedError,
    ConfigError,
    ConnectionLostError,
    ControllerVersionError,
    ProgramStoppedError,
    ProtectiveStopError,
    RobotModeError,
    SafetyStopError,
    StaleDataError,
    URConnectionError,
)
from qpflip.tactile_frame import TactileFrame
from qpflip.testing import FakeUR, FakeURConfig

pytest.importorskip("rtde_control")

CB3, E_SERIES = (3, 15, 7, 106331), (5, 11, 1, 108318)
Q0 = np.array(FakeURConfig().q0)
STEP = np.array([0.15, -0.1, 0.1, 0.1, -0.1, 0.15])
HOST = "127.0.0.1"


Policy = Callable[[Observation], np.ndarray]


def p_controller(
    target: np.ndarray,
    gain: float = 3.0,
    qd_max: float = 0.5,
    at_cycle: dict[int, Callable[[], None]] | None = None,
) -> Policy:
    """Joint-space P controller; ``at_cycle`` runs a side effect (fault injection) at cycle k."""
    count = [0]

    def policy(obs: Observation) -> np.ndarray:
        count[0] += 1
        if at_cycle and count[0] in at_cycle:
            at_cycle[count[0]]()
        return np.clip(gain * (target - obs.q), -qd_max, qd_max)

    return policy


@pytest.fixture
def fake(fake_ur) -> Callable[..., FakeUR]:
    """Start fake controllers on demand (keyword options of FakeURConfig); ended afterwards."""
    return lambda **kw: fake_ur(FakeURConfig(max_lifetime=30.0, **kw))  # type: ignore[arg-type]


def _messages(caplog: pytest.LogCaptureFixture) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.name.startswith("qpflip")]


def _index(messages: list[str], prefix: str) -> int:
    return next(i for i, m in enumerate(messages) if m.startswith(prefix))


# -- closed loop ----------------------------------------------------------------------------
@pytest.mark.parametrize("version, period", [(CB3, 0.008), (E_SERIES, 0.002)])
def test_p_controller_tracks_a_joint_target(
    fake: Callable[..., FakeUR], version: tuple, period: float
) -> None:
    controller = fake(version=version)
    target = Q0 + STEP
    with URBackend(URConfig(host=HOST)) as backend:
        assert isinstance(backend, Backend)
        assert backend.period == period
        result = run_loop(backend, p_controller(target), duration=2.0)
    assert result.ok, result.reason
    rec = result.arrays()
    assert result.cycles == round(2.0 / period)
    assert np.median(np.diff(rec["t"])) == pytest.approx(period)  # one controller tick a cycle
    assert np.abs(rec["q"][-1] - target).max() < 0.01
    # the streamed velocity follows the command sent two cycles earlier (after the ramp-up)
    lag = np.abs(rec["qd"][50:] - rec["qd_cmd"][48:-2]).max()
    assert lag < 0.05
    assert controller.state()["q"] == pytest.approx(list(rec["q"][-1]), abs=1e-3)
    kinds = controller.event_kinds()
    assert (
        kinds.index("set_watchdog")
        < kinds.index("speedj_started")
        < kinds.index("speed_stop")
        < kinds.index("stop_script")
    )


def test_the_watchdog_budget_is_the_callers_after_connecting(fake: Callable[..., FakeUR]) -> None:
    """The 10 Hz watchdog is armed at the end of connecting: a caller that takes 30 ms before its
    first command (building its servo, say) is not stopped. Armed before the stream-period check
    (~96 ms of packages at 125 Hz, no input sent), it left a CB3 caller ~4 ms. (60 ms, the first
    value here, left 40 ms of the budget to a loaded host, and it once ran out: session 8.)"""
    controller = fake(version=CB3)
    with URBackend(URConfig(host=HOST)) as backend:
        # Connecting ran the full collection and froze the heap (URConfig.freeze_heap): in this
        # worker's heap one pass took 106 ms, and it fell inside this loop (session 8).
        assert gc.get_freeze_count() > 0
        time.sleep(0.03)
        result = run_loop(backend, lambda obs: np.zeros(6), duration=0.2)
    assert gc.get_freeze_count() == 0, "close() unfreezes"
    assert result.ok, result.reason
    assert "watchdog_fired" not in controller.event_kinds(), controller.events()


@pytest.mark.parametrize("version, period", [(CB3, 0.008), (E_SERIES, 0.002)])
def test_each_cycle_reads_a_new_data_package(
    fake: Callable[..., FakeUR], version: tuple, period: float
) -> None:
    """1 s of cycles: no package is read twice (a PC-timed loop repeated 5-15 % of them)."""
    controller = fake(version=version)
    with URBackend(URConfig(host=HOST)) as backend:
        late_before = int(controller.state()["late_ticks"])
        result = run_loop(backend, lambda obs: np.zeros(6), duration=1.0)
        late = int(controller.state()["late_ticks"]) - late_before
    assert result.ok, result.reason
    steps = np.diff(result.arrays()["t"])
    assert result.cycles == round(1.0 / period)
    assert int(np.sum(steps <= 0.0)) == 0, "a data package was read twice"
    # Skipped packages: ur_rtde keeps only the newest of the packages buffered, so a package the
    # fake sent late, in a burst with the next (its process woke up a tick or more late, as on a
    # loaded host: 0-20 a second at 500 Hz here, up to hundreds in a slow phase of the VM), is
    # skipped whatever the loop does. Those are excused one for one; the bound catches a loop
    # that falls behind a stream that is on time.
    skipped = int(np.sum(np.round(steps / period) - 1))
    assert skipped <= 0.2 * result.cycles + late, f"{skipped} packages skipped; the fake sent {late} late"
    assert backend.torn_reads == 0


def test_servoj_mode_clamps_targets_to_the_joint_box(fake: Callable[..., FakeUR]) -> None:
    controller = fake(version=E_SERIES)
    q_max = tuple(Q0 + 0.05)
    config = URConfig(host=HOST, mode="servoj", q_max=q_max, servo_lookahead=0.05)
    with URBackend(config) as backend:
        result = run_loop(backend, p_controller(Q0 + STEP), duration=1.0)
    assert result.ok, result.reason
    q = np.array(controller.state()["q"])
    assert np.all(q <= np.array(q_max) + 1e-6)  # the target beyond the box was clamped
    assert q[0] == pytest.approx(q_max[0], abs=5e-3)
    assert "servoj_started" in controller.event_kinds()
    assert "servo_stop" in controller.event_kinds()


# -- faults -----------------------------------------------------------------------------------
def _run_until_fault(
    controller: FakeUR,
    inject: Callable[[], None],
    config: URConfig | None = None,
    target: np.ndarray = Q0 + STEP,
):
    with URBackend(config or URConfig(host=HOST)) as backend:
        result = run_loop(backend, p_controller(target, at_cycle={40: inject}), duration=3.0)
    assert result.fault is not None and result.cycles < round(3.0 / backend.period)
    return result


def test_injected_protective_stop_stops_cleanly(
    fake: Callable[..., FakeUR], caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.INFO)
    controller = fake(version=CB3)
    result = _run_until_fault(controller, lambda: controller.protective_stop("test"))
    assert isinstance(result.fault, ProtectiveStopError)
    assert "protective stop" in result.fault.reason
    messages = _messages(caplog)
    assert (
        _index(messages, "fault: protective stop")
        < _index(messages, "speedStop(")
        < _index(messages, "stopScript() done")
    )
    assert controller.state()["qd"] == [0.0] * 6


def test_joint_limit_violation_is_a_protective_stop(fake: Callable[..., FakeUR]) -> None:
    controller = fake(version=E_SERIES, q_max=tuple(Q0 + 0.05))
    with URBackend(URConfig(host=HOST)) as backend:
        result = run_loop(backend, p_controller(Q0 + STEP), duration=2.0)
    assert isinstance(result.fault, ProtectiveStopError)
    assert "joint 0 position limit" in controller.wait_for_event("protective_stop")["detail"]


def test_dropped_connection_is_left_to_the_watchdog(
    fake: Callable[..., FakeUR], caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.INFO)
    controller = fake(version=CB3)
    with URBackend(URConfig(host=HOST)) as backend:

        def drop() -> None:
            # The drop lands between read() and command(). ur_rtde sees it on its receive thread
            # within a few ms; a command written before it has can crash ur-rtde 1.6.5 (SIGSEGV,
            # docs/hardware.md), so the test lets the client see the drop: the backend then
            # refuses to write to the closed link.
            controller.drop_connection()
            deadline = time.monotonic() + 2.0
            while backend.connected and time.monotonic() < deadline:
                time.sleep(0.002)

        result = run_loop(backend, p_controller(Q0 + STEP, at_cycle={40: drop}), duration=3.0)
    assert isinstance(result.fault, ConnectionLostError)
    assert "command not sent" in result.fault.reason
    assert any("watchdog" in m and "stops the robot" in m for m in _messages(caplog))
    controller.wait_for_event("watchdog_fired")
    time.sleep(0.2)
    assert controller.state()["qd"] == [0.0] * 6


def test_frozen_data_is_detected(fake: Callable[..., FakeUR]) -> None:
    controller = fake(version=E_SERIES)
    result = _run_until_fault(controller, controller.freeze_data)
    assert isinstance(result.fault, StaleDataError)
    assert "frozen" in result.fault.reason
    controller.wait_for_event("watchdog_fired")  # no more inputs after the client let go
    time.sleep(0.2)
    assert controller.state()["qd"] == [0.0] * 6


@pytest.mark.parametrize("stall", ["client", "network"])
def test_stalled_watchdog_stops_the_program(fake: Callable[..., FakeUR], stall: str) -> None:
    controller = fake(version=CB3)
    inject = (lambda: time.sleep(0.3)) if stall == "client" else controller.stall_inputs
    result = _run_until_fault(controller, inject)
    assert isinstance(result.fault, ProgramStoppedError)
    assert "min 10 Hz" in str(controller.wait_for_event("watchdog_fired")["detail"])
    assert controller.state()["qd"] == [0.0] * 6


def test_ctrl_c_stops_then_propagates(fake: Callable[..., FakeUR]) -> None:
    controller = fake(version=CB3)

    def interrupt() -> None:
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt), URBackend(URConfig(host=HOST)) as backend:
        run_loop(backend, p_controller(Q0 + STEP, at_cycle={40: interrupt}), duration=3.0)
    kinds = controller.event_kinds()
    assert kinds.index("speedj_started") < kinds.index("speed_stop") < kinds.index("stop_script")
    assert controller.state()["runtime_state"] == "STOPPED"


def test_unsafe_command_is_refused_and_stops(fake: Callable[..., FakeUR]) -> None:
    controller = fake(version=CB3)
    with URBackend(URConfig(host=HOST, qd_limit=0.5)) as backend:
        backend.read()
        backend.command(np.full(6, 0.1))
        with pytest.raises(CommandRejectedError, match="finite"):
            backend.command(np.array([0.1, np.nan, 0, 0, 0, 0]))
        with pytest.raises(CommandRejectedError):  # latched: nothing more is sent
            backend.read()
    assert controller.event_kinds().count("speed_stop") == 1
    with pytest.raises(CommandRejectedError, match="qd_limit"):
        with URBackend(URConfig(host=HOST, qd_limit=(0.5,) * 5 + (0.2,))) as backend:
            backend.read()
            backend.command(np.array([0, 0, 0, 0, 0, 0.3]))  # above the last joint's limit
    with pytest.raises(CommandRejectedError, match="read"):
        with URBackend(URConfig(host=HOST, mode="servoj")) as backend:
            backend.command(np.zeros(6))  # the servoJ target needs a measured q
    assert controller.state()["q"] == pytest.approx(list(Q0), abs=0.01)


# -- dry run and injected sensors -------------------------------------------------------------
def test_dry_run_reads_and_sends_nothing(
    fake: Callable[..., FakeUR], caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.INFO)
    controller = fake(version=E_SERIES)
    frame = TactileFrame(t=1.0, raw=np.zeros((16, 3)))
    image = np.zeros((4, 4, 3), np.uint8)
    config = URConfig(host=HOST, dry_run=True, freeze_heap=False)
    with URBackend(config, tactile=lambda: frame, camera=lambda: (image, 2.0)) as backend:
        assert gc.get_freeze_count() == 0  # freeze_heap=False leaves the collector alone
        obs = backend.read()
        assert obs.tactile is frame and obs.image is image and obs.image_t == 2.0
        slider = {20: lambda: controller.set_speed_scaling(0.5)}
        result = run_loop(backend, p_controller(Q0 + STEP, at_cycle=slider), duration=0.5)
        assert result.ok and len(backend.dry_commands) == result.cycles
    kinds = controller.event_kinds()
    assert "script_started" not in kinds and "speedj_started" not in kinds
    assert controller.state()["q"] == pytest.approx(list(Q0))
    messages = _messages(caplog)
    assert "speed scaling 0.50 (slider 0.50)" in messages
    assert f"dry run ended: {result.cycles} commands logged, none sent" in messages


def test_rt_priority_runs_the_loop_and_ur_rtde_threads_at_fifo_until_close(
    fake: Callable[..., FakeUR],
) -> None:
    import os

    from qpflip.backends.realtime import realtime_available

    if not realtime_available(20):
        pytest.skip("SCHED_FIFO not permitted here")
    fake(version=E_SERIES)
    before = os.sched_getscheduler(0), os.sched_getparam(0).sched_priority
    threads_before = set(os.listdir("/proc/self/task"))
    with URBackend(URConfig(host=HOST, rt_priority=20)) as backend:
        assert (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority) == (os.SCHED_FIFO, 20)
        new = set(os.listdir("/proc/self/task")) - threads_before
        assert new, "ur_rtde started no thread"
        policies = {(os.sched_getscheduler(int(t)), os.sched_getparam(int(t)).sched_priority) for t in new}
        assert policies == {(os.SCHED_FIFO, 20)}, policies
        result = run_loop(backend, lambda obs: np.zeros(6), duration=0.2)
        assert result.ok, result.reason
    assert (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority) == before


def test_close_disconnects_both_links_and_never_freezes_the_other_threads(
    fake: Callable[..., FakeUR],
) -> None:
    """ur_rtde's destructors sleep 0.5 s each with the GIL held (a 1.0 s gap for a ticker thread
    with them); close() disconnects off the GIL and keeps the objects."""
    import threading

    from qpflip.backends.ur.release import retired_count

    controller = fake(version=E_SERIES)
    ticks: list[float] = []
    done = threading.Event()

    def tick() -> None:
        while not done.is_set():
            ticks.append(time.monotonic())
            time.sleep(0.005)

    retired = retired_count()
    backend = URBackend(URConfig(host=HOST))
    backend.read()
    seen = len(controller.events())  # the probe's connections closed before these
    ticker = threading.Thread(target=tick)
    ticker.start()
    try:
        start = time.monotonic()
        backend.close()
        end = time.monotonic()
        time.sleep(0.05)
    finally:
        done.set()
        ticker.join()
    during = np.array([t for t in ticks if start - 0.02 <= t <= end + 0.05])
    assert during.size >= 2 and np.diff(during).max() < 0.25, np.diff(during).max()
    assert retired_count() == retired + 2
    assert not backend.connected
    drops = [e for e in controller.events(since=seen) if e["kind"] == "client_disconnected"]
    links = sorted(str(d["detail"]).split(":")[0] for d in drops)
    assert links == ["dashboard", "rtde", "rtde", "script"], drops  # both interfaces' links


# -- connection errors: clear, bounded, nothing moved ----------------------------------------
def test_refused_connection_is_a_clear_error() -> None:
    with pytest.raises(URConnectionError, match="refused the connection"):
        URBackend(URConfig(host=HOST, connect_timeout=0.5))


def _listener(backlog: int) -> socket.socket:
    sock = socket.socket()
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind((HOST, 30004))
    sock.listen(backlog)
    return sock


def test_unreachable_host_times_out() -> None:
    # a listener whose accept queue is full drops the SYN: connect() hangs like an absent host
    with _listener(0):
        held = socket.create_connection((HOST, 30004))
        try:
            with pytest.raises(URConnectionError, match="no answer .* within 0.3 s"):
                URBackend(URConfig(host=HOST, connect_timeout=0.3))
        finally:
            held.close()


def test_silent_server_is_not_a_controller() -> None:
    with _listener(1), pytest.raises(URConnectionError, match="did not answer within 0.3 s"):
        URBackend(URConfig(host=HOST, connect_timeout=0.3))


@pytest.mark.parametrize("version", [(3, 2, 0, 0), (10, 7, 0, 0)])
def test_wrong_controller_version_is_refused(fake: Callable[..., FakeUR], version: tuple) -> None:
    controller = fake(version=version)
    with pytest.raises(ControllerVersionError, match="not supported"):
        URBackend(URConfig(host=HOST))
    assert "script_started" not in controller.event_kinds()


def test_local_control_is_refused(fake: Callable[..., FakeUR]) -> None:
    controller = fake(version=E_SERIES, remote_control=False)
    with pytest.raises(URConnectionError, match="Remote Control"):
        URBackend(URConfig(host=HOST))
    assert "script_started" not in controller.event_kinds()


# -- pure parts -------------------------------------------------------------------------------
def _status(**kw: int) -> URStatus:
    base = dict(
        t=0.0,
        robot_mode=7,
        safety_mode=1,
        runtime_state=2,
        safety_status_bits=1,
        speed_scaling=1.0,
        target_speed_fraction=1.0,
    )
    return URStatus(**{**base, **kw})  # type: ignore[arg-type]


def test_classify_status() -> None:
    assert classify(_status(), program_expected=True) is None
    assert isinstance(classify(_status(safety_status_bits=4), True), ProtectiveStopError)
    assert isinstance(classify(_status(safety_mode=7), True), SafetyStopError)
    assert isinstance(classify(_status(robot_mode=5), True), RobotModeError)
    assert isinstance(classify(_status(runtime_state=1), True), ProgramStoppedError)
    assert classify(_status(runtime_state=1), program_expected=False) is None  # dry run
    assert "unknown(42)" in str(classify(_status(safety_mode=42), True))


def test_config_and_version_validation() -> None:
    with pytest.raises(ConfigError, match="servo_lookahead"):
        URConfig(host=HOST, servo_lookahead=0.01)
    with pytest.raises(ConfigError, match="servo_gain"):
        URConfig(host=HOST, servo_gain=5000.0)
    with pytest.raises(ConfigError, match="mode"):
        URConfig(host=HOST, mode="movej")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="qd_limit"):
        URConfig(host=HOST, qd_limit=(1.0,) * 5)
    assert URConfig(host=HOST, qd_limit=0.7).qd_limits == (0.7,) * 6
    assert ControllerVersion(3, 15, 7, 0).frequency == 125.0
    assert ControllerVersion(5, 11, 1, 0).frequency == 500.0
    check_supported(ControllerVersion(3, 4, 0, 0))
    with pytest.raises(ControllerVersionError):
        check_supported(ControllerVersion(3, 3, 0, 0))
