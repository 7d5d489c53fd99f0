"""The QP servo in closed loop on the real ur_rtde 1.6.5 client, against the loopback fake UR.

Each run starts the fake controller at the robot file's nominal posture with the robot file's
joint limits (leaving them is a protective stop), connects ``URBackend`` with a ``URConfig``
built from the same file, and servoes for a few seconds of controller time: every cycle reads
the measured joint state, calls ``QPServo.step(q, previous command, references)`` and sends
the result. ``check_command`` counts velocity, acceleration and position violations on every
cycle from the *measured* q and the previous command; zero is the only pass.
"""

from __future__ import annotations

import collections
import importlib.util
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
import pinocchio as pin
import pytest

from qpflip.app.stress import check_command
from qpflip.backends.base import Observation
from qpflip.backends.loop import LoopResult, run_loop
from qpflip.backends.ur.backend import URBackend
from qpflip.backends.ur.from_robot import ur_config_from_robot
from qpflip.config import RobotConfig
from qpflip.errors import ConfigError
from qpflip.servo.qp import QPServo
from qpflip.servo.robot import FingerRobot
from qpflip.servo.tasks import TaskReferences
from qpflip.testing import FakeUR, FakeURConfig

CB3, E_SERIES = (3, 15, 7, 106331), (5, 11, 1, 108318)
VERSIONS = [pytest.param(CB3, 0.008, id="CB3-125Hz"), pytest.param(E_SERIES, 0.002, id="e-Series-500Hz")]
HOST = "127.0.0.1"
needs_ur_rtde = pytest.mark.skipif(
    importlib.util.find_spec("rtde_control") is None,
    reason="ur_rtde is not installed (pip install qpflip[hardware])",
)
DURATION = 3.0  # s of controller time per run (4 runs, about 4 s each with connect and close)

# Tracking schedule (realistic rubbing magnitudes), two constant phases so the sign flips too.
SWITCH = 1.5  # s
PHASE_1 = TaskReferences(v_t=0.005, v_v=0.0, omega_x=0.05)
PHASE_2 = TaskReferences(v_t=-0.005, v_v=0.002, omega_x=-0.05)
SETTLE = 0.25  # s after a reference step before tracking is judged (ramp + speedJ lag)
# Tolerance on the twist of F realised by the streamed q (FK), per row, over a steady phase:
# 1 % of the reference magnitude of its kind (5 mm/s, 0.05 rad/s); twice that over any 0.1 s
# window. Measured: <= 0.0034 mm/s and <= 0.017 mrad/s (the QP's damping residual), i.e.
# 15-30x inside; the headroom is for the stream's timing jitter (a package read twice).
LINEAR_TOL = 0.01 * 0.005  # m/s
ANGULAR_TOL = 0.01 * 0.05  # rad/s

LIMIT_DRIVE = TaskReferences(omega_x=1.0)  # 20x nominal: drives wrist 1 into its lower limit


@pytest.fixture
def fake(fake_ur) -> Callable[..., FakeUR]:
    """Start fake controllers on demand; every one is ended and checked gone afterwards."""
    return fake_ur


def fake_config_for(robot: RobotConfig, version: tuple[int, ...]) -> FakeURConfig:
    """The fake at the nominal posture, enforcing the robot file's hard joint limits and top speed."""
    lim = robot.limits
    return FakeURConfig(
        version=version,
        q0=tuple(robot.q_nominal.tolist()),  # type: ignore[arg-type]
        q_min=tuple(lim.q_min.tolist()),
        q_max=tuple(lim.q_max.tolist()),
        qd_max=float(lim.velocity_max.max()),
        max_lifetime=30.0,
    )


@dataclass
class ServoRun:
    """What one closed-loop run did, cycle by cycle."""

    config: RobotConfig  # the robot file at the backend's period
    result: LoopResult
    violations: dict[str, int]
    statuses: collections.Counter = field(default_factory=collections.Counter)
    position_bound_cycles: int = 0  # cycles where some joint's command sat on a position bound
    max_step_time: float = 0.0

    @property
    def t(self) -> np.ndarray:
        return np.asarray(self.result.t) - self.result.t[0]

    @property
    def q(self) -> np.ndarray:
        return self.result.arrays()["q"]


def run_servo(
    robot_config: RobotConfig,
    robot: FingerRobot,
    schedule: Callable[[float], TaskReferences],
    period: float,
) -> ServoRun:
    """Build the servo, connect, servo for DURATION s through ``run_loop``, check every command,
    stop, close. The servo is built first (as ``qpflip run`` does): the 10 Hz RTDE watchdog
    counts from the connection to the first command."""
    config = robot_config.with_period(period)
    servo = QPServo(config, robot=robot)
    with URBackend(ur_config_from_robot(robot_config, HOST)) as backend:
        assert backend.period == period, (backend.period, period)
        run = ServoRun(
            config, LoopResult(), dict.fromkeys(("velocity", "acceleration", "position", "recovery"), 0)
        )
        qd_prev = np.zeros(6)  # the fake starts at rest
        t0: float | None = None

        def policy(obs: Observation) -> np.ndarray:
            nonlocal qd_prev, t0
            t0 = obs.t if t0 is None else t0
            qd, diag = servo.step(obs.q, qd_prev, schedule(obs.t - t0))
            for kind, mask in check_command(config, obs.q, qd_prev, qd).items():
                run.violations[kind] += int(mask.sum())
            run.statuses[diag.status] += 1
            binding = diag.binding
            run.position_bound_cycles += any(b.endswith(("position", "conflict")) for b in binding)
            run.max_step_time = max(run.max_step_time, diag.step_time)
            qd_prev = qd
            return qd

        run.result = run_loop(backend, policy, duration=DURATION)
    return run


def assert_safe_run(run: ServoRun, controller: FakeUR, period: float) -> None:
    """The run lasted its whole length with zero violations, inside the hard limits, no stop."""
    lim = run.config.limits
    assert run.result.ok, run.result.reason
    assert run.config.period == period
    assert run.result.cycles == round(DURATION / period)
    assert np.median(np.diff(run.result.t)) == pytest.approx(period)  # one controller tick a cycle
    assert run.violations == dict.fromkeys(run.violations, 0)
    assert run.statuses["solver_failed"] == 0 and run.statuses["nonfinite_reference"] == 0
    q = run.q
    assert np.all(q >= lim.q_min) and np.all(q <= lim.q_max), "streamed q left [q_min, q_max]"
    q_end = np.array(controller.state()["q"])  # after run_loop's speedStop and the stopScript
    assert np.all(q_end >= lim.q_min) and np.all(q_end <= lim.q_max)
    kinds = controller.event_kinds()
    assert "protective_stop" not in kinds, controller.events()
    assert kinds.index("speedj_started") < kinds.index("speed_stop") < kinds.index("stop_script")


def realised_twist(robot: FingerRobot, t: np.ndarray, q: np.ndarray, start: float, end: float) -> np.ndarray:
    """Mean body twist of F (in F, [v; w]) between the streamed samples nearest start and end."""
    a, b = np.searchsorted(t, [start, end])
    b = min(b, len(t) - 1)
    pose_a, pose_b = robot.finger_pose(q[a]), robot.finger_pose(q[b])
    return pin.log6(pose_a.inverse() * pose_b).vector / (t[b] - t[a])


def tracking_schedule(t: float) -> TaskReferences:
    return PHASE_1 if t < SWITCH else PHASE_2


# -- closed loop on the real client ----------------------------------------------------------
@needs_ur_rtde
@pytest.mark.parametrize("version, period", VERSIONS)
def test_qp_servo_tracks_a_finger_twist_on_the_fake_ur(fake, ur5_config, ur5_robot, version, period) -> None:
    controller = fake(fake_config_for(ur5_config, version))
    run = run_servo(ur5_config, ur5_robot, tracking_schedule, period)
    assert_safe_run(run, controller, period)
    assert run.statuses["ok"] == run.result.cycles  # unconstrained: far from every limit
    assert run.position_bound_cycles == 0
    t, q = run.t, run.q
    for (start, end), refs in (((SETTLE, SWITCH), PHASE_1), ((SWITCH + SETTLE, DURATION), PHASE_2)):
        error = realised_twist(ur5_robot, t, q, start, end) - refs.twist()
        assert np.all(np.abs(error[:3]) <= LINEAR_TOL), (start, error)
        assert np.all(np.abs(error[3:]) <= ANGULAR_TOL), (start, error)
    # every 0.1 s window of the steady phases tracks too (no drift inside a phase)
    for start in np.arange(SETTLE, DURATION - 0.1, 0.1):
        if start < SWITCH < start + 0.1 + SETTLE:
            continue
        refs = tracking_schedule(start)
        error = realised_twist(ur5_robot, t, q, start, start + 0.1) - refs.twist()
        assert np.all(np.abs(error[:3]) <= 2 * LINEAR_TOL), (start, error)
        assert np.all(np.abs(error[3:]) <= 2 * ANGULAR_TOL), (start, error)


@needs_ur_rtde
@pytest.mark.parametrize("version, period", VERSIONS)
def test_qp_servo_holds_a_joint_at_its_limit_on_the_fake_ur(
    fake, ur5_config, ur5_robot, version, period
) -> None:
    controller = fake(fake_config_for(ur5_config, version))
    run = run_servo(ur5_config, ur5_robot, lambda t: LIMIT_DRIVE, period)
    assert_safe_run(run, controller, period)
    lim = run.config.limits
    q_lo, q_hi = lim.q_min + lim.position_margin, lim.q_max - lim.position_margin
    q = run.q
    # the limit handling was exercised: wrist 1 reached its lower margin and was held there
    reached = np.flatnonzero(np.abs(q[:, 3] - q_lo[3]) < 5e-3)
    assert reached.size and run.t[reached[0]] < DURATION - 1.0, "wrist 1 should reach its margin early"
    assert run.position_bound_cycles > 0.2 * run.result.cycles
    assert np.abs(q[-1, 3] - q_lo[3]) < 1e-2  # still parked there at the end
    # The servo keeps q + qd dt inside the margin box for the q it is given, but the streamed q
    # runs 2-3 commands behind what was sent (and the 500 Hz loop sometimes reads a package
    # twice), so the real joint overshoots into the margin by about v dt per cycle of latency
    # (0.005-0.025 rad in our runs). The margin must absorb it: the hard limits were never reached
    # (assert_safe_run), and this says how much of the margin was used.
    used = np.max(np.maximum(q_lo - q, q - q_hi))
    assert used < lim.position_margin, f"{used:.4f} rad of the {lim.position_margin} rad margin used"


# -- URConfig from the robot file --------------------------------------------------------------
def test_ur_config_from_robot_file(ur5_config) -> None:
    lim = ur5_config.limits
    config = ur_config_from_robot(ur5_config, HOST, dry_run=True, mode="servoj")
    assert config.host == HOST and config.dry_run and config.mode == "servoj"
    np.testing.assert_allclose(config.q_min, lim.q_min + lim.position_margin)
    np.testing.assert_allclose(config.q_max, lim.q_max - lim.position_margin)
    assert config.qd_limits == tuple(lim.velocity_max)  # [1.0, 1.0, 1.0, 1.2, 1.2, 1.2]
    assert config.acceleration == 6.0 and config.stop_deceleration == 4.0
    assert ur_config_from_robot(ur5_config, HOST, qd_limit=0.2).qd_limits == (0.2,) * 6
    with pytest.raises(ConfigError, match="unknown URConfig option"):
        ur_config_from_robot(ur5_config, HOST, acceleraton=2.0)
    fast = replace(ur5_config, limits=replace(lim, velocity_max=np.full(6, 3.15)))
    with pytest.raises(ConfigError, match="velocity_max"):
        ur_config_from_robot(fast, HOST)
    assert ur_config_from_robot(fast, HOST, qd_limit=3.0).qd_limits == (3.0,) * 6
