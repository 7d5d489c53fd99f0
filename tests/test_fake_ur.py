"""The fake UR controller: wire format, robot/script model, process life cycle, real clients."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time

import pytest

from qpflip.backends.ur.release import disconnect_and_retire
from qpflip.testing import FakeUR, FakeURConfig, PortsInUseError
from qpflip.testing import fake_ur_protocol as rtde
from qpflip.testing.fake_ur_robot import (
    CMD_SET_WATCHDOG,
    CMD_SPEED_STOP,
    CMD_SPEEDJ,
    CMD_STOP_SCRIPT,
    DONE,
    READY,
    FakeRobot,
)

SCRIPT = "def rtde_control():\n    global reg_offset_int = 0\n    sync()\nend\n"


# -- wire format --------------------------------------------------------------------------
def test_recipe_round_trip_and_framing() -> None:
    recipe = rtde.Recipe(
        3, ("input_int_register_0", "input_double_register_0", "actual_q"), ("INT32", "DOUBLE", "VECTOR6D")
    )
    payload = recipe.pack([9, 0.5, (1.0, 2.0, 3.0, 4.0, 5.0, 6.0)])
    assert payload[0] == 3
    assert recipe.unpack(payload) == {
        "input_int_register_0": 9,
        "input_double_register_0": 0.5,
        "actual_q": (1.0, 2.0, 3.0, 4.0, 5.0, 6.0),
    }
    stream = rtde.frame(rtde.DATA_PACKAGE, payload) + rtde.frame(rtde.START)
    reader = rtde.FrameReader()
    assert reader.feed(stream[:5]) == []  # incomplete message waits for more bytes
    assert reader.feed(stream[5:]) == [(rtde.DATA_PACKAGE, payload), (rtde.START, b"")]


def test_variable_types_follow_the_controller() -> None:
    assert rtde.output_type("actual_q", (5, 11)) == "VECTOR6D"
    assert rtde.output_type("runtime_state", (3, 15)) == "UINT32"
    assert rtde.output_type("output_int_register_47", (5, 11)) == "INT32"
    assert rtde.output_type("output_int_register_48", (5, 11)) == "NOT_FOUND"
    assert rtde.output_type("ft_raw_wrench", (5, 11)) == "VECTOR6D"
    assert rtde.output_type("ft_raw_wrench", (3, 15)) == "NOT_FOUND"  # e-Series 5.9+ only
    assert rtde.output_type("no_such_variable", (5, 11)) == "NOT_FOUND"
    assert rtde.input_type("input_double_register_5") == "DOUBLE"
    assert rtde.input_type("output_int_register_0") == "NOT_FOUND"  # outputs are not writable
    assert rtde.split_names(b"a,b,c,") == ["a", "b", "c"]


# -- robot and control script model ---------------------------------------------------------
def _started_robot(**kw: object) -> FakeRobot:
    robot = FakeRobot(FakeURConfig(**kw))  # type: ignore[arg-type]
    robot.run_script(SCRIPT)
    return robot


def _send(robot: FakeRobot, cmd: int, *doubles: float) -> None:
    values: dict[str, object] = {"input_int_register_0": cmd}
    values.update({f"input_double_register_{i}": v for i, v in enumerate(doubles)})
    robot.on_inputs(values)


def _out(robot: FakeRobot) -> object:
    return robot.registers["output_int_register_0"]


def test_script_handshake_speedj_and_speed_stop() -> None:
    robot = _started_robot()
    assert robot.runtime_state.name == "PLAYING" and _out(robot) == READY
    _send(robot, CMD_SPEEDJ, 0.5, 0, 0, 0, 0, 0.25, 2.0, 0.002)
    robot.step()
    assert _out(robot) == READY  # real-time command: the script stays ready
    assert robot.qd[0] == pytest.approx(2.0 * robot.dt)  # leading axis at the acceleration
    assert robot.qd[5] == pytest.approx(robot.qd[0] / 2)  # others scaled, same direction
    for _ in range(200):
        robot.step()
    assert robot.qd[0] == pytest.approx(0.5) and robot.qd[5] == pytest.approx(0.25)
    _send(robot, CMD_SPEED_STOP, 5.0)
    robot.step()
    assert _out(robot) == READY and robot.qd[0] > 0  # decelerating: not done yet
    for _ in range(100):
        robot.step()
    assert _out(robot) == DONE and robot.qd == [0.0] * 6  # done only at rest
    _send(robot, 0)
    robot.step()
    assert _out(robot) == READY  # the clear command re-arms the script
    _send(robot, CMD_STOP_SCRIPT)
    robot.step()
    assert robot.runtime_state.name == "STOPPED"


def test_watchdog_stops_the_program_when_inputs_stop() -> None:
    robot = _started_robot()
    _send(robot, CMD_SET_WATCHDOG, 20.0)
    robot.step()
    _send(robot, 0)
    _send(robot, CMD_SPEEDJ, 0.3, 0, 0, 0, 0, 0, 4.0, 0.002)
    for _ in range(20):  # 40 ms < 50 ms: fed by nobody, but not yet starved
        robot.step()
    assert robot.runtime_state.name == "PLAYING"
    for _ in range(10):
        robot.step()
    assert robot.runtime_state.name == "STOPPED"
    assert [e["kind"] for e in robot.events][-2:] == ["watchdog_fired", "program_stopped"]
    for _ in range(100):
        robot.step()
    assert robot.qd == [0.0] * 6  # decelerated to rest


def test_joint_limit_is_a_protective_stop() -> None:
    q0 = FakeURConfig().q0
    robot = _started_robot(q_max=(q0[0] + 0.01,) + (6.28,) * 5)
    _send(robot, CMD_SPEEDJ, 0.5, 0, 0, 0, 0, 0, 10.0, 0.002)
    for _ in range(100):
        robot.step()
    assert robot.safety_mode.name == "PROTECTIVE_STOP"
    assert robot.runtime_state.name == "PAUSED" and robot.qd == [0.0] * 6
    assert robot.q[0] == pytest.approx(q0[0] + 0.01)
    assert robot.safety_status_bits() == 1 << 2
    assert "joint 0 position limit" in str(robot.events[-1]["detail"])


def test_speed_above_the_limit_is_a_protective_stop() -> None:
    robot = _started_robot(qd_max=1.0)
    _send(robot, CMD_SPEEDJ, 1.5, 0, 0, 0, 0, 0, 10.0, 0.002)
    robot.step()
    assert robot.safety_mode.name == "PROTECTIVE_STOP"


# -- the process ----------------------------------------------------------------------------
def test_process_starts_answers_and_ends() -> None:
    with FakeUR(FakeURConfig(max_lifetime=20)) as fake:
        assert fake.alive
        state = fake.state()
        assert state["runtime_state"] == "STOPPED" and state["safety_mode"] == "NORMAL"
        fake.protective_stop("test")
        assert fake.state()["safety_mode"] == "PROTECTIVE_STOP"
    assert fake.returncode == 0


def test_late_ticks_count_a_stalled_server() -> None:
    """The ``late_ticks`` count that excuses skipped packages (test_ur_backend) counts real
    lateness: 0.1 s with the server process stopped makes its next ticks late."""
    import signal

    with FakeUR(FakeURConfig(max_lifetime=20)) as fake:
        assert fake.pid is not None
        time.sleep(0.05)
        before = int(fake.state()["late_ticks"])
        os.kill(fake.pid, signal.SIGSTOP)
        try:
            time.sleep(0.1)
        finally:
            os.kill(fake.pid, signal.SIGCONT)
        time.sleep(0.05)
        late = int(fake.state()["late_ticks"]) - before
    # 0.1 s at the 500 Hz tick: 50 ticks due; the loop runs at most 10 per wake-up and drops
    # what is more than 50 ms behind, so ~25 run late. Not more than were due.
    assert 5 <= late <= 60, late


def test_ports_in_use_fail_clearly() -> None:
    blocker = socket.socket()
    blocker.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # TIME_WAIT from other tests
    blocker.bind(("127.0.0.1", 30004))
    blocker.listen(1)
    try:
        with pytest.raises(PortsInUseError, match="30004"):
            FakeUR(FakeURConfig(max_lifetime=10)).start()
    finally:
        blocker.close()


def test_process_exits_after_its_lifetime() -> None:
    fake = FakeUR(FakeURConfig(max_lifetime=0.5)).start()
    try:
        assert fake.wait(5.0) == 0
    finally:
        fake.close()


def test_process_exits_when_its_parent_dies() -> None:
    parent = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time\nfrom qpflip.testing import FakeUR, FakeURConfig\n"
            "f = FakeUR(FakeURConfig(max_lifetime=20)).start()\n"
            "print(f.pid, flush=True)\ntime.sleep(30)\n",
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        pid = int(parent.stdout.readline())  # type: ignore[union-attr]
        parent.kill()
        parent.wait(5.0)
        for _ in range(100):
            if not os.path.exists(f"/proc/{pid}") or "zombie" in _proc_state(pid):
                break
            time.sleep(0.05)
        assert not os.path.exists(f"/proc/{pid}") or "zombie" in _proc_state(pid)
    finally:
        parent.kill()


def _proc_state(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/status") as f:
            return next(line for line in f if line.startswith("State:")).lower()
    except (OSError, StopIteration):
        return "zombie"


# -- the real ur_rtde clients -----------------------------------------------------------------
@pytest.mark.parametrize("version", [(3, 15, 7, 0), (5, 4, 0, 0), (5, 11, 1, 0)])
def test_real_clients_handshake(version: tuple[int, int, int, int]) -> None:
    rtde_receive = pytest.importorskip("rtde_receive")
    rtde_control = pytest.importorskip("rtde_control")
    with FakeUR(FakeURConfig(version=version, max_lifetime=20)) as fake:
        receiver = rtde_receive.RTDEReceiveInterface("127.0.0.1")  # every default variable
        control = rtde_control.RTDEControlInterface("127.0.0.1")
        try:
            assert control.isProgramRunning()
            assert receiver.getActualQ() == pytest.approx(list(fake.config.q0))
            with pytest.raises(RuntimeError, match="already in use"):
                rtde_control.RTDEControlInterface("127.0.0.1")  # registers owned by `control`
            with pytest.raises(RuntimeError, match="no_such_variable"):
                rtde_receive.RTDEReceiveInterface("127.0.0.1", -1.0, ["no_such_variable"])
            control.stopScript()
            assert not control.isProgramRunning()
        finally:  # as URBackend.close(): both at once, off the GIL, never destroyed
            assert disconnect_and_retire({"control": control, "receive": receiver}, 5.0)
        kinds = fake.event_kinds()
    assert kinds.count("script_started") == 1 and "stop_script" in kinds


def test_real_dashboard_client() -> None:
    dashboard_client = pytest.importorskip("dashboard_client")
    with FakeUR(FakeURConfig(max_lifetime=20)):
        dash = dashboard_client.DashboardClient("127.0.0.1")
        dash.connect()
        try:
            assert dash.polyscopeVersion() == "5.11.1.108318"
            assert dash.isInRemoteControl()
            assert dash.robotmode() == "Robotmode: RUNNING"
            assert dash.safetystatus() == "Safetystatus: NORMAL"
            assert not dash.running()
        finally:
            dash.disconnect()
