"""SafetyGuard trips on every stale, non-finite or out-of-envelope input; the controller then
brings the arm to rest within the limits and stops the backend."""

from __future__ import annotations

import numpy as np
import pytest

from qpflip.backends.base import Observation
from qpflip.backends.sim import SimBackend
from qpflip.control.controller import Controller, ControllerConfig
from qpflip.control.safety_guard import SafetyConfig, SafetyGuard
from qpflip.control.stages import StageMachine
from qpflip.servo.qp import QPServo
from qpflip.sim.books import get_book
from qpflip.tactile_frame import TactileFrame

REST = np.full((16, 3), 32768.0)


def obs(t, q=np.zeros(6), tactile_t=None, image=None, image_t=None):
    frame = TactileFrame(t if tactile_t is None else tactile_t, REST) if tactile_t != -1 else None
    return Observation(t, q, np.zeros(6), frame, image, image_t)


def test_fresh_inputs_pass():
    guard = SafetyGuard(SafetyConfig(), 0.008)
    for k in range(10):
        assert guard.check(k * 0.008, obs(k * 0.008), 100.0, np.zeros(3)) is None


@pytest.mark.parametrize(
    "case, reason",
    [
        ("nan_q", "joint state is not finite"),
        ("frozen", "frozen stream"),
        ("backwards", "went backwards"),
        ("no_tactile", "no tactile frame"),
        ("stale_tactile", "tactile frame is stale"),
        ("force", "press force above the ceiling"),
        ("workspace", "outside the workspace"),
        ("camera", "no camera frame during shape control"),
        ("stale_camera", "camera frame is stale"),
    ],
)
def test_each_problem_trips_with_its_reason(case, reason):
    guard = SafetyGuard(SafetyConfig(), 0.008)
    guard.check(0.0, obs(0.0), 0.0, np.zeros(3))
    t = 0.008
    kwargs = dict(p_s=0.0, finger_position=np.zeros(3))
    camera = False
    if case == "nan_q":
        o = obs(t, q=np.array([0, np.nan, 0, 0, 0, 0]))
    elif case == "frozen":
        for _ in range(10):
            trip = guard.check(t, obs(0.0), **kwargs)
        assert trip is not None and reason in trip.reason
        return
    elif case == "backwards":
        o = obs(-0.008)
    elif case == "no_tactile":
        o = obs(t, tactile_t=-1)
    elif case == "stale_tactile":
        o = obs(1.0, tactile_t=0.5)
    elif case == "force":
        o, kwargs["p_s"] = obs(t), 1e6
    elif case == "workspace":
        o, kwargs["finger_position"] = obs(t), np.array([0.0, 0.0, 5.0])
    elif case == "camera":
        o, camera = obs(t), True
    else:
        o, camera = obs(1.0, tactile_t=1.0, image=np.zeros((4, 4, 3), np.uint8), image_t=0.1), True
    now = 1.0 if case in ("stale_tactile", "stale_camera") else t
    trip = guard.check(now, o, camera_needed=camera, **kwargs)
    assert trip is not None and reason in trip.reason
    assert guard.check(t, obs(t), 0.0, np.zeros(3)) is trip  # latched
    guard.reset()
    assert guard.trip is None


class FreezingTactile(SimBackend):
    """The simulated rig whose pad stops streaming at t_freeze (a dead XELA server)."""

    t_freeze = 1.0

    def read(self):
        o = super().read()
        if o.t >= self.t_freeze:
            self._frozen_frame = getattr(self, "_frozen_frame", o.tactile)
            return Observation(o.t, o.q, o.qd, self._frozen_frame, o.image, o.image_t)
        return o


def test_a_trip_mid_motion_decelerates_within_limits_then_stops(ur5_config, ur5_robot):
    backend = FreezingTactile(ur5_config, get_book(1), kinematics=ur5_robot)
    servo = QPServo(ur5_config, robot=ur5_robot.clone())
    result = Controller(backend, servo, StageMachine(), config=ControllerConfig(max_duration=10)).run()
    assert result.outcome == "tripped" and "tactile frame is stale" in result.reason
    qd = np.column_stack([result.log.column(f"qd_cmd{i}") for i in range(6)])
    a_dt = ur5_config.limits.acceleration_max * ur5_config.period
    assert np.all(np.abs(np.diff(qd, axis=0)) <= a_dt + 1e-9)  # never a jump beyond a_max
    assert not np.any(backend.read().qd)  # at rest, stopped
    assert result.log.column("stage")[-1] == "stopping"


def test_after_a_trip_a_new_run_can_start_on_the_same_rig(ur5_config, ur5_robot):
    backend = FreezingTactile(ur5_config, get_book(1), kinematics=ur5_robot)
    servo = QPServo(ur5_config, robot=ur5_robot.clone())
    first = Controller(backend, servo, StageMachine(), config=ControllerConfig(max_duration=10)).run()
    assert first.outcome == "tripped"
    backend.t_freeze = float("inf")  # the pad streams again
    second = Controller(backend, servo, StageMachine(), config=ControllerConfig(max_duration=3)).run()
    assert second.outcome == "timeout" and second.cycles > 100  # ran its course, nothing latched
